"""VERIFY's decision from robot-side signals alone (cell.execution.verify.verify_hold): each reason
a grasp is judged empty or slipping, each margin at its edge, and a non-finite width never holds.

The gripper is a stand-in for the hardware (its width readings scripted), as a real driver would
report them; the clock records the hold instead of sleeping."""

from __future__ import annotations

import math

import pytest

from cell.config.planning import PlanningConfig
from cell.execution.verify import VerifyResult, classify_width, verify_hold
from robots.types import GripperResult, GripperSpecs

SPECS = GripperSpecs(min_width=0.0, max_width=0.085, max_force=235.0, max_speed=0.15)
CFG = PlanningConfig()  # closed margin 4 mm, open margin 3 mm, hold 0.5 s, slip tolerance 3 mm


class ScriptedGripper:
    """Reports the given widths in turn (the last one again once they run out)."""

    def __init__(self, *widths: float) -> None:
        self.specs = SPECS
        self._widths = list(widths)
        self.reads = 0

    def width(self) -> float:
        self.reads += 1
        return self._widths.pop(0) if len(self._widths) > 1 else self._widths[0]


class RecordingClock:
    def __init__(self) -> None:
        self.slept: list[float] = []

    def sleep(self, seconds: float) -> None:
        self.slept.append(seconds)


def _verify(*widths: float, detected: bool | None = True, cfg: PlanningConfig = CFG) -> VerifyResult:
    close = None if detected is None else GripperResult(width=widths[0], object_detected=detected)
    return verify_hold(ScriptedGripper(*widths), RecordingClock(), close, cfg)


def test_config_defaults_are_the_ones_this_file_assumes() -> None:
    assert (CFG.verify_closed_margin, CFG.verify_open_margin) == (0.004, 0.003)
    assert (CFG.verify_hold_time, CFG.verify_slip_tolerance) == (0.5, 0.003)


def test_a_steady_width_between_closed_and_open_holds() -> None:
    clock = RecordingClock()
    gripper = ScriptedGripper(0.040, 0.0405)
    result = verify_hold(gripper, clock, GripperResult(0.040, True), CFG)
    assert result.holding and result.reason == "holding at 40.5 mm"
    assert (result.width, result.width_after_hold, result.object_detected) == (0.040, 0.0405, True)
    assert clock.slept == [0.5] and gripper.reads == 2


@pytest.mark.parametrize(
    ("width", "empty"),
    [(0.0, True), (0.004, True), (0.00401, False), (0.08199, False), (0.082, True), (0.085, True)],
)
def test_closed_and_open_margins_at_their_edges(width: float, empty: bool) -> None:
    why = classify_width(width, SPECS.min_width, SPECS.max_width, CFG)
    assert (why is not None) == empty
    if empty:
        assert ("nothing between the fingers" if width < 0.04 else "did not close") in str(why)
        assert f"{width * 1000:.1f} mm" in str(why)


def test_margins_count_from_the_grippers_own_specs() -> None:
    # a gripper whose fingers meet at 10 mm and open to 50 mm
    assert classify_width(0.013, 0.010, 0.050, CFG) is not None
    assert classify_width(0.0145, 0.010, 0.050, CFG) is None
    assert classify_width(0.0475, 0.010, 0.050, CFG) is not None
    assert classify_width(0.0465, 0.010, 0.050, CFG) is None


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_a_non_finite_width_never_holds(bad: float) -> None:
    """Never 'holding'; and not a miss either (retried with a gripper that cannot be read, it never
    ended in a fault): a SensorError, read right after the lift or after the hold."""
    from robots.errors import SensorError

    assert "not finite" in str(classify_width(bad, SPECS.min_width, SPECS.max_width, CFG))
    with pytest.raises(SensorError, match=f"jaw width reads {bad} after the lift"):
        _verify(bad)
    with pytest.raises(SensorError, match=f"jaw width reads {bad} after a 0.5 s hold"):
        _verify(0.040, bad)


def _not_held(result: VerifyResult, width: float, after: float | None, detected: bool | None = True) -> None:
    """A failed check says False (not merely something falsy) and keeps the readings it judged."""
    assert result.holding is False
    assert (result.width, result.width_after_hold, result.object_detected) == (width, after, detected)


def test_closed_on_nothing_is_not_held_and_no_hold_is_waited() -> None:
    clock = RecordingClock()
    result = verify_hold(ScriptedGripper(0.003949), clock, GripperResult(0.003949, True), CFG)
    _not_held(result, 0.003949, None)
    assert result.reason == "jaws closed to 3.9 mm: nothing between the fingers"
    assert clock.slept == []


def test_the_grippers_no_object_flag_is_not_held() -> None:
    result = _verify(0.040, detected=False)
    _not_held(result, 0.040, None, detected=False)
    assert result.reason == "the gripper reports no object"


def test_no_close_result_means_the_width_decides() -> None:
    result = _verify(0.040, 0.040, detected=None)
    assert result.holding and result.object_detected is None


def test_an_object_that_falls_during_the_hold_is_not_held() -> None:
    result = _verify(0.040, 0.002)
    _not_held(result, 0.040, 0.002)
    assert result.reason == "after a 0.5 s hold: jaws closed to 2.0 mm: nothing between the fingers"


@pytest.mark.parametrize(("after", "slipping"), [(0.043, False), (0.0431, True), (0.0369, True), (0.0371, False)])
def test_slip_tolerance_at_its_edge(after: float, slipping: bool) -> None:
    result = _verify(0.040, after)
    assert result.holding is not slipping
    if slipping:
        _not_held(result, 0.040, after)
        assert "during a 0.5 s hold: slipping" in result.reason
        assert f"width changed {abs(after - 0.040) * 1000:.1f} mm" in result.reason


def test_a_change_of_exactly_the_tolerance_is_not_a_slip() -> None:
    # binary fractions: the difference is exactly the tolerance, no rounding either way
    cfg = PlanningConfig(verify_slip_tolerance=2**-9)
    assert _verify(2**-5, 2**-5 + 2**-9, cfg=cfg).holding is True
    assert _verify(2**-5, 2**-5 + 2**-8, cfg=cfg).holding is False


def test_messages_give_the_widths_in_millimetres() -> None:
    assert _verify(0.040, 0.04004).reason == "holding at 40.0 mm"
    slip = _verify(0.040, 0.035051)
    _not_held(slip, 0.040, 0.035051)
    assert slip.reason == "width changed 4.9 mm during a 0.5 s hold: slipping"


def test_a_zero_hold_time_does_not_wait_but_still_reads_twice() -> None:
    cfg = PlanningConfig(verify_hold_time=0.0)
    clock = RecordingClock()
    gripper = ScriptedGripper(0.040, 0.030)
    result = verify_hold(gripper, clock, GripperResult(0.040, True), cfg)
    assert clock.slept == [] and gripper.reads == 2
    assert not result.holding and "during a 0.0 s hold" in result.reason


def test_as_dict_has_every_field() -> None:
    result = VerifyResult(True, "holding at 40.0 mm", 0.04, 0.04, True)
    assert result.as_dict() == {
        "holding": True,
        "reason": "holding at 40.0 mm",
        "width": 0.04,
        "width_after_hold": 0.04,
        "object_detected": True,
    }


def test_an_object_as_wide_as_the_stroke_that_the_gripper_detected_holds() -> None:
    # a foam brick held at 82.7 mm of 85: the close stopped on it (the gripper's flag), so the
    # jaws are not "still open"; VERIFY once let such objects go. Without the flag, still open.
    held = _verify(0.0827, 0.0826, detected=True)
    assert held.holding and held.reason == "holding at 82.6 mm"
    for detected in (False, None):
        empty = _verify(0.0827, 0.0826, detected=detected)
        assert not empty.holding and "did not close" in empty.reason
    # the flag does not excuse the closed end, a slip during the hold, or a width that is no number
    assert "nothing between the fingers" in _verify(0.003, detected=True).reason
    assert "slipping" in _verify(0.0827, 0.078, detected=True).reason
    from robots.errors import SensorError

    with pytest.raises(SensorError):  # never holding, flag or not
        _verify(math.nan, detected=True)
    assert classify_width(0.0849, SPECS.min_width, SPECS.max_width, CFG, detected=True) is None
