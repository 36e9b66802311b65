"""``cell report RUNS --failures``: the failure classes of runs' attempts (docs/failures.md), per
run (one scorer each) and per object in the Table II layout, from the rows only.

A class that every scorer shows on the same objects is the cell's (it could not execute the grasp,
or no grasp of that kind can work); one that differs between scorers is the scorers' choice."""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

from cell.experiment.failure_classes import CLASSES, FAILURE_KEY
from cell.experiment.metrics import attempt_success, countable_attempts

UNCLASSIFIED = "(unclassified)"  # a failed attempt without a class (no probe: hardware, floating hand)

# short names for the per-object table
SHORT = {
    "palm_or_wrist_contact": "palm",
    "neighbour_collision": "neighbour",
    "knocked_before_close": "knocked",
    "protective_stop": "pstop",
    "approach_blocked": "blocked",
    "closed_on_nothing": "nothing",
    "wider_than_opening": "wide",
    "squeezed_out_in_close": "squeezed",
    "slipped_in_lift": "slipped",
    "lifted_but_touching_table": "on_table",
    "let_go_after_verify": "let_go",
    "dropped_in_transit": "dropped",
    "missed_the_bin": "off_bin",
    "other": "other",
    UNCLASSIFIED: "unclassified",
}


def failure_of(row: dict[str, Any]) -> str | None:
    """The class of an attempt that failed (or held but did not deliver), else None."""
    f = row.get("extra", {}).get(FAILURE_KEY)
    if isinstance(f, dict):
        return str(f.get("class"))
    return None if attempt_success(row) else UNCLASSIFIED


def failure_counts(folder: Path) -> tuple[Counter[str], dict[str, Counter[str]], int]:
    """(class -> count, object -> class -> count, attempts) of one run folder."""
    attempts = countable_attempts(folder)  # those the main table counts (finished rounds, labelled)
    total: Counter[str] = Counter()
    per_object: dict[str, Counter[str]] = {}
    for row in attempts:
        cls = failure_of(row)
        if cls is None:
            continue
        total[cls] += 1
        name = str(row.get("extra", {}).get("object") or "(no object)")
        per_object.setdefault(name, Counter())[cls] += 1
    return total, per_object, len(attempts)


def _ordered(classes: set[str]) -> list[str]:
    return [c for c in [*CLASSES, UNCLASSIFIED] if c in classes]


def failures_tables(runs: dict[str, Path], table: Any, markdown: bool = False) -> str:
    """Classes x runs (counts, with the share of that run's attempts), then objects x runs (the
    classes of each object's failures). ``table(head, rows, markdown)`` formats a table."""
    data = {label: failure_counts(d) for label, d in runs.items()}
    classes = _ordered({c for total, _, _ in data.values() for c in total})
    rows = []
    for c in classes:
        cells = []
        for total, _, n in data.values():
            k = total.get(c, 0)
            cells.append(f"{k} ({100.0 * k / n:.0f}%)" if n and k else "0")
        rows.append([c, *cells])
    rows.append(["failed attempts / attempts", *(f"{sum(t.values())}/{n}" for t, _, n in data.values())])
    parts = [table(["failure class", *data], rows, markdown)]
    objects = sorted({o for _, per, _ in data.values() for o in per})
    obj_rows = []
    for o in objects:
        cells = []
        for _, per, _ in data.values():
            c = per.get(o)
            cells.append(", ".join(f"{SHORT.get(k, k)} {v}" for k, v in c.most_common()) if c else "-")
        obj_rows.append([o, *cells])
    if obj_rows:
        parts.append(table(["object (failures)", *data], obj_rows, markdown))
    return "\n\n".join(parts)
