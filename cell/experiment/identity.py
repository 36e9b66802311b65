"""What a run started with (``identity.json``, written once, with the folder): its config as
resolved (``supervisor.rounds`` aside: a resume may add rounds) and the code's version. ``cell run
--resume`` refuses a config.toml whose values were edited since, and warns (and records in
``resumes.jsonl``) where only the code changed: keys a newer version added, filled with its
defaults, or another commit. An edited seed or object count was continued silently, and the
rewritten config.toml then claimed every round ran with it."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path
from typing import Any

import cell
from cell.config import CellConfig
from cell.experiment.rows import RunFolderError
from robots.fileio import write_text_atomic

IDENTITY = "identity.json"


def _flat(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        out.update(_flat(v, key + ".") if isinstance(v, dict) else {key: v})
    return out


def config_values(config: CellConfig) -> dict[str, Any]:
    values = _flat(json.loads(config.model_dump_json()))
    values.pop("supervisor.rounds", None)
    return values


def code_version() -> str:
    """The package version and, in a git checkout, its commit (and '+changes' when it has some)."""
    here = Path(cell.__file__).resolve().parent
    try:
        run = lambda *a: subprocess.run(  # noqa: E731
            ["git", "-C", str(here), *a], capture_output=True, text=True, timeout=5, check=True
        ).stdout.strip()
        commit = run("rev-parse", "--short=12", "HEAD")
        dirty = "+changes" if run("status", "--porcelain", "--untracked-files=no") else ""
        return f"{cell.__version__} {commit}{dirty}"
    except (OSError, subprocess.SubprocessError):
        return cell.__version__


def record_identity(folder: Path, config: CellConfig) -> None:
    if (folder / IDENTITY).exists():
        return
    record = {"code": code_version(), "config": config_values(config)}
    write_text_atomic(folder / IDENTITY, json.dumps(record, indent=1, sort_keys=True) + "\n")


def check_identity(folder: Path, config: CellConfig) -> dict[str, Any]:
    """Refuse a config edited since the run started; what changed with the code, for the log."""
    p = folder / IDENTITY
    if not p.exists():
        return {}
    try:
        first = json.loads(p.read_text(encoding="utf-8"))
        was, code = dict(first["config"]), str(first["code"])
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise RunFolderError(f"{p} cannot be read: {exc}") from None
    now = config_values(config)
    edited = sorted(k for k in was if k in now and now[k] != was[k])
    if edited:
        shown = "; ".join(f"{k}: {was[k]!r} -> {now[k]!r}" for k in edited[:5])
        raise RunFolderError(
            f"--resume {folder}: its config.toml was edited since the run started ({shown}): the rounds so far ran"
            " with the first values; put them back, or start a new run with the new config"
        )
    changed: dict[str, Any] = {}
    added = sorted(set(now) - set(was))
    if added:
        changed["config_keys_added"] = added  # a newer version's settings, at their defaults
    now_code = code_version()  # a git call: once
    if now_code != code:
        changed["code"] = {"started": code, "now": now_code}
    return changed
