"""The run folder: what a run leaves behind, written so that a crash loses at most the line
being written.

    config.toml        the resolved config (atomic)
    attempts.jsonl     one AttemptRecord per grasp attempt, appended, flushed and fsynced each
    transitions.jsonl  every FSM transition with its reason, appended and flushed
    rounds.csv         one row per finished round, appended and flushed
    summary.json       metrics computed from the rows above (atomic, rewritten after each round)
    run.rrd            the Rerun recording (cell.logging.rerun_log)
    executions/        the executed grasp stages of each attempt (npz, for `cell replay --resim`)
"""

from __future__ import annotations

import csv
import io
import json
import os
from dataclasses import asdict
from pathlib import Path
from typing import Any

from cell.config import CellConfig, config_to_toml
from cell.errors import UserError
from cell.types import AttemptRecord, jsonable
from robots.fileio import atomic_path, write_text_atomic

ATTEMPTS = "attempts.jsonl"
TRANSITIONS = "transitions.jsonl"
ROUNDS = "rounds.csv"
SUMMARY = "summary.json"
CONFIG = "config.toml"
RECORDING = "run.rrd"
EXECUTIONS = "executions"

# rounds.csv: its columns in order, each with the type read_rounds gives it back (str: as written)
ROUND_COLUMNS: dict[str, type] = {
    "round_index": int,
    "scene_seed": int,
    "scorer": str,
    "objects_placed": int,
    "objects_removed": int,
    "objects_left": int,
    "attempts": int,
    "successes": int,
    "verify_successes": int,
    "end_state": str,
    "end_reason": str,
    "sim_s": float,
    "wall_s": float,
}
ROUND_FIELDS = tuple(ROUND_COLUMNS)


class RunFolderError(UserError, ValueError):
    """A run folder or one of its files is missing or malformed (the message names which)."""


class RunFolder:
    def __init__(self, path: str | Path, config: CellConfig | None = None, *, resume: bool = False) -> None:
        self.path = Path(path)
        self.path.mkdir(parents=True, exist_ok=True)
        if not resume and (self.path / ATTEMPTS).exists():
            raise RunFolderError(f"{self.path} already holds a run ({ATTEMPTS} exists); choose another --out")
        if config is not None:
            write_text_atomic(self.path / CONFIG, config_to_toml(config))
        self._attempts = open(self.path / ATTEMPTS, "a", encoding="utf-8")  # noqa: SIM115
        self._transitions = open(self.path / TRANSITIONS, "a", encoding="utf-8")  # noqa: SIM115
        new_rounds = not (self.path / ROUNDS).exists()
        self._rounds = open(self.path / ROUNDS, "a", encoding="utf-8", newline="")  # noqa: SIM115
        self._round_writer = csv.DictWriter(self._rounds, fieldnames=ROUND_FIELDS, extrasaction="ignore")
        if new_rounds:
            self._round_writer.writeheader()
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
        self._round_writer.writerow(jsonable(row))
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
        write_text_atomic(self.path / SUMMARY, json.dumps(jsonable(summary), indent=2, sort_keys=True) + "\n")

    def close(self) -> None:
        for f in (self._attempts, self._transitions, self._rounds):
            if not f.closed:
                f.close()

    def __enter__(self) -> RunFolder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_jsonl(path: Path) -> tuple[list[dict[str, Any]], list[str]]:
    """Rows of a JSON-lines file and warnings; a torn last line (crash mid-write) is skipped with a
    warning, a bad line elsewhere is an error naming the line."""
    if not path.is_file():
        raise RunFolderError(f"{path} does not exist")
    lines = path.read_text(encoding="utf-8").split("\n")
    rows, warnings = [], []
    last = max((i for i, ln in enumerate(lines) if ln.strip()), default=-1)
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError as exc:
            if i == last and not path.read_bytes().endswith(b"\n"):
                warnings.append(f"{path.name}: line {i + 1} is incomplete (the run stopped mid-write); skipped")
                continue
            raise RunFolderError(f"{path}: line {i + 1} is not valid JSON: {exc}") from None
    return rows, warnings


def read_rounds(path: Path) -> list[dict[str, Any]]:
    if not path.is_file():
        return []
    with open(path, encoding="utf-8", newline="") as f:
        rows = list(csv.DictReader(f))
    out = []
    for r in rows:
        if None in r.values():  # torn last row
            continue
        row: dict[str, Any] = dict(r)
        for k, kind in ROUND_COLUMNS.items():
            if kind is not str:
                row[k] = kind(row[k]) if row.get(k) not in (None, "") else None
        out.append(row)
    return out


def load_run(path: str | Path) -> tuple[list[dict[str, Any]], list[dict[str, Any]], list[str]]:
    """(attempt rows, round rows, warnings) of a run folder."""
    p = Path(path)
    if not p.is_dir():
        raise RunFolderError(f"run folder {p} does not exist")
    attempts, warnings = read_jsonl(p / ATTEMPTS)
    return attempts, read_rounds(p / ROUNDS), warnings
