#!/usr/bin/env python3
"""Compare two run folders row by row (``cell.experiment.compare``): exit 0 when attempts.jsonl,
transitions.jsonl and rounds.csv are identical apart from wall-clock timing fields, else print the
first differences and exit 1.

    python3 scripts/compare_runs.py BEFORE AFTER          # two run folders, or two folders of runs
    python3 scripts/compare_runs.py --legacy BEFORE AFTER # BEFORE written before the typed record fields
"""

from __future__ import annotations

import sys
from pathlib import Path

from cell.experiment.compare import compare_folders

if __name__ == "__main__":
    args = sys.argv[1:]
    legacy = "--legacy" in args
    paths = [a for a in args if a != "--legacy"]
    sys.exit(1 if compare_folders(Path(paths[0]), Path(paths[1]), legacy) else 0)
