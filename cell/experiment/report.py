"""Tables from run folders (``cell report``): metrics recomputed from each folder's rows, side by
side, overall and per object (the paper's Table II layout for the ``single`` protocol)."""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

from cell.errors import UserError
from cell.experiment.metrics import end_kind, summarize_run
from cell.experiment.runfolder import ATTEMPTS

__all__ = ["end_kind", "find_runs", "overall_table", "report"]


def find_runs(paths: list[Path]) -> dict[str, Path]:
    """label -> run folder. A path is a run folder (holds attempts.jsonl) or a comparison folder
    whose sub-folders are runs (``cell run --scorer a,b``); labels are folder names, made unique."""
    runs: dict[str, Path] = {}
    for p in paths:
        if not p.is_dir():
            raise UserError(f"{p} is not a folder")
        found = [p] if (p / ATTEMPTS).is_file() else sorted(d for d in p.iterdir() if (d / ATTEMPTS).is_file())
        if not found:
            raise UserError(f"{p} holds no run ({ATTEMPTS} in it or in a sub-folder)")
        for d in found:
            if d.resolve() in {r.resolve() for r in runs.values()}:
                raise UserError(f"{d} is given twice")
            runs[_label(d, runs)] = d
    return runs


def _label(d: Path, runs: dict[str, Path]) -> str:
    """The folder's name, or the shortest path suffix no other run has, or that with #n: a third
    folder of one name took the second's label and its row (three folders given, two rows)."""
    parts = d.resolve().parts
    for k in range(1, len(parts) + 1):
        label = "/".join(parts[-k:])
        if label not in runs:
            return label
    n = 2
    while f"{d.name}#{n}" in runs:
        n += 1
    return f"{d.name}#{n}"


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100.0 * x:.1f}%"


def _ci(ci: list[float] | tuple[float, float] | None) -> str:
    """A 95% interval as ``83.8-95.2%``."""
    return "-" if not ci else f"{100.0 * ci[0]:.1f}-{100.0 * ci[1]:.1f}%"


def _table(head: list[str], rows: list[list[str]], markdown: bool) -> str:
    if markdown:
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        lines += ["| " + " | ".join(r) + " |" for r in rows]
        return "\n".join(lines)
    widths = [max(len(str(c)) for c in col) for col in zip(head, *rows, strict=True)]
    fmt = "  ".join(f"{{:{'<' if i == 0 else '>'}{w}}}" for i, w in enumerate(widths))
    lines = [fmt.format(*head), "-" * (sum(widths) + 2 * (len(widths) - 1))]
    return "\n".join([*lines, *(fmt.format(*r) for r in rows)])


def overall_table(summaries: dict[str, dict[str, Any]], markdown: bool = False) -> str:
    head = ["run", "rounds", "skipped", "attempts", "GSR", "GSR 95% CI", "DR", "DR 95% CI", "GSR (verify)"]
    head += ["labels", "median decision s"]
    rows = []
    for label, s in summaries.items():
        dec = (s.get("timings", {}).get("decision_wall_s") or {}).get("median")
        rows.append(
            [
                label,
                str(s["rounds"]),
                str(s.get("rounds_skipped", 0)),
                str(s["attempts"]),
                _pct(s["gsr"]),
                _ci(s.get("gsr_ci")),
                _pct(s["dr"]),
                _ci(s.get("dr_ci")),
                _pct(s["gsr_verify"]),
                s.get("label_source") or "-",
                "-" if dec is None else f"{dec:.2f}",
            ]
        )
    return _table(head, rows, markdown)


def _half(ci: list[float] | tuple[float, float] | None) -> float:
    return 0.0 if not ci else (ci[1] - ci[0]) / 2.0


def unseparated(summaries: dict[str, dict[str, Any]], groups: dict[str, str]) -> list[str]:
    """Which runs of one comparison (same ``groups`` value) the 95% intervals tell apart: a pair
    whose GSR (DR) differs by less than the half-width of the wider of its two intervals is "closer
    than the interval". One line per metric, listing whichever of the two kinds of pair is fewer."""
    notes = []
    labels = list(summaries)
    for metric, name in (("gsr", "GSR"), ("dr", "DR")):
        close, apart = [], []
        for i, a in enumerate(labels):
            for b in labels[i + 1 :]:
                sa, sb = summaries[a], summaries[b]
                if groups.get(a) != groups.get(b) or sa.get(metric) is None or sb.get(metric) is None:
                    continue
                diff = abs(sa[metric] - sb[metric])
                pair = f"{a} / {b} ({100 * sa[metric]:.1f} vs {100 * sb[metric]:.1f}%)"
                near = diff < max(_half(sa.get(f"{metric}_ci")), _half(sb.get(f"{metric}_ci")))
                (close if near else apart).append(pair)
        if close and len(close) <= len(apart):
            notes.append(f"{name} closer than the 95% interval (not separated by these runs): " + "; ".join(close))
        elif close:
            kept = "; ".join(apart) if apart else "none"
            notes.append(
                f"{name}: only these pairs differ by more than the 95% interval: {kept}; the others are closer"
            )
    return notes


def per_object_table(summaries: dict[str, dict[str, Any]], markdown: bool = False) -> str:
    """Objects as rows, runs as columns: GSR (successes/attempts), and the mean over objects."""
    names = sorted({n for s in summaries.values() for n in s.get("per_object", {})})
    head = ["object", *summaries]
    rows = []
    for n in names:
        row = [n]
        for s in summaries.values():
            o = s.get("per_object", {}).get(n)
            row.append("-" if o is None else f"{_pct(o['gsr'])} ({o['successes']}/{o['attempts']})")
        rows.append(row)
    means = ["mean over objects"]
    for s in summaries.values():
        rates = [o["gsr"] for o in s.get("per_object", {}).values() if o.get("gsr") is not None]
        means.append(_pct(sum(rates) / len(rates)) if rates else "-")
    return _table(head, [*rows, means], markdown)


AREA_CLEAR_LEFT = "area_clear, objects left (truth)"


def _end(row: dict[str, Any]) -> str:
    """A round's ending; an 'area clear' the simulator's truth contradicts (an object too small for
    ``supervisor.area_clear_points``, a frame that missed it) counted apart, not as a clear round."""
    kind = end_kind(row.get("end_state"), row.get("end_reason"))
    left = row.get("objects_left")
    return AREA_CLEAR_LEFT if kind == "area_clear" and isinstance(left, int) and left > 0 else kind


def ends_table(summaries: dict[str, dict[str, Any]], markdown: bool = False) -> str:
    """How the rounds ended: categories as rows, runs as columns (round counts); then the events
    the supervisor recovered from without ending the round (event counts)."""
    counts = {label: Counter(_end(r) for r in s.get("per_round", [])) for label, s in summaries.items()}
    kinds = sorted({k for c in counts.values() for k in c}, key=lambda k: (k.startswith(("fault", "object")), k))
    rows = [[k, *(str(c.get(k, 0)) for c in counts.values())] for k in kinds]
    events = sorted({k for s in summaries.values() for k in s.get("recovered", {})})
    rows += [
        [f"(recovered: {k})", *(str(s.get("recovered", {}).get(k, 0)) for s in summaries.values())] for k in events
    ]
    return _table(["round ended by", *summaries], rows, markdown)


def sets_table(summaries: dict[str, dict[str, Any]], size: int, markdown: bool = False) -> str:
    """Objects ranked for Set 1 / Set 2 (``cell.experiment.object_selection``), and the two sets."""
    from cell.experiment.object_selection import rank_objects, select_sets

    sets = select_sets(summaries, size)
    where = {n: f"set {i + 1}" for i, s in enumerate(sets) for n in s}
    head = ["object", *summaries, "mean", "set"]
    rows = [
        [o.name, *(_pct(r) for r in o.rates), _pct(o.mean), where.get(o.name, "" if o.eligible else "(not all > 0)")]
        for o in rank_objects(summaries)
    ]
    lines = [_table(head, rows, markdown), ""]
    lines += [f"set {i + 1}: {','.join(s)}" for i, s in enumerate(sets)]
    return "\n".join(lines)


def report(
    paths: list[Path],
    per_object: bool = False,
    markdown: bool = False,
    sets: int | None = None,
    ends: bool = False,
    plots: Path | None = None,
    failures: bool = False,
    footprints: bool = False,
) -> str:
    runs = find_runs(paths)
    summaries = {label: summarize_run(d) for label, d in runs.items()}
    parts = [overall_table(summaries, markdown)]
    notes = unseparated(summaries, {label: str(d.parent) for label, d in runs.items()})
    if notes:
        parts.append("\n".join(notes))
    if ends:
        parts.append(ends_table(summaries, markdown))
    if per_object:
        parts.append(per_object_table(summaries, markdown))
    if failures:
        from cell.experiment.failure_report import failures_tables

        parts.append(failures_tables(runs, _table, markdown))
    if footprints:
        from cell.experiment.footprints import footprints_table

        parts.append(footprints_table(runs, _table, markdown))
    if sets is not None:
        parts.append(sets_table(summaries, sets, markdown))
    if plots is not None:
        from cell.experiment.plots import write_plots

        parts.append("plots: " + ", ".join(str(p) for p in write_plots(summaries, runs, plots)))
    warnings = [f"{label}: {w}" for label, s in summaries.items() for w in s.get("warnings", [])]
    return "\n\n".join(parts + (["warnings:\n" + "\n".join(warnings)] if warnings else []))
