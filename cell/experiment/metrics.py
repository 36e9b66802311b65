"""Clutter-removal metrics computed from a run folder's rows (never from in-memory state, so that
summary.json can always be recomputed from attempts.jsonl and rounds.csv).

GSR (grasp success rate) = successful attempts / attempts. DR (declutter rate, the paper's
completion rate) = objects removed / objects placed. A success is the ground-truth label where the
backend gave one (simulation), else the supervisor's VERIFY outcome; both are reported, and
``label_source`` says which the GSR is (a hardware run has no ground truth: ``verify``).

Each rate comes with its 95% Wilson score interval (``gsr_ci``, ``dr_ci``), which treats the
attempts (objects) as independent trials: an approximation, since attempts within a round share a
scene. About 100 attempts at a rate near 85% give an interval about +-7 points wide.
"""

from __future__ import annotations

import math
import statistics
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

from cell.experiment.runfolder import load_run

# transition outcomes after which the round went on (cell.supervisor.states.RECOVERED)
RECOVERED_EVENTS = ("contact", "protective_stop", "object_lost")


def attempt_success(row: dict[str, Any]) -> bool:
    gt = row.get("ground_truth_success")
    if gt is not None:
        return bool(gt)
    return verify_success(row)


def verify_success(row: dict[str, Any]) -> bool:
    """VERIFY's verdict (rows written before it had its own field kept it in ``extra.success``)."""
    if "verify_success" in row:
        return bool(row["verify_success"])
    return bool(row.get("extra", {}).get("success"))


GROUND_TRUTH, VERIFY, MIXED = "ground truth", "verify", "mixed"


def label_source_of(labelled: int, attempts: int) -> str | None:
    """Where the successes come from: the simulator's ground truth (every attempt labelled), the
    supervisor's VERIFY (none labelled: a real cell), or both (a mix of runs); None without attempts."""
    if attempts == 0:
        return None
    return GROUND_TRUTH if labelled == attempts else VERIFY if labelled == 0 else MIXED


def _rate(num: int, den: int) -> float | None:
    return None if den == 0 else num / den


Z95 = 1.959963984540054  # the standard normal's 97.5% quantile


def wilson_interval(successes: int, trials: int, z: float = Z95) -> tuple[float, float] | None:
    """The Wilson score interval of a binomial rate (95% by default); None without trials, or when
    the counts are not a rate (more successes than trials: a miscount the summary reports)."""
    if trials <= 0 or not 0 <= successes <= trials:
        return None
    p, n = successes / trials, trials
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def _stats(values: list[float]) -> dict[str, float] | None:
    if not values:
        return None
    return {
        "mean": statistics.fmean(values),
        "median": statistics.median(values),
        "max": max(values),
        "n": len(values),
    }


def round_rows_from_attempts(attempts: list[dict[str, Any]]) -> dict[int, dict[str, int]]:
    out: dict[int, dict[str, int]] = defaultdict(lambda: {"attempts": 0, "successes": 0, "verify_successes": 0})
    for a in attempts:
        r = out[int(a["round_index"])]
        r["attempts"] += 1
        r["successes"] += attempt_success(a)
        r["verify_successes"] += verify_success(a)
    return out


def end_kind(state: str | None, reason: str | None) -> str:
    """A round's ending as a category: the termination rule (``area_clear``,
    ``max_consecutive_failures``, ...), ``fault: <exception>`` with the stage's exception type,
    ``object_lost`` or ``skipped``."""
    head, _, rest = (reason or "").partition(":")
    if state == "SKIPPED":
        return "skipped"
    if state == "FAULT" and head == "fault":
        return "fault: " + rest.partition(":")[0].strip()
    return head.strip() or (str(state).lower() if state else "unknown")


def has_label(row: dict[str, Any]) -> bool:
    return (
        row.get("ground_truth_success") is not None or "verify_success" in row or "success" in (row.get("extra") or {})
    )


def countable(attempts: list[dict[str, Any]], rounds: list[dict[str, Any]]) -> tuple[list[dict[str, Any]], list[str]]:
    """The attempts the rates count, and why any are left out: those of a round that did not finish
    (no row in rounds.csv: an interrupted run; their objects are in no DR) and rows with no label
    at all (another version's): counted, they were failures (GSR 0% beside DR 100%)."""
    finished = {int(r["round_index"]) for r in rounds}
    open_rounds = sorted({int(a["round_index"]) for a in attempts} - finished)
    warnings = []
    if open_rounds:
        n = sum(int(a["round_index"]) in open_rounds for a in attempts)
        warnings.append(
            f"{n} attempt rows of round(s) {', '.join(map(str, open_rounds))} that did not finish (no row in "
            "rounds.csv: an interrupted run) are left out of the rates; cell run --resume re-runs those rounds"
        )
    kept = [a for a in attempts if int(a["round_index"]) in finished]
    unlabelled = sum(not has_label(a) for a in kept)
    if unlabelled:
        warnings.append(
            f"{unlabelled} attempt rows carry no label (no ground_truth_success, verify_success or extra.success: "
            "another version's rows?) and are left out of the rates"
        )
        kept = [a for a in kept if has_label(a)]
    return kept, warnings


def countable_attempts(path: str | Path) -> list[dict[str, Any]]:
    """The attempt rows of a run folder that its rates count (``countable``): every table of
    ``cell report`` counts these, so that they agree with the main table."""
    attempts, rounds, _ = load_run(path)
    return countable(attempts, rounds)[0]


def compute_summary(attempts: list[dict[str, Any]], rounds: list[dict[str, Any]]) -> dict[str, Any]:
    attempts, left_out = countable(attempts, rounds)
    by_round = round_rows_from_attempts(attempts)
    per_round = []
    placed_total = removed_total = 0
    for r in rounds:
        ri = int(r["round_index"])
        counts = by_round.get(ri, {"attempts": 0, "successes": 0})
        placed = int(r.get("objects_placed") or 0)
        removed = r.get("objects_removed")
        removed = counts["successes"] if removed is None else int(removed)
        placed_total += placed
        removed_total += removed
        per_round.append(
            {
                "round_index": ri,
                "scene_seed": r.get("scene_seed"),
                "attempts": counts["attempts"],
                "successes": counts["successes"],
                "gsr": _rate(counts["successes"], counts["attempts"]),
                "objects_placed": placed,
                "objects_removed": removed,
                "dr": _rate(removed, placed),
                "end_state": r.get("end_state"),
                "end_reason": r.get("end_reason"),
                "objects_left": r.get("objects_left"),  # the simulator's count (None on hardware)
            }
        )
    n_att = len(attempts)
    n_succ = sum(attempt_success(a) for a in attempts)
    n_ver = sum(verify_success(a) for a in attempts)
    labelled = [a for a in attempts if a.get("ground_truth_success") is not None]
    label_source = label_source_of(len(labelled), n_att)
    agree = sum(bool(a["ground_truth_success"]) == verify_success(a) for a in labelled)

    per_object: dict[str, dict[str, Any]] = {}
    for a in attempts:
        name = a.get("extra", {}).get("object") or "unknown"
        o = per_object.setdefault(name, {"attempts": 0, "successes": 0})
        o["attempts"] += 1
        o["successes"] += attempt_success(a)
    for o in per_object.values():
        o["gsr"] = _rate(o["successes"], o["attempts"])
        o["gsr_ci"] = wilson_interval(o["successes"], o["attempts"])

    stage_keys = sorted({k for a in attempts for k in a.get("timings", {})})
    stage_times = {
        k: _stats([float(a["timings"][k]) for a in attempts if k in a.get("timings", {})]) for k in stage_keys
    }
    dr_rounds = [r["dr"] for r in per_round if r["dr"] is not None]
    # more removed than placed: the placed count is wrong (an operator's count on a real cell) or a
    # release counted nothing; the rate is kept as counted and said to be wrong, never clipped
    miscounted = [
        f"round {r['round_index']}: {r['objects_removed']} objects removed of {r['objects_placed']} placed "
        "(a wrong count of placed objects, or a release that counted nothing): "
        + ("its DR is over 100%" if r["objects_placed"] else "it has no DR")
        for r in per_round
        if r["objects_removed"] > r["objects_placed"]
    ]
    recovered = Counter(
        t.get("outcome") for a in attempts for t in a.get("transitions", []) if t.get("outcome") in RECOVERED_EVENTS
    )
    recovered["closed_early"] = sum(
        bool((a.get("extra", {}).get("approach_contact") or {}).get("closed_early_m")) for a in attempts
    )
    out = {
        "rounds": len(rounds),
        # rounds whose scene could not be built (end_state SKIPPED): no objects, no attempts
        "rounds_skipped": sum(r.get("end_state") == "SKIPPED" for r in rounds),
        "attempts": n_att,
        "label_source": label_source,
        "successes": n_succ,
        "gsr": _rate(n_succ, n_att),
        "gsr_ci": wilson_interval(n_succ, n_att),
        "gsr_verify": _rate(n_ver, n_att),
        "verify_agrees_with_ground_truth": _rate(agree, len(labelled)),
        "objects_placed": placed_total,
        "objects_removed": removed_total,
        "dr": _rate(removed_total, placed_total),
        "dr_ci": None if miscounted else wilson_interval(removed_total, placed_total),  # no rate of miscounts
        "dr_mean_over_rounds": statistics.fmean(dr_rounds) if dr_rounds else None,
        "per_round": per_round,
        "per_object": dict(sorted(per_object.items())),
        "timings": stage_times,
        # events the supervisor recovered from (the round went on): by kind
        "recovered": {k: recovered.get(k, 0) for k in (*RECOVERED_EVENTS, "closed_early")},
    }
    if miscounted or left_out:
        out["warnings"] = [*left_out, *miscounted]
    return out


def summarize_run(path: str | Path) -> dict[str, Any]:
    attempts, rounds, warnings = load_run(path)
    summary = compute_summary(attempts, rounds)
    warnings = [*warnings, *summary.get("warnings", [])]
    if warnings:
        summary["warnings"] = warnings
    return summary
