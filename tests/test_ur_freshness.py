"""Stale RTDE data stops the stream: the UR driver against the fake ur-rtde interfaces, whose
receive side can freeze (the joints, the force and the controller's timestamp stay at their last
package) or whose controller clock can restart."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
from fakes.rtde import FakeController, fake_rtde_factory

from robots.errors import SensorError
from robots.settings.hardware import URConfig
from robots.ur import URArm
from robots.ur.freshness import RTDEFreshness

HOME = np.array([0.0, -1.7, 1.7, -1.57, -1.57, 0.0])


def _line(q0: np.ndarray, q1: np.ndarray, duration: float, n: int = 50):  # type: ignore[no-untyped-def]
    from robots.types import JointTrajectory

    t = np.linspace(0.0, duration, n)
    s = 0.5 - 0.5 * np.cos(np.pi * t / duration)
    sd = 0.5 * np.pi / duration * np.sin(np.pi * t / duration)
    return JointTrajectory(times=t, positions=q0 + s[:, None] * (q1 - q0), velocities=sd[:, None] * (q1 - q0))


@pytest.fixture
def robot() -> FakeController:
    return FakeController(q=HOME.copy())


@pytest.fixture
def arm(robot: FakeController) -> Iterator[URArm]:
    a = URArm(URConfig(host="ur-fake", control_rate_hz=500.0), rtde_factory=fake_rtde_factory(robot))
    yield a
    a.disconnect()


def test_frozen_receive_data_stops_the_stream(arm: URArm, robot: FakeController) -> None:
    """A slow move (0.04 rad in 0.6 s) never reaches the tracking limit with frozen joints: before
    the check, all 301 targets went out with the arm's readings stuck at target 30."""
    robot.data_frozen_at = 30
    with pytest.raises(SensorError, match=r"no new RTDE data for 26 servo periods at target 5\d") as err:
        arm.execute(_line(HOME, HOME + np.array([0.04, 0, 0, 0, 0, 0]), 0.6))
    assert "stale" in str(err.value) and "ur-fake" in str(err.value)
    # 25 periods (data_stale_s 0.05 s at 500 Hz) are allowed; the 26th unchanged stamp stops it
    assert robot.servo_count == 30 + 1 + 26
    assert robot.named("servoStop")


def test_the_stale_limit_follows_the_setting(robot: FakeController) -> None:
    arm = URArm(URConfig(host="ur-fake", data_stale_s=0.01), rtde_factory=fake_rtde_factory(robot))
    robot.data_frozen_at = 10
    with pytest.raises(SensorError, match="no new RTDE data for 6 servo periods"):
        arm.execute(_line(HOME, HOME + 0.02, 0.4))
    assert robot.servo_count == 10 + 1 + 6
    arm.disconnect()


def test_a_controller_clock_that_goes_back_stops_the_stream(arm: URArm, robot: FakeController) -> None:
    robot.clock_back_at = 20
    with pytest.raises(SensorError, match="clock went back"):
        arm.execute(_line(HOME, HOME + 0.02, 0.4))
    assert robot.servo_count == 21 and robot.named("servoStop")


def test_fresh_data_streams_to_the_end(arm: URArm, robot: FakeController) -> None:
    result = arm.execute(_line(HOME, HOME + 0.02, 0.4))
    assert result.completed and arm.last_stream is not None and robot.servo_count == len(arm.last_stream)


@pytest.mark.parametrize("stamp", [float("nan"), float("inf"), float("-inf")])
def test_a_timestamp_that_is_not_finite_is_a_sensor_error(stamp: float) -> None:
    f = RTDEFreshness("ur", 5)
    f.observe(1.0, "here")
    with pytest.raises(SensorError, match="RTDE timestamp reads"):
        f.observe(stamp, "here")


def test_the_count_restarts_at_each_new_package() -> None:
    f = RTDEFreshness("ur", 2)
    for stamp in (1.0, 1.0, 1.0, 1.002, 1.002, 1.002, 1.004):  # two repeats each: allowed
        f.observe(stamp, "")
    f.observe(1.004, "")
    f.observe(1.004, "")
    with pytest.raises(SensorError, match="3 servo periods"):
        f.observe(1.004, "")


@pytest.mark.parametrize(("stale_s", "dt", "periods"), [(0.05, 0.002, 25), (0.05, 0.008, 7), (0.001, 0.002, 3)])
def test_the_limit_in_periods(stale_s: float, dt: float, periods: int) -> None:
    assert RTDEFreshness.for_rate("ur", stale_s, dt).max_periods == periods


def test_data_that_went_stale_while_the_arm_was_idle_stops_the_motion_before_it_starts(
    arm: URArm, robot: FakeController
) -> None:
    """The trajectory's start is checked against the joints read: stale ones say the arm is where
    it was, and the first targets would go out towards a start the arm may have left."""
    robot.freeze()
    with pytest.raises(SensorError, match=r"no new RTDE data within 0.05 s before motion"):
        arm.execute(_line(HOME, HOME + 0.02, 0.4))
    assert robot.servo_count == 0 and not robot.motion_commands()
