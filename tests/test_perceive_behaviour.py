"""PERCEIVE's end of a round: the area is clear only when ``supervisor.area_clear_looks`` frames
in a row see it clear. One frame whose depth missed the objects (dark or shiny ones, an exposure
change; a review reproduced it on the virtual cell) ended a round with every object on the table."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from behaviours import perceive
from cell.config import CellConfig
from cell.supervisor.states import Outcome as O
from robots.clocks import ManualClock


def _ctx(points: list[int], looks: int) -> tuple[SimpleNamespace, list[int]]:
    cfg = CellConfig()
    cfg.supervisor.area_clear_looks = looks
    frames, clock = iter(points), ManualClock(3.0)
    captured: list[int] = []

    def capture() -> SimpleNamespace:  # a frame taken now, standing for the n object points it shows
        captured.append(len(captured))
        return SimpleNamespace(n=next(frames), timestamp=clock.now(), camera_name="main")

    def result(frame: SimpleNamespace) -> SimpleNamespace:  # a table is found; n object points above it
        n = frame.n
        return SimpleNamespace(cloud=[0] * n, ok=n >= 30, plane=object(), reason="too few points")

    noop = lambda *a, **k: None  # noqa: E731
    ctx = SimpleNamespace(
        config=cfg,
        hw=SimpleNamespace(
            camera=SimpleNamespace(capture=capture),
            arm=SimpleNamespace(joint_positions=lambda: None),
            gripper=SimpleNamespace(width=lambda: 0.085),
            clock=clock,
        ),
        stages=SimpleNamespace(perceive=result),
        log=SimpleNamespace(frame=noop, joint_state=noop, cloud=noop),
        record=None,
        frame=None,
        perception=None,
        reason="",
        state_started=clock.now(),
    )
    return ctx, captured


@pytest.mark.parametrize(
    ("points", "looks", "outcome", "frames"),
    [
        ([0, 400], 2, O.OK, 2),  # a frame that missed the objects, then one that sees them
        ([0, 0], 2, O.AREA_CLEAR, 2),
        ([10, 5, 800], 3, O.OK, 3),
        ([0, 400], 1, O.AREA_CLEAR, 1),  # one look, as before
        ([400], 2, O.OK, 1),  # objects seen: no second frame
    ],
)
def test_the_area_is_clear_only_when_every_look_sees_it_clear(
    points: list[int], looks: int, outcome: O, frames: int
) -> None:
    ctx, captured = _ctx(points, looks)
    assert perceive.run(ctx) is outcome, ctx.reason  # type: ignore[arg-type]
    assert len(captured) == frames
    if outcome is O.OK:
        assert len(ctx.perception.cloud) == points[frames - 1]  # the frame that saw them is the one used
