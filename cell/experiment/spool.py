"""Finished rounds that wait for a lower round: kept on disk in the run folder, not in memory.

A ``--workers`` run writes its rows in round order, so a round that finishes before a lower one
must wait. It waits here, ``pending/round-NNNNN/`` (its rows already rendered, byte for byte as the
folder's files will hold them, and its execution and recording files), written whole or not at all
(a temporary folder renamed into place). A kill of the parent then loses no finished round:
``--resume`` takes the spooled rounds in instead of running them again, and the parent holds only
their indices, whatever a slow round holds back.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
from pathlib import Path

SPOOL = "pending"
ROWS = "rows.json"  # the round's rendered lines: {"transitions": ..., "attempts": ..., "round": ...}
FILES = "files"  # the round's files, under the names they take in the run folder
FILE_DIRS = ("executions", "recordings")  # where a round's files may go (nothing outside the folder)
_ENTRY = re.compile(r"round-(\d{5,})")


def entry_name(r: int) -> str:
    return f"round-{r:05d}"


def _write_synced(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def put(folder: Path, r: int, lines: dict[str, str], files: dict[str, bytes]) -> None:
    """Spool round ``r``: written under a temporary name, then renamed (a kill leaves it whole or absent)."""
    spool = folder / SPOOL
    tmp = spool / f".{entry_name(r)}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)  # a torn one of an earlier, killed parent
    for name, data in files.items():
        _write_synced(tmp / FILES / _checked(name), data)
    _write_synced(tmp / ROWS, json.dumps(lines, sort_keys=True).encode())
    target = spool / entry_name(r)
    shutil.rmtree(target, ignore_errors=True)
    os.replace(tmp, target)
    _fsync_dir(spool)


def _checked(name: str) -> str:
    """A round's file name, refused unless it lies in one of the folder's file directories."""
    parts = Path(name).parts
    if len(parts) < 2 or parts[0] not in FILE_DIRS or any(p in ("..", "") for p in parts) or Path(name).is_absolute():
        raise ValueError(f"a round's file {name!r} is not under {' or '.join(FILE_DIRS)}/")
    return name


def lines_of(folder: Path, r: int) -> dict[str, str]:
    rows = json.loads((folder / SPOOL / entry_name(r) / ROWS).read_text(encoding="utf-8"))
    return {k: str(rows[k]) for k in ("transitions", "attempts", "round")}


def files_of(folder: Path, r: int) -> list[tuple[str, Path]]:
    """The spooled files of round ``r``: (name in the run folder, where it lies now); links skipped."""
    root = folder / SPOOL / entry_name(r) / FILES
    if not root.is_dir():
        return []
    found = (p for p in sorted(root.rglob("*")) if p.is_file() and not p.is_symlink())
    return [(_checked(p.relative_to(root).as_posix()), p) for p in found]


def drop(folder: Path, r: int) -> None:
    shutil.rmtree(folder / SPOOL / entry_name(r), ignore_errors=True)


def scan(folder: Path, done: frozenset[int]) -> frozenset[int]:
    """The rounds spooled whole in ``folder`` and not yet in its rows; removes the rest (a torn
    temporary one, one whose rows were written before a kill took its spool entry away)."""
    spool = folder / SPOOL
    if not spool.is_dir():
        return frozenset()
    found = set()
    for entry in sorted(spool.iterdir()):
        m = _ENTRY.fullmatch(entry.name)
        r = int(m.group(1)) if m and entry.is_dir() and (entry / ROWS).is_file() else None
        if r is not None and r not in done:
            found.add(r)
        elif entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry, ignore_errors=True)
    return frozenset(found)


def remove_if_empty(folder: Path) -> None:
    with contextlib.suppress(OSError):  # absent, or rounds still wait (a run that stopped)
        (folder / SPOOL).rmdir()
