"""The scorer's weights a run scored with, kept in its run folder (``weights.json``): the file's
path and SHA-256. ``cell run --resume`` refuses weights that changed since (a retrained ``best.pt``
copied over the same path): the rounds before the cut were scored by the recorded ones, and a run
that mixes two models measures neither."""

from __future__ import annotations

import json
from pathlib import Path

from cell.config import CellConfig
from cell.experiment.rows import RunFolderError, file_sha256
from cell.scoring.scorers import weights_file
from robots.fileio import write_text_atomic

WEIGHTS = "weights.json"


def record_weights(folder: Path, config: CellConfig) -> None:
    """Write ``weights.json`` (atomically) unless the folder has one (a resume keeps the first's)."""
    path = weights_file(config.scoring)
    if path is None or (folder / WEIGHTS).exists() or not path.is_file():
        return  # a missing file is the scorer's error to raise, naming it
    record = {"scorer": config.scoring.scorer, "weights": str(path), "sha256": file_sha256(path, "scoring.weights")}
    write_text_atomic(folder / WEIGHTS, json.dumps(record, indent=2, sort_keys=True) + "\n")


def check_weights(folder: Path, config: CellConfig) -> None:
    """Refuse to resume ``folder`` with weights other than those its rounds were scored with (by
    content: the shipped file of another checkout is the same weights)."""
    p = folder / WEIGHTS
    if not p.exists():
        return
    try:
        recorded = json.loads(p.read_text(encoding="utf-8"))
        sha, was = str(recorded["sha256"]), str(recorded["weights"])
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError) as exc:
        raise RunFolderError(f"{p} cannot be read: {exc}") from None
    path = weights_file(config.scoring)
    now = None if path is None or not path.is_file() else file_sha256(path, "scoring.weights")
    if now != sha:
        raise RunFolderError(
            f"--resume {folder}: the scorer's weights changed since the run started: {path} has SHA-256 {now}, but "
            f"{p} recorded {was} with SHA-256 {sha}; put those weights back to finish this run, or start a new run"
        )
