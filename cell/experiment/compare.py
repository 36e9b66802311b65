"""Compare two run folders row by row: attempts.jsonl, transitions.jsonl and rounds.csv must be
identical apart from wall-clock timing fields (and the traceback text of a crashed stage, whose file
paths move with the code). ``scripts/compare_runs.py`` is its command line.

``legacy``: the first folder's attempt rows were written before the typed record fields (VERIFY's
verdict in ``extra.success``, the runner's ``extra.grasp_started`` flag); they are read as the
typed ``verify_success`` field (the flag, now a context counter, dropped) before comparing.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

WALL_KEYS = {"wall_s", "state_wall_s", "plan_timings", "rrd_bytes_attempt", "rrd_bytes_total"}


def _is_wall(key: str) -> bool:
    return key in WALL_KEYS or key.endswith("_wall_s")


def normalise(value: Any) -> Any:
    if isinstance(value, dict):
        out = {}
        for k, v in value.items():
            if _is_wall(k):
                continue
            if k == "error" and isinstance(v, str):  # a traceback: keep its last line only
                v = v.strip().splitlines()[-1] if v.strip() else v
            out[k] = normalise(v)
        return out
    if isinstance(value, list):
        return [normalise(v) for v in value]
    return value


def upgrade(row: dict[str, Any]) -> dict[str, Any]:
    extra = dict(row.get("extra") or {})
    row = dict(row)
    row["verify_success"] = extra.pop("success", None)
    extra.pop("grasp_started", None)
    row["extra"] = extra
    return row


def rows(folder: Path, name: str, legacy: bool = False) -> list[Any]:
    path = folder / name
    if not path.exists():
        return []
    if name.endswith(".csv"):
        with open(path, newline="") as f:
            return [normalise(dict(r)) for r in csv.DictReader(f)]
    out = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    if legacy and name == "attempts.jsonl":
        out = [upgrade(r) for r in out]
    return [normalise(r) for r in out]


def diff(a: Any, b: Any, where: str, out: list[str]) -> None:
    if type(a) is not type(b):
        out.append(f"{where}: {a!r} != {b!r}")
    elif isinstance(a, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                out.append(f"{where}.{k}: only in {'after' if k in b else 'before'}")
            else:
                diff(a[k], b[k], f"{where}.{k}", out)
    elif isinstance(a, list):
        if len(a) != len(b):
            out.append(f"{where}: {len(a)} vs {len(b)} items")
        for i, (x, y) in enumerate(zip(a, b, strict=False)):
            diff(x, y, f"{where}[{i}]", out)
    elif a != b:
        out.append(f"{where}: {a!r} != {b!r}")


def runs(root: Path) -> dict[str, Path]:
    if (root / "attempts.jsonl").exists():
        return {".": root}
    return {p.name: p for p in sorted(root.iterdir()) if (p / "attempts.jsonl").exists()}


def compare_folders(before: Path, after: Path, legacy: bool = False, echo: bool = True) -> list[str]:
    ra, rb = runs(before), runs(after)
    problems: list[str] = []
    if set(ra) != set(rb):
        problems.append(f"run folders differ: {sorted(ra)} vs {sorted(rb)}")
    for name in sorted(set(ra) & set(rb)):
        for f in ("attempts.jsonl", "transitions.jsonl", "rounds.csv"):
            found: list[str] = []
            diff(rows(ra[name], f, legacy), rows(rb[name], f), f"{name}/{f}", found)
            problems += found
            if echo:
                print(f"{name}/{f}: {'identical' if not found else f'{len(found)} differences'}")
    if echo:
        for p in problems[:40]:
            print("  " + p)
    return problems
