"""The UR control loop never pauses for Python's garbage collector (issue #19, finding 7): a
collection of a large heap in the middle of a servoJ stream stalled the loop for 0.09-0.12 s, past
the 0.05 s client watchdog, which on a real cell is a spurious stop mid-trajectory."""

from __future__ import annotations

import gc
import time

import numpy as np
from fakes.rtde import FakeController, fake_rtde_factory

from robots.settings.devices import RobotConfig
from robots.settings.hardware import URConfig
from robots.types import JointTrajectory
from robots.ur import URArm

HOME = np.array([0.0, -1.7, 1.7, -1.57, -1.57, 0.0])


def _move(q0: np.ndarray, dq: np.ndarray, duration: float, n: int = 60) -> JointTrajectory:
    t = np.linspace(0.0, duration, n)
    s = 0.5 - 0.5 * np.cos(np.pi * t / duration)
    sd = 0.5 * np.pi / duration * np.sin(np.pi * t / duration)
    return JointTrajectory(t, q0 + s[:, None] * dq, sd[:, None] * dq)


def _slow_full_collection(phase: str, info: dict) -> None:
    if phase == "start":
        time.sleep(0.1)  # what collecting a large heap costs (0.09-0.12 s measured)


def test_a_full_collection_cannot_stall_the_stream() -> None:
    robot = FakeController(q=HOME.copy())
    arm = URArm(URConfig(host="fake"), RobotConfig(), rtde_factory=fake_rtde_factory(robot))
    old = gc.get_threshold()
    gc.callbacks.append(_slow_full_collection)
    try:
        gc.set_threshold(1, 1, 1)  # every allocation may run a full collection
        res = arm.execute(_move(HOME, np.full(6, 0.05), 0.6))
        assert gc.isenabled()  # the driver gives the collector back after the stream
    finally:
        gc.callbacks.remove(_slow_full_collection)
        gc.set_threshold(*old)
        arm.disconnect()
    assert res.completed
    assert len(robot.named("servoJ")) > 250 and robot.named("servoStop")
