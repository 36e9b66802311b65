"""The run folder: what a run leaves behind, written so that a crash loses at most the line
being written.

    config.toml        the resolved config (atomic)
    attempts.jsonl     one AttemptRecord per grasp attempt, appended, flushed and fsynced each
    transitions.jsonl  every FSM transition with its reason, appended and flushed (fsynced before a summary)
    rounds.csv         one row per finished round, appended and flushed
    summary.json       metrics computed from the rows above (atomic, rewritten after each round), and
                       each file's length and SHA-256 at that moment (readers check them)
    .lock              held by the one process writing the folder (its pid)
    run.rrd            the Rerun recording (cell.logging.rerun_log)
    executions/        the executed grasp stages of each attempt (npz, for `cell replay --resim`)
    pending/           a --workers run's finished rounds waiting for a lower one (cell.experiment.spool)
    camera.json        a hardware run's camera pose and its calibration file's path and SHA-256
    weights.json       the scorer's weights file: its path and SHA-256 (a resume refuses other weights)
    identity.json      the config the run started with and the code's version (a resume refuses an edited config)
                       (atomic, at the start; cell.experiment.hardware.camera_record)
"""

from __future__ import annotations

import contextlib
import csv
import fcntl
import io
import json
import os
import re
from collections.abc import Iterator
from dataclasses import asdict
from pathlib import Path
from typing import IO, Any

from cell.config import CellConfig, config_to_toml
from cell.experiment.rows import (
    ATTEMPTS,
    ROUND_FIELDS,
    ROUNDS,
    SUMMARY,
    TRANSITIONS,
    RunFolderError,
    file_digests,
    load_run,
    read_jsonl,
    read_rounds,
    repair_tail,
)
from cell.types import AttemptRecord, jsonable
from robots.fileio import atomic_path, write_text_atomic

CONFIG = "config.toml"
RECORDING = "run.rrd"
EXECUTIONS = "executions"
LOCK = ".lock"  # held (flock) by the one process writing the folder; holds its pid
APPENDED = (ATTEMPTS, TRANSITIONS, ROUNDS, "retries.jsonl", "resumes.jsonl")

__all__ = [
    "ATTEMPTS",
    "CONFIG",
    "EXECUTIONS",
    "RECORDING",
    "ROUNDS",
    "SUMMARY",
    "TRANSITIONS",
    "RunFolder",
    "RunFolderError",
    "folder_lock",
    "load_run",
    "read_jsonl",
    "read_rounds",
]


def _check_out_path(path: Path) -> None:
    for parent in [path, *path.parents]:
        if parent.exists():
            if not parent.is_dir():
                hint = " (choose another --out)" if parent == path else ""
                raise RunFolderError(f"run folder {path}: {parent} is a file, not a folder{hint}")
            return


@contextlib.contextmanager
def folder_lock(path: Path) -> Iterator[IO[str]]:
    """Hold the run folder's lock: one process at a time writes a folder (a second ``cell run
    --resume`` on it, or a resume while the run still goes, is refused naming the holder)."""
    _check_out_path(path)
    path.mkdir(parents=True, exist_ok=True)
    f = open(path / LOCK, "a+", encoding="utf-8")  # noqa: SIM115
    try:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        f.seek(0)
        holder = f.read().strip() or "?"
        f.close()
        raise RunFolderError(
            f"{path} is being written by another process (pid {holder}); wait for it or stop it"
        ) from None
    f.seek(0)
    f.truncate()
    f.write(str(os.getpid()))
    f.flush()
    try:
        yield f
    finally:
        f.close()  # releases the lock


def _one_line(row: dict[str, Any]) -> dict[str, Any]:
    """``row`` with each CR/LF run in its text fields made one space."""
    return {k: re.sub(r"[\r\n]+", " ", v) if isinstance(v, str) else v for k, v in row.items()}


class RunFolder:
    """The writer of one run folder; holds its lock while open. ``resume``: append to a folder that
    holds rows already (torn last lines are cut first)."""

    def __init__(self, path: str | Path, config: CellConfig | None = None, *, resume: bool = False) -> None:
        self.path = Path(path)
        self._lock_cm = folder_lock(self.path)
        self._lock_cm.__enter__()
        try:
            self._open(config, resume)
        except BaseException:
            self._lock_cm.__exit__(None, None, None)
            raise

    def _open(self, config: CellConfig | None, resume: bool) -> None:
        if not resume and (self.path / ATTEMPTS).exists():
            raise RunFolderError(f"{self.path} already holds a run ({ATTEMPTS} exists); choose another --out")
        if not resume:  # a new run writes an empty folder: it would overwrite or hide what another holds
            # what a run writes before its first row may be there: its config, its resume record
            # (a comparison cut before this scorer began)
            own = (LOCK, CONFIG, "resumes.jsonl", "retries.jsonl", "weights.json", "identity.json")
            others = sorted(e.name for e in self.path.iterdir() if e.name not in own)
            if others:
                shown = ", ".join(others[:5]) + (", ..." if len(others) > 5 else "")
                raise RunFolderError(f"{self.path} is not empty ({shown}) and holds no run: choose another --out")
        for name in APPENDED:
            repair_tail(self.path / name)
        if config is not None:
            write_text_atomic(self.path / CONFIG, config_to_toml(config))
            from cell.experiment.identity import record_identity
            from cell.experiment.weights_record import record_weights

            record_weights(self.path, config)
            if not resume:
                record_identity(self.path, config)
        self._attempts = open(self.path / ATTEMPTS, "a", encoding="utf-8")  # noqa: SIM115
        self._transitions = open(self.path / TRANSITIONS, "a", encoding="utf-8")  # noqa: SIM115
        new_rounds = not (self.path / ROUNDS).exists()
        self._rounds = open(self.path / ROUNDS, "a", encoding="utf-8", newline="")  # noqa: SIM115
        if new_rounds:
            csv.DictWriter(self._rounds, fieldnames=ROUND_FIELDS).writeheader()  # rows: round_line
            self._flush(self._rounds)

    @property
    def recording_path(self) -> Path:
        return self.path / RECORDING

    @staticmethod
    def _flush(f: io.TextIOBase) -> None:
        f.flush()
        os.fsync(f.fileno())

    def append_attempt(self, record: AttemptRecord) -> dict[str, Any]:
        row = jsonable(asdict(record))
        self._attempts.write(json.dumps(row, sort_keys=True) + "\n")
        self._flush(self._attempts)
        return row

    def append_transition(self, transition: dict[str, Any]) -> None:
        self._transitions.write(json.dumps(jsonable(transition), sort_keys=True) + "\n")
        self._transitions.flush()  # no fsync: many per attempt, and the attempt row carries them too

    def append_round(self, row: dict[str, Any]) -> None:
        self._rounds.write(self.round_line(row))
        self._flush(self._rounds)

    def round_line(self, row: dict[str, Any]) -> str:
        """The rounds.csv line ``append_round`` writes for ``row`` (a spooled round's, written later):
        one line, its text fields' line breaks made spaces (an ``end_reason`` may hold an
        exception's message; a row over several lines, torn by a kill, read as a broken row)."""
        buf = io.StringIO()
        csv.DictWriter(buf, fieldnames=ROUND_FIELDS, extrasaction="ignore").writerow(_one_line(jsonable(row)))
        return buf.getvalue()

    def append_rendered(self, transitions: str, attempts: str, round_line: str) -> None:
        """A round's rows as already rendered lines: its transitions, attempts, then its round row
        (last: a round is done when its row is in rounds.csv)."""
        self._transitions.write(transitions)
        self._transitions.flush()
        self._attempts.write(attempts)
        self._flush(self._attempts)
        self._rounds.write(round_line)
        self._flush(self._rounds)

    def save_execution(self, round_index: int, attempt_index: int, execution: Any) -> str:
        """The executed grasp stages of one attempt (for ``cell replay --resim``); returns the name."""
        import numpy as np

        name = f"{EXECUTIONS}/r{round_index:03d}_a{attempt_index:03d}.npz"
        arrays: dict[str, Any] = {"sequence": np.array(list(execution.sequence or execution.trajectories))}
        for stage, traj in execution.trajectories.items():
            arrays[f"{stage}.times"] = traj.times
            arrays[f"{stage}.positions"] = traj.positions
            arrays[f"{stage}.velocities"] = traj.velocities
        with atomic_path(self.path / name) as tmp:  # tmp ends in .npz, so numpy adds no suffix
            np.savez_compressed(tmp, **arrays)
        return name

    def write_summary(self, summary: dict[str, Any]) -> None:
        """summary.json, with each append-only file's length and SHA-256 now: the rows it counted
        (readers refuse a file whose first bytes changed since)."""
        for f in (self._attempts, self._transitions, self._rounds):
            if not f.closed:
                # fsynced (transitions are only flushed as written): summary.json, itself fsynced,
                # must count no byte that a power loss takes back, or readers refuse the folder
                self._flush(f)
        summary = {**summary, "file_digests": file_digests(self.path)}
        write_text_atomic(self.path / SUMMARY, json.dumps(jsonable(summary), indent=2, sort_keys=True) + "\n")

    def close(self) -> None:
        for f in (self._attempts, self._transitions, self._rounds):
            if not f.closed:
                f.close()
        self._lock_cm.__exit__(None, None, None)

    def __enter__(self) -> RunFolder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
