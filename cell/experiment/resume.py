"""`cell run --resume RUN_DIR`: finish a run that stopped (killed, machine rebooted, session over).

A round is done when its row is in rounds.csv (written after its last attempt). The attempt and
transition rows of a round that had started but not finished are dropped (files rewritten
atomically, their execution files deleted) and that round runs again from its scene seed, so each
round counts once. The remaining rounds run as ``cell.experiment.parallel`` units: a fresh cell
and world per round, the scene seed ``scene.seed + r``, the same as in an uninterrupted run (a
round never depends on the rounds before it). Rounds that finished and waited in the folder's
spool (``cell.experiment.spool``) for a lower round are taken in, not run again. The config is
the run folder's own config.toml; ``--rounds`` may raise the round count to extend a finished
run. Every resume that starts (its start checks passed, the folder open) appends a row to
``resumes.jsonl`` (when, rounds already done, rows dropped); a refused one appends none.
"""

from __future__ import annotations

import datetime as _dt
import json
import logging
from dataclasses import dataclass, field
from pathlib import Path

from cell.config import CellConfig, ConfigError, load_config, read_config_file, relative_paths
from cell.experiment import spool
from cell.experiment.hardware.camera_record import check_camera
from cell.experiment.identity import check_identity
from cell.experiment.rows import check_attempts, rewrite_jsonl, round_index_of, verify_digests
from cell.experiment.runfolder import (
    ATTEMPTS,
    CONFIG,
    EXECUTIONS,
    ROUNDS,
    TRANSITIONS,
    RunFolderError,
    folder_lock,
    read_jsonl,
    read_rounds,
)
from cell.experiment.weights_record import check_weights

RESUMES = "resumes.jsonl"
log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ResumePlan:
    folder: Path
    config: CellConfig
    done: frozenset[int]  # round indices already in rounds.csv
    todo: tuple[int, ...]  # round indices still to run, in order
    dropped_attempts: int  # rows of the unfinished round that were removed
    dropped_transitions: int
    changed: dict[str, object] = field(default_factory=dict)  # what the code changed since (identity)
    spooled: frozenset[int] = frozenset()  # finished, waiting in the spool for a lower round: not run again


def run_folders(out: Path) -> list[Path]:
    """The run folders under ``out``: ``out`` itself when it holds a config.toml, else its
    subfolders that do (a scorer comparison writes one per scorer, all configs up front)."""
    if not out.is_dir():
        raise RunFolderError(f"--resume {out}: no such folder")
    if (out / CONFIG).is_file():
        return [out]
    subs = sorted(p for p in out.iterdir() if p.is_dir() and (p / CONFIG).is_file())
    if not subs:
        raise RunFolderError(f"--resume {out}: neither it nor a subfolder holds a {CONFIG}; not a run folder")
    return subs


def load_run_config(folder: Path, rounds: int | None = None) -> CellConfig:
    try:
        _refuse_relative_paths(folder)
        cfg = load_config(folder / CONFIG)
    except ConfigError as exc:
        raise RunFolderError(f"--resume {folder}: {exc}") from None
    if rounds is not None:
        if rounds < cfg.supervisor.rounds:
            raise RunFolderError(
                f"--rounds {rounds}: {folder} was started with {cfg.supervisor.rounds} rounds;"
                " a resume can only add rounds"
            )
        cfg = cfg.model_copy(update={"supervisor": cfg.supervisor.model_copy(update={"rounds": rounds})})
    return cfg


def _refuse_relative_paths(folder: Path) -> None:
    """A config.toml written before paths were made absolute names them relative to the directory
    that run started in, which nothing records: reading them from here is a guess (a review's resume
    from another directory read another cell's calibration)."""
    rel = relative_paths(read_config_file(folder / CONFIG))
    if rel:
        named = ", ".join(f"{k} = {v!r}" for k, v in rel.items())
        raise RunFolderError(
            f"--resume {folder}: its {CONFIG} names {named} relative to the directory the run was started "
            f"in, which the folder does not record; write the absolute path into {folder / CONFIG} to "
            "resume it, or start a new run"
        )


def _own_file(folder: Path, name: object, where: str) -> Path | None:
    """The execution file a row names, which must lie in the folder's executions/ (a row that
    points anywhere else is refused: a resume deletes these files)."""
    if not isinstance(name, str):
        return None
    target = (folder / name).resolve()
    if not target.is_relative_to((folder / EXECUTIONS).resolve()):
        raise RunFolderError(f"{folder / ATTEMPTS}: {where}: execution_file {name!r} points outside the run folder")
    return target


def prepare(folder: Path, rounds: int | None = None) -> ResumePlan:
    """Read the folder, drop the rows of its unfinished round, say which rounds are left (holding the
    folder's lock: no other process may write it meanwhile)."""
    cfg = load_run_config(folder, rounds)
    check_camera(folder, cfg)  # before any row is dropped: a refused resume changes nothing
    check_weights(folder, cfg)
    changed = check_identity(folder, cfg)
    for what, how in changed.items():
        log.warning("--resume %s: %s since the run started: %s", folder, what.replace("_", " "), how)
    with folder_lock(folder):
        # the rows as summary.json counted them, before anything is dropped: a rounds.csv that lost
        # a finished round's row had that round's rows deleted and run again, then the folder refused
        verify_digests(folder)
        done = frozenset(int(r["round_index"]) for r in read_rounds(folder / ROUNDS)[0])
        dropped_a = _drop_unfinished_attempts(folder, done)
        dropped_t = _drop_unfinished_transitions(folder, done)
        spooled = spool.scan(folder, done)
    todo = tuple(r for r in range(cfg.supervisor.rounds) if r not in done and r not in spooled)
    return ResumePlan(folder, cfg, done, todo, dropped_a, dropped_t, changed, spooled)


def _drop_unfinished_attempts(folder: Path, done: frozenset[int]) -> int:
    if not (folder / ATTEMPTS).is_file():
        return 0
    attempts, _ = read_jsonl(folder / ATTEMPTS)  # a torn last line is dropped here too
    check_attempts(attempts, folder / ATTEMPTS)
    stale = [(i, a) for i, a in enumerate(attempts) if a["round_index"] not in done]
    files = [_own_file(folder, a.get("extra", {}).get("execution_file"), f"row {i + 1}") for i, a in stale]
    for f in files:  # every name checked before any file is deleted
        if f is not None:
            f.unlink(missing_ok=True)
    if stale or not (folder / ATTEMPTS).read_bytes().endswith(b"\n"):
        rewrite_jsonl(folder / ATTEMPTS, lambda a: a["round_index"] in done)
    return len(stale)


def _drop_unfinished_transitions(folder: Path, done: frozenset[int]) -> int:
    if not (folder / TRANSITIONS).is_file():
        return 0
    path = folder / TRANSITIONS
    trans, _ = read_jsonl(path)
    for i, t in enumerate(trans):
        if t.get("round_index") is not None:
            round_index_of(t, path, i)
    stale = sum(t.get("round_index") is not None and t["round_index"] not in done for t in trans)
    if stale or not path.read_bytes().endswith(b"\n"):
        rewrite_jsonl(path, lambda t: t.get("round_index") is None or t["round_index"] in done)
    return stale


def record(plan: ResumePlan) -> None:
    row = {
        "time": _dt.datetime.now(_dt.UTC).isoformat(),
        "rounds_done": len(plan.done),
        "rounds_to_run": list(plan.todo),
        "dropped_attempts": plan.dropped_attempts,
        "dropped_transitions": plan.dropped_transitions,
        "rounds": plan.config.supervisor.rounds,
        **plan.changed,
    }
    with open(plan.folder / RESUMES, "a", encoding="utf-8") as f:
        f.write(json.dumps(row, sort_keys=True) + "\n")
