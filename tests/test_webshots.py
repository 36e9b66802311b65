"""A recording in Rerun's web viewer, in headless Chromium (`cell replay RUN --screenshots DIR`):
the page renders the designed layout, and different timeline points give different pictures.
Runs where the machine has chromium, chromedriver and selenium (apt-get install -y chromium
chromium-driver; pip install selenium)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from test_rerun import _run

from cell.logging import entities as E
from cell.logging.rrdfile import read_chunks, timeline_values
from cell.replay.webshots import cut, find_browser, moments
from cell.supervisor.states import Outcome

try:
    import selenium  # noqa: F401

    HAVE_SELENIUM = True
except ImportError:
    HAVE_SELENIUM = False


def test_cuts_keep_the_rows_up_to_the_point_and_moments_pick_chosen_grasps(tmp_path: Path) -> None:
    _run(tmp_path, [Outcome.HOLDING, Outcome.MISSED, Outcome.HOLDING])
    chunks = read_chunks(tmp_path / "run.rrd")
    points = moments(chunks)
    chosen = sorted(
        {int(t) for c in chunks if str(c.entity_path) == f"/{E.CHOSEN}" for t in timeline_values(c, E.SIM_TIME)}
    )
    assert points[:-1] == [chosen[0], chosen[-1]] and points[-1] >= chosen[-1]
    part = cut(chunks, chosen[0])
    latest = max(int(v.max()) for c in part if (v := timeline_values(c, E.SIM_TIME)) is not None and len(v))
    assert latest == chosen[0]  # nothing after the point
    assert sum(c.is_static for c in part) == sum(c.is_static for c in chunks)  # static data kept


@pytest.mark.slow
@pytest.mark.skipif(find_browser() is None or not HAVE_SELENIUM, reason="needs chromium, chromedriver and selenium")
def test_the_web_viewer_shows_the_recording_at_two_timeline_points(tmp_path: Path) -> None:
    from cell.replay.webshots import screenshots

    _run(tmp_path, [Outcome.HOLDING, Outcome.MISSED, Outcome.HOLDING])
    chunks = read_chunks(tmp_path / "run.rrd")
    first, *_, last = moments(chunks)
    shots = screenshots(tmp_path / "run.rrd", tmp_path / "shots", points=[first, last], size=(1280, 800))
    assert [p.name for p in shots] == [f"t{first / 1e9:08.3f}.png", f"t{last / 1e9:08.3f}.png"]
    images = []
    for p in shots:
        with Image.open(p) as im:
            a = np.asarray(im.convert("RGB"), dtype=float)
        assert a.shape[:2] == (800, 1280) or a.shape[1] == 1280
        # not a blank or loading page: the panels' text and plots make many distinct colours
        assert len(np.unique(a.reshape(-1, 3), axis=0)) > 500 and a.std() > 20
        images.append(a)
    assert np.abs(images[0] - images[1]).mean() > 1.0  # the timeline moved: the picture changed
