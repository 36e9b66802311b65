"""`cell run --resume RUN_DIR`: finish a run that stopped (killed, machine rebooted, session over).

A round is done when its row is in rounds.csv (written after its last attempt). The attempt and
transition rows of a round that had started but not finished are dropped (files rewritten
atomically, their execution files deleted) and that round runs again from its scene seed, so each
round counts once. The remaining rounds run as ``cell.experiment.parallel`` units: a fresh cell
and world per round, the scene seed ``scene.seed + r``, the same as in an uninterrupted run (a
round never depends on the rounds before it). The config is the run folder's own config.toml;
``--rounds`` may raise the round count to extend a finished run. Every resume appends a row to
``resumes.jsonl`` (when, rounds already done, rows dropped).
"""

from __future__ import annotations

import datetime as _dt
import json
from dataclasses import dataclass
from pathlib import Path

from cell.config import CellConfig, ConfigError, load_config
from cell.experiment.runfolder import ATTEMPTS, CONFIG, ROUNDS, TRANSITIONS, RunFolderError, read_jsonl, read_rounds
from robots.fileio import write_text_atomic

RESUMES = "resumes.jsonl"


@dataclass(frozen=True)
class ResumePlan:
    folder: Path
    config: CellConfig
    done: frozenset[int]  # round indices already in rounds.csv
    todo: tuple[int, ...]  # round indices still to run, in order
    dropped_attempts: int  # rows of the unfinished round that were removed
    dropped_transitions: int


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


def _rewrite_jsonl(path: Path, keep: list[dict]) -> None:
    write_text_atomic(path, "".join(json.dumps(r, sort_keys=True) + "\n" for r in keep))


def _round_index(row: dict, path: Path, i: int) -> int:
    try:
        return int(row["round_index"])
    except (KeyError, TypeError, ValueError):
        raise RunFolderError(f"{path}: row {i + 1} has no valid round_index ({row.get('round_index')!r})") from None


def prepare(folder: Path, rounds: int | None = None) -> ResumePlan:
    """Read the folder, drop the rows of its unfinished round, say which rounds are left."""
    cfg = load_run_config(folder, rounds)
    try:
        done_rows = read_rounds(folder / ROUNDS)
    except ValueError as exc:
        raise RunFolderError(f"{folder / ROUNDS}: {exc}") from None
    done = frozenset(_round_index(r, folder / ROUNDS, i) for i, r in enumerate(done_rows))
    dropped_a = dropped_t = 0
    if (folder / ATTEMPTS).is_file():
        attempts, _ = read_jsonl(folder / ATTEMPTS)  # a torn last line is dropped here too
        rounds_of = [_round_index(a, folder / ATTEMPTS, i) for i, a in enumerate(attempts)]
        keep = [a for a, r in zip(attempts, rounds_of, strict=True) if r in done]
        dropped_a = len(attempts) - len(keep)
        for a, r in zip(attempts, rounds_of, strict=True):
            name = (a.get("extra") or {}).get("execution_file")
            if r not in done and isinstance(name, str):
                (folder / name).unlink(missing_ok=True)
        if dropped_a or not (folder / ATTEMPTS).read_bytes().endswith(b"\n"):
            _rewrite_jsonl(folder / ATTEMPTS, keep)
    if (folder / TRANSITIONS).is_file():
        trans, _ = read_jsonl(folder / TRANSITIONS)
        keep_t = [
            t
            for i, t in enumerate(trans)
            if t.get("round_index") is None or _round_index(t, folder / TRANSITIONS, i) in done
        ]
        dropped_t = len(trans) - len(keep_t)
        if dropped_t:
            _rewrite_jsonl(folder / TRANSITIONS, keep_t)
    todo = tuple(r for r in range(cfg.supervisor.rounds) if r not in done)
    return ResumePlan(folder, cfg, done, todo, dropped_a, dropped_t)


def record(plan: ResumePlan) -> None:
    row = {
        "time": _dt.datetime.now(_dt.UTC).isoformat(),
        "rounds_done": len(plan.done),
        "rounds_to_run": list(plan.todo),
        "dropped_attempts": plan.dropped_attempts,
        "dropped_transitions": plan.dropped_transitions,
        "rounds": plan.config.supervisor.rounds,
    }
    with open(plan.folder / RESUMES, "a", encoding="utf-8") as f:
        f.write(json.dumps(row, sort_keys=True) + "\n")
