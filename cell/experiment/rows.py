"""Reading a run folder's rows back: every row checked, every problem named by file and line.

What is tolerated is what a crash leaves: the last line of an append-only file cut mid-write (no
newline at its end; of rounds.csv, the last row, which an older version could write over several
lines) is skipped with a warning, and repaired (``repair_tail``) before anything is appended after it.
Everything else is an error naming the file, the line and what is wrong: a line that is not UTF-8
or not a JSON object, a missing or non-integer index, a value of the wrong type, a row that is
there twice. And the rows a finished round summarised must still be the rows
it summarised: ``summary.json`` keeps each file's length and SHA-256 at that moment, and a file
whose first bytes no longer match (changed, truncated, corrupted) is refused.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
from pathlib import Path
from typing import Any

from cell.errors import UserError
from cell.experiment.failure_classes import FAILURE_KEY, check_failure

ATTEMPTS = "attempts.jsonl"
TRANSITIONS = "transitions.jsonl"
ROUNDS = "rounds.csv"
SUMMARY = "summary.json"
DIGESTED = (ATTEMPTS, TRANSITIONS, ROUNDS)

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


def file_sha256(path: Path, named: str) -> str:
    """The SHA-256 of a file a run folder records (``named``: the config field that names it)."""
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError as exc:
        raise RunFolderError(f"{named} {path} cannot be read: {exc.strerror or exc}") from None


def _lines(path: Path) -> tuple[list[bytes], bool]:
    """The file's lines (without newlines) and whether its last line is torn (no final newline)."""
    if not path.is_file():
        raise RunFolderError(f"{path} does not exist")
    data = path.read_bytes()
    torn = bool(data) and not data.endswith(b"\n")
    return data.split(b"\n")[: None if torn else -1] if data else [], torn


def read_jsonl(path: Path) -> tuple[list[dict[str, Any]], list[str]]:
    """Rows of a JSON-lines file (each a JSON object) and warnings; a torn last line is skipped with
    a warning, a bad line elsewhere is an error naming the line."""
    pairs, warnings = _read_jsonl_lines(path)
    return [row for _, row in pairs], warnings


def rewrite_jsonl(path: Path, keep: Any) -> int:
    """Rewrite a JSON-lines file with only the rows ``keep(row)`` accepts, each line's bytes as
    they were (so that what summary.json counted still matches); returns the rows dropped."""
    from robots.fileio import write_bytes_atomic

    pairs, _ = _read_jsonl_lines(path)
    kept = [raw for raw, row in pairs if keep(row)]
    write_bytes_atomic(path, b"".join(raw + b"\n" for raw in kept))
    return len(pairs) - len(kept)


def _read_jsonl_lines(path: Path) -> tuple[list[tuple[bytes, dict[str, Any]]], list[str]]:
    lines, torn = _lines(path)
    rows: list[tuple[bytes, dict[str, Any]]] = []
    warnings = []
    for i, raw in enumerate(lines):
        if torn and i == len(lines) - 1:
            if raw.strip():
                warnings.append(f"{path.name}: line {i + 1} is incomplete (the run stopped mid-write); skipped")
            continue
        if not raw.strip():
            continue
        try:
            row = json.loads(raw.decode("utf-8"))
        except UnicodeDecodeError:
            raise RunFolderError(f"{path}: line {i + 1} is not UTF-8 text") from None
        except json.JSONDecodeError as exc:
            raise RunFolderError(f"{path}: line {i + 1} is not valid JSON: {exc}") from None
        if not isinstance(row, dict):
            raise RunFolderError(f"{path}: line {i + 1} is {type(row).__name__}, not a JSON object")
        rows.append((raw, row))
    return rows, warnings


def _int(value: Any, path: Path, where: str, key: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise RunFolderError(f"{path}: {where} has no valid {key} ({value!r})")
    return value


def check_attempts(rows: list[dict[str, Any]], path: Path) -> None:
    """Attempt rows: integer round and attempt indices, a dict ``extra`` and a list of transitions,
    each (round, attempt) once."""
    seen: set[tuple[int, int]] = set()
    for i, r in enumerate(rows):
        where = f"row {i + 1}"
        key = (
            _int(r.get("round_index"), path, where, "round_index"),
            _int(r.get("attempt_index"), path, where, "attempt_index"),
        )
        if not isinstance(r.get("extra", {}), dict) or not isinstance(r.get("transitions", []), list):
            raise RunFolderError(f"{path}: {where}: 'extra' must be an object and 'transitions' a list")
        if not isinstance(r.get("timings", {}), dict):
            raise RunFolderError(f"{path}: {where}: 'timings' must be an object")
        extra = r.get("extra", {})
        if FAILURE_KEY in extra and (why := check_failure(extra[FAILURE_KEY])) is not None:
            raise RunFolderError(f"{path}: {where}: {why}")
        if key in seen:
            raise RunFolderError(f"{path}: {where}: round {key[0]}, attempt {key[1]} is there twice")
        seen.add(key)


def round_index_of(row: dict[str, Any], path: Path, i: int) -> int:
    return _int(row.get("round_index"), path, f"row {i + 1}", "round_index")


def read_rounds(path: Path) -> tuple[list[dict[str, Any]], list[str]]:
    """Rows of rounds.csv with their columns typed (``ROUND_COLUMNS``), and warnings; a torn last
    row is skipped with a warning; each round once."""
    if not path.is_file():
        return [], []
    data = path.read_bytes()
    whole = whole_rows_length(data)
    warnings = []
    if data[whole:].strip():
        warnings.append(f"{path.name}: the last row is incomplete (the run stopped mid-write); skipped")
    try:
        text = data[:whole].decode("utf-8")
    except UnicodeDecodeError:
        raise RunFolderError(f"{path}: not UTF-8 text") from None
    reader = csv.DictReader(io.StringIO(text))
    header = reader.fieldnames
    if not header:
        raise RunFolderError(f"{path}: no header row")
    if "round_index" not in header:
        raise RunFolderError(f"{path}: the header {header} has no round_index column")
    out, seen = [], set()
    for n, r in enumerate(reader, start=2):
        if None in r or None in r.values():
            raise RunFolderError(f"{path}: row {n} does not have the header's {len(header)} columns")
        row: dict[str, Any] = dict(r)
        for k, kind in ROUND_COLUMNS.items():
            if kind is not str and k in row:
                row[k] = _typed(row[k], kind, path, n, k)
        if row["round_index"] is None:
            raise RunFolderError(f"{path}: row {n} has no round_index")
        if row["round_index"] in seen:
            raise RunFolderError(f"{path}: row {n}: round {row['round_index']} is there twice")
        seen.add(row["round_index"])
        out.append(row)
    return out, warnings


def _typed(value: str, kind: type, path: Path, n: int, key: str) -> Any:
    if value in (None, ""):
        return None
    try:
        return kind(value)
    except ValueError:
        raise RunFolderError(f"{path}: row {n}, column {key}: {value!r} is not {kind.__name__}") from None


# --- integrity of what the summary counted ------------------------------------------------------
def file_digests(folder: Path) -> dict[str, dict[str, Any]]:
    """Length and SHA-256 of each append-only file as it is now (recorded in summary.json)."""
    out = {}
    for name in DIGESTED:
        p = folder / name
        if p.is_file():
            data = p.read_bytes()
            out[name] = {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}
    return out


def verify_digests(folder: Path) -> None:
    """Refuse a file whose first bytes are no longer those that summary.json counted."""
    s = folder / SUMMARY
    if not s.is_file():
        return
    try:
        digests = json.loads(s.read_text(encoding="utf-8")).get("file_digests") or {}
    except (UnicodeDecodeError, json.JSONDecodeError, AttributeError):
        raise RunFolderError(f"{s} is unreadable; delete it to recompute it from the rows") from None
    for name, d in digests.items():
        p = folder / name
        if name not in DIGESTED or not isinstance(d, dict):
            continue
        n = int(d.get("bytes", 0))
        if n > 0 and not p.is_file():
            raise RunFolderError(f"{p} is missing: summary.json counted {n} bytes of it")
        data = p.read_bytes() if p.is_file() else b""
        if len(data) < n or hashlib.sha256(data[:n]).hexdigest() != d.get("sha256"):
            raise RunFolderError(
                f"{p}: its first {n} bytes are not those summary.json counted (changed, truncated or corrupted "
                "after the round was written)"
            )


def load_run(path: str | Path) -> tuple[list[dict[str, Any]], list[dict[str, Any]], list[str]]:
    """(attempt rows, round rows, warnings) of a run folder, checked."""
    p = Path(path)
    if not p.is_dir():
        raise RunFolderError(f"run folder {p} does not exist")
    verify_digests(p)
    attempts, warnings = read_jsonl(p / ATTEMPTS)
    check_attempts(attempts, p / ATTEMPTS)
    rounds, w = read_rounds(p / ROUNDS)
    if not attempts:
        warnings.append(f"{ATTEMPTS} holds no attempt rows")
    return attempts, rounds, warnings + w


def whole_rows_length(data: bytes) -> int:
    """The length of ``data``'s leading whole csv rows: up to the last newline outside quotes (a
    quoted field may hold newlines: rows.csv of a version that wrote them, so a row torn by a kill
    can span lines)."""
    end = pos = quotes = 0
    for line in data.split(b"\n")[:-1]:
        pos += len(line) + 1
        quotes += line.count(b'"')  # csv doubles a quote inside a field: an even count closes it
        if quotes % 2 == 0:
            end = pos
    return end


def repair_tail(path: Path) -> bool:
    """Cut a torn last row (no final newline; for a csv file, one in an open quote) off an
    append-only file, so that the next row starts on a line of its own; True when something was cut."""
    if not path.is_file():
        return False
    data = path.read_bytes()
    keep = whole_rows_length(data) if path.suffix == ".csv" else data.rfind(b"\n") + 1
    if keep == len(data):
        return False
    with open(path, "r+b") as f:
        f.truncate(keep)
    return True
