"""`cell report RUNS --plots DIR`: the report as PNG charts (matplotlib, Agg), computed from the
run folders' rows like the tables:

    rates.png          GSR and DR per run with 95% Wilson intervals
    per_object.png     GSR per object and run, with 95% Wilson intervals
    round_ends.png     how the rounds ended (termination rule, fault type, skipped), per run
    decision_time.png  the distribution of decision times (perceive + sample + score + plan) per run
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

from cell.experiment.metrics import countable_attempts, end_kind
from robots.fileio import atomic_path

COLORS = ("#4C72B0", "#DD8452", "#55A868", "#C44E52", "#8172B3", "#937860", "#DA8BC3", "#8C8C8C")


def _figure(width: float, height: float) -> Any:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), dpi=110, layout="constrained")


def _errors(rate: float | None, ci: Any) -> tuple[float, float]:
    """(below, above) the rate, in percent, for an error bar (0, 0 without an interval)."""
    if rate is None or not ci:
        return 0.0, 0.0
    return 100 * (rate - ci[0]), 100 * (ci[1] - rate)


def rates_figure(summaries: dict[str, dict[str, Any]]) -> Any:
    """Grouped bars: GSR and DR of each run, 95% Wilson intervals as error bars."""
    import numpy as np

    labels = list(summaries)
    fig = _figure(max(5.0, 1.3 * len(labels) + 2), 4.0)
    ax = fig.add_subplot()
    x = np.arange(len(labels))
    for k, (metric, name) in enumerate((("gsr", "GSR"), ("dr", "DR"))):
        rates = [summaries[lb].get(metric) for lb in labels]
        err = np.array([_errors(r, summaries[lb].get(f"{metric}_ci")) for r, lb in zip(rates, labels, strict=True)]).T
        ax.bar(
            x + (k - 0.5) * 0.38,
            [100 * (r or 0.0) for r in rates],
            0.36,
            yerr=err,
            capsize=3,
            label=name,
            color=COLORS[k],
        )
    ax.set_xticks(x, labels, rotation=20 if len(labels) > 3 else 0, ha="right" if len(labels) > 3 else "center")
    ax.set_ylim(0, 105)
    ax.set_ylabel("%")
    ax.set_title("Grasp success (GSR) and declutter (DR) rates, 95% Wilson intervals")
    ax.legend(loc="lower right")
    ax.grid(axis="y", alpha=0.3)
    return fig


def per_object_figure(summaries: dict[str, dict[str, Any]]) -> Any:
    """Horizontal bars: GSR per object (rows) and run (colours), 95% Wilson intervals as thin
    lines, the attempts behind each bar at its end."""
    import numpy as np

    names = sorted({n for s in summaries.values() for n in s.get("per_object", {})})
    labels = list(summaries)
    fig = _figure(7.5, min(60.0, 0.18 * len(names) * len(labels) + 0.25 * len(names) + 1.5))
    ax = fig.add_subplot()
    y = np.arange(len(names))
    h = 0.8 / max(1, len(labels))
    for k, lb in enumerate(labels):
        objs = summaries[lb].get("per_object", {})
        rows = [objs.get(n) or {} for n in names]
        rates = [r.get("gsr") for r in rows]
        err = np.array([_errors(v, r.get("gsr_ci")) for v, r in zip(rates, rows, strict=True)]).T
        pos = y + (k - (len(labels) - 1) / 2) * h
        ax.barh(pos, [100 * (v or 0.0) for v in rates], h * 0.9, label=lb, color=COLORS[k % len(COLORS)])
        if len(names):
            ax.errorbar([100 * (v or 0.0) for v in rates], pos, xerr=err, fmt="none", ecolor="0.25", lw=0.8, capsize=2)
        for p_, r in zip(pos, rows, strict=True):
            if r:
                ax.text(101, p_, f"{r['successes']}/{r['attempts']}", va="center", fontsize="x-small")
    ax.set_yticks(y, names)
    ax.invert_yaxis()
    ax.set_xlim(0, 112)
    ax.set_xlabel("GSR % (successes/attempts at the right)")
    ax.set_title("Success per object, 95% Wilson intervals")
    if len(labels) > 1:
        ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize="small")
    ax.grid(axis="x", alpha=0.3)
    return fig


def round_ends_figure(summaries: dict[str, dict[str, Any]]) -> Any:
    """Stacked bars: how each run's rounds ended."""
    import numpy as np

    labels = list(summaries)
    counts = {
        lb: Counter(end_kind(r.get("end_state"), r.get("end_reason")) for r in s.get("per_round", []))
        for lb, s in summaries.items()
    }
    kinds = sorted(
        {k for c in counts.values() for k in c}, key=lambda k: (k.startswith(("fault", "object", "skip")), k)
    )
    fig = _figure(max(5.0, 1.2 * len(labels) + 3), 4.0)
    ax = fig.add_subplot()
    x = np.arange(len(labels))
    bottom = np.zeros(len(labels))
    for k, kind in enumerate(kinds):
        v = np.array([counts[lb].get(kind, 0) for lb in labels], dtype=float)
        ax.bar(x, v, 0.6, bottom=bottom, label=kind, color=COLORS[k % len(COLORS)])
        bottom += v
    ax.set_xticks(x, labels, rotation=20 if len(labels) > 3 else 0, ha="right" if len(labels) > 3 else "center")
    ax.set_ylabel("rounds")
    ax.set_title("How the rounds ended")
    ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize="small")
    return fig


def decision_times(run: Path) -> list[float]:
    attempts = countable_attempts(run)  # those the main table counts
    return [float(a["timings"]["decision_wall_s"]) for a in attempts if "decision_wall_s" in a.get("timings", {})]


def decision_time_figure(times: dict[str, list[float]]) -> Any:
    """Box plots (with the points) of each run's decision times, wall clock."""
    import numpy as np

    labels = list(times)
    fig = _figure(max(5.0, 1.2 * len(labels) + 2), 4.0)
    ax = fig.add_subplot()
    data = [times[lb] or [np.nan] for lb in labels]
    ax.boxplot(data, tick_labels=labels, showfliers=False)
    rng = np.random.default_rng(0)  # jitter of the points, fixed so that the figure is reproducible
    for i, v in enumerate(data):
        ax.plot(i + 1 + rng.uniform(-0.15, 0.15, len(v)), v, ".", alpha=0.4, color=COLORS[i % len(COLORS)])
    ax.set_ylabel("s (wall clock)")
    ax.set_title("Decision time per attempt (perceive + sample + score + plan)")
    ax.grid(axis="y", alpha=0.3)
    if len(labels) > 3:
        ax.tick_params(axis="x", labelrotation=20)
    return fig


def _save(fig: Any, path: Path) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    return path


def write_plots(summaries: dict[str, dict[str, Any]], runs: dict[str, Path], out_dir: Path) -> list[Path]:
    """The four charts into ``out_dir``; returns their paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    return [
        _save(rates_figure(summaries), out_dir / "rates.png"),
        _save(per_object_figure(summaries), out_dir / "per_object.png"),
        _save(round_ends_figure(summaries), out_dir / "round_ends.png"),
        _save(decision_time_figure({lb: decision_times(p) for lb, p in runs.items()}), out_dir / "decision_time.png"),
    ]
