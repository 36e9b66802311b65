#!/usr/bin/env python3
"""Compare two run folders row by row: attempts.jsonl, transitions.jsonl and rounds.csv must be
identical apart from wall-clock timing fields (and the traceback text of a crashed stage, whose file
paths move with the code). Exit 0 when equal; otherwise print the first differences and exit 1.

    python3 scripts/compare_runs.py BEFORE AFTER          # two run folders, or two folders of runs
    python3 scripts/compare_runs.py --legacy BEFORE AFTER # BEFORE written before the typed record fields

``--legacy``: BEFORE's attempt rows kept VERIFY's verdict in ``extra.success`` and the runner's
``extra.grasp_started`` flag; they are read as the typed ``verify_success`` field (and the flag,
now a context counter, dropped) before comparing.
"""

from __future__ import annotations

import csv
import json
import sys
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


def main(before: Path, after: Path, legacy: bool = False) -> int:
    ra, rb = runs(before), runs(after)
    problems: list[str] = []
    if set(ra) != set(rb):
        problems.append(f"run folders differ: {sorted(ra)} vs {sorted(rb)}")
    for name in sorted(set(ra) & set(rb)):
        for f in ("attempts.jsonl", "transitions.jsonl", "rounds.csv"):
            found: list[str] = []
            diff(rows(ra[name], f, legacy), rows(rb[name], f), f"{name}/{f}", found)
            problems += found
            print(f"{name}/{f}: {'identical' if not found else f'{len(found)} differences'}")
    for p in problems[:40]:
        print("  " + p)
    return 1 if problems else 0


if __name__ == "__main__":
    args = sys.argv[1:]
    legacy = "--legacy" in args
    paths = [a for a in args if a != "--legacy"]
    sys.exit(main(Path(paths[0]), Path(paths[1]), legacy))
