"""`cell report RUNS --plots DIR`: PNG charts of the rates (with their 95% Wilson intervals),
per-object success, round endings and decision times, drawn from the run folders' rows."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image
from scipy.stats import binomtest
from test_report import _run
from typer.testing import CliRunner

from cell.cli import app
from cell.experiment.metrics import summarize_run, wilson_interval
from cell.experiment.plots import decision_time_figure, per_object_figure, rates_figure, round_ends_figure


@pytest.mark.parametrize(("k", "n"), [(0, 1), (2, 3), (91, 100), (10, 10), (57, 120)])
def test_wilson_interval_matches_scipy(k: int, n: int) -> None:
    ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    assert wilson_interval(k, n) == pytest.approx((ci.low, ci.high), abs=1e-12)
    assert wilson_interval(0, 0) is None


def test_rates_chart_draws_each_rate_with_its_interval(tmp_path) -> None:
    _run(tmp_path / "a", [("mug", True), ("can", False), ("can", True)], 4, 3)
    _run(tmp_path / "b", [("mug", False), ("mug", True)], 2, 1)
    summaries = {n: summarize_run(tmp_path / n) for n in ("a", "b")}
    ax = rates_figure(summaries).axes[0]
    heights = [round(p.get_height(), 6) for p in ax.patches]
    assert heights == pytest.approx([100 * 2 / 3, 50.0, 75.0, 50.0])  # GSR a, b; DR a, b
    # the error bars span the Wilson intervals: (bottom, top) of each vertical line
    spans = sorted(tuple(seg[:, 1]) for c in ax.collections for seg in c.get_segments())
    expect = [wilson_interval(2, 3), wilson_interval(1, 2), wilson_interval(3, 4), wilson_interval(1, 2)]
    assert np.allclose(spans, sorted(tuple(100 * np.array(e)) for e in expect))
    objects = per_object_figure(summaries).axes[0]
    assert [t.get_text() for t in objects.get_yticklabels()] == ["can", "mug"]
    assert "1/2" in [t.get_text() for t in objects.texts]  # can in a, mug in b
    ends = round_ends_figure(summaries).axes[0]
    assert sum(p.get_height() for p in ends.patches) == 2  # one round each
    times = decision_time_figure({"a": [1.0, 2.0, 3.0]}).axes[0]
    assert times.lines  # the box and its points


def test_report_writes_the_png_charts(tmp_path) -> None:
    _run(tmp_path / "cmp" / "antipodal", [("mug", True), ("can", False)], 2, 1)
    _run(tmp_path / "cmp" / "random", [("mug", False)], 2, 0)
    out = tmp_path / "plots"
    res = CliRunner().invoke(app, ["report", str(tmp_path / "cmp"), "--plots", str(out)])
    assert res.exit_code == 0, res.output
    names = sorted(p.name for p in out.iterdir())
    assert names == ["decision_time.png", "per_object.png", "rates.png", "round_ends.png"]
    for p in out.iterdir():
        with Image.open(p) as im:
            assert im.format == "PNG" and im.width > 300 and im.height > 200
    assert "plots:" in res.output and "GSR 95% CI" in res.output
