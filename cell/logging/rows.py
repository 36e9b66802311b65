"""Attempt and round rows as text people read: one line each, and a Markdown table of attempts.
The recording shows these (``attempts/log``, ``attempts/table``, ``rounds/log``); ``cell replay
--summary`` prints the same state sequences."""

from __future__ import annotations

from typing import Any

STATE_ABBREV = {
    "PERCEIVE": "P",
    "SAMPLE": "S",
    "SCORE": "Sc",
    "PLAN": "Pl",
    "GRASP": "G",
    "VERIFY": "V",
    "DROP": "D",
    "RECOVER": "R",
    "FAULT": "F",
    "DONE": "X",
}


def state_sequence(row: dict[str, Any]) -> str:
    return ">".join(STATE_ABBREV.get(t["source"], t["source"]) for t in row.get("transitions", []))


def verify_ok(row: dict[str, Any]) -> bool:
    return bool(row["verify_success"] if "verify_success" in row else row.get("extra", {}).get("success"))


def attempt_outcome(row: dict[str, Any]) -> str:
    return f"{'success' if verify_ok(row) else 'failure'} ({row.get('verify_outcome') or '-'})"


def _score(row: dict[str, Any]) -> str:
    s = (row.get("grasp") or {}).get("score")
    return "-" if s is None else f"{float(s):.3f}"


def _seconds(row: dict[str, Any], key: str) -> str:
    v = (row.get("timings") or {}).get(key)
    return "-" if v is None else f"{float(v):.2f} s"


def attempt_line(row: dict[str, Any]) -> str:
    """``round 0 attempt 2: score 0.731, VERIFY success (holding); decision 0.62 s; P>S>Sc>Pl>G>V>D``"""
    extra = row.get("extra") or {}
    parts = [
        f"round {row.get('round_index', 0)} attempt {row.get('attempt_index', 0)}: score {_score(row)}",
        f"VERIFY {attempt_outcome(row)}",
    ]
    if extra.get("candidates") is not None:
        parts.append(f"{extra['candidates']} candidates")
    parts.append(f"decision {_seconds(row, 'decision_wall_s')}")
    return ", ".join(parts[:2]) + "; " + "; ".join(parts[2:]) + f"; {state_sequence(row)}"


def attempts_markdown(rows: list[dict[str, Any]]) -> str:
    """The attempts of a round as a Markdown table."""
    head = "| attempt | score | VERIFY | planning | decision | states |\n|---:|---:|---|---|---:|---|"
    lines = [
        f"| {r.get('attempt_index', 0)} | {_score(r)} | {attempt_outcome(r)} | {r.get('planning_outcome') or '-'}"
        f" | {_seconds(r, 'decision_wall_s')} | {state_sequence(r)} |"
        for r in rows
    ]
    return "\n".join([head, *lines])


def round_line(row: dict[str, Any]) -> str:
    """``round 3: 5 attempts, 4 successes; 4 of 5 objects removed; ended DONE (area_clear: ...)``"""
    return (
        f"round {row.get('round_index')}: {row.get('attempts')} attempts, {row.get('successes')} successes; "
        f"{row.get('objects_removed')} of {row.get('objects_placed')} objects removed; "
        f"ended {row.get('end_state')} ({row.get('end_reason')})"
    )
