"""Every UR safety mode is mapped, and the driver relies on each signal on its own (issue #22):
the safety mode read every period, the protective/emergency flags, and servoJ's return value."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
from fakes.rtde import FakeController, fake_rtde_factory

from robots.errors import HardwareError, SafetyStopError
from robots.settings.devices import RobotConfig
from robots.settings.hardware import URConfig
from robots.types import JointTrajectory, SafetyState
from robots.ur import URArm
from robots.ur.safety import SAFETY_MODES, safety_state_of, stop_kind

HOME = np.array([0.0, -1.7, 1.7, -1.57, -1.57, 0.0])

# mode -> (HAL state, SafetyStopError kind); only NORMAL and REDUCED may move
EXPECTED = {
    1: (SafetyState.NORMAL, None),
    2: (SafetyState.NORMAL, None),  # REDUCED still moves, slower
    3: (SafetyState.PROTECTIVE_STOP, "protective"),
    4: (SafetyState.PROTECTIVE_STOP, "safeguard"),  # RECOVERY
    5: (SafetyState.PROTECTIVE_STOP, "safeguard"),  # SAFEGUARD_STOP
    6: (SafetyState.EMERGENCY_STOP, "emergency"),  # SYSTEM_EMERGENCY_STOP
    7: (SafetyState.EMERGENCY_STOP, "emergency"),  # ROBOT_EMERGENCY_STOP
    8: (SafetyState.PROTECTIVE_STOP, "safeguard"),  # VIOLATION
    9: (SafetyState.PROTECTIVE_STOP, "safeguard"),  # FAULT
    10: (SafetyState.PROTECTIVE_STOP, "safeguard"),
    11: (SafetyState.PROTECTIVE_STOP, "safeguard"),
    12: (SafetyState.PROTECTIVE_STOP, "safeguard"),
    13: (SafetyState.PROTECTIVE_STOP, "safeguard"),
    99: (SafetyState.PROTECTIVE_STOP, "safeguard"),  # unknown: not a mode that may move
}


def test_every_mode_is_listed() -> None:
    assert set(SAFETY_MODES) | {99} == set(EXPECTED)


@pytest.mark.parametrize("mode", sorted(EXPECTED))
def test_each_mode_maps_to_a_state_and_a_kind(mode: int) -> None:
    state, kind = EXPECTED[mode]
    assert safety_state_of(mode, False, False) is state
    if kind is not None:
        assert stop_kind(mode, False, False) == kind


def test_the_flags_count_on_their_own() -> None:
    assert safety_state_of(1, True, False) is SafetyState.PROTECTIVE_STOP  # the flag, the mode still NORMAL
    assert safety_state_of(1, False, True) is SafetyState.EMERGENCY_STOP
    assert safety_state_of(3, False, True) is SafetyState.EMERGENCY_STOP  # emergency wins
    assert stop_kind(1, False, True) == "emergency"


def _move(duration: float = 0.3) -> JointTrajectory:
    t = np.linspace(0.0, duration, 40)
    s = 0.5 - 0.5 * np.cos(np.pi * t / duration)
    sd = 0.5 * np.pi / duration * np.sin(np.pi * t / duration)
    dq = np.full(6, 0.05)
    return JointTrajectory(t, HOME + s[:, None] * dq, sd[:, None] * dq)


@pytest.fixture
def robot() -> FakeController:
    return FakeController(q=HOME.copy())


@pytest.fixture
def arm(robot: FakeController) -> Iterator[URArm]:
    a = URArm(URConfig(host="fake", watchdog_timeout_s=0.5), RobotConfig(), rtde_factory=fake_rtde_factory(robot))
    yield a
    a.disconnect()


@pytest.mark.parametrize("mode", [m for m, (s, _) in EXPECTED.items() if s is not SafetyState.NORMAL])
def test_a_mode_change_alone_stops_the_stream(arm: URArm, robot: FakeController, mode: int) -> None:
    robot.mode_at = (10, mode)  # servoJ keeps answering True: the driver must read the mode itself
    with pytest.raises(SafetyStopError) as err:
        arm.execute(_move())
    assert err.value.kind == EXPECTED[mode][1]
    assert len(robot.named("servoJ")) == 11  # nothing sent after the period the mode changed in


@pytest.mark.parametrize("mode", [1, 2])
def test_normal_and_reduced_keep_moving(arm: URArm, robot: FakeController, mode: int) -> None:
    robot.mode_at = (10, mode)
    assert arm.execute(_move()).completed


def test_a_refused_servoj_alone_stops_the_stream(arm: URArm, robot: FakeController) -> None:
    robot.refuse_at = 10  # the mode stays NORMAL: only servoJ's answer says something is wrong
    with pytest.raises(HardwareError, match="servoJ refused"):
        arm.execute(_move())
    assert len(robot.named("servoJ")) == 11
    assert robot.named("servoStop")  # and the stream was stopped


def test_only_a_protective_stop_is_unlocked_remotely(arm: URArm, robot: FakeController) -> None:
    from fakes.rtde import fake_dashboard_factory

    arm._dashboard_factory = fake_dashboard_factory(robot)
    robot.unlock_after_s = 0.0
    for mode, kind in ((5, "safeguard"), (8, "safeguard"), (9, "safeguard"), (7, "emergency")):
        robot.safety_mode = mode
        with pytest.raises(SafetyStopError, match="only a person") as err:
            arm.unlock_protective_stop()
        assert err.value.kind == kind and not robot.named("unlockProtectiveStop")
    robot.safety_mode = 3
    arm.unlock_protective_stop()
    assert robot.safety_mode == 1 and robot.named("unlockProtectiveStop")
