"""Ways to cause the faults the HAL contract suite checks, one per kind of backend under test.

A real cell has no button for "a protective stop now" or "an object between the jaws": the suite
asks a rig for them and skips those checks where none exists (hardware). The simulated cell puts
static bodies into the world and pins the wrist; the fake UR controller and Robotiq server are
told to stop, lag or meet an object.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import AbstractContextManager, contextmanager
from typing import Protocol

import numpy as np
import pybullet as p

from fakes.robotiq_server import FakeRobotiqServer
from fakes.rtde import FakeController
from robots.sim.world import SimWorld


class FaultRig(Protocol):
    def obstacle(self) -> AbstractContextManager[None]:
        """While open: the next arm motion meets something that must protective-stop it."""

    def holdback(self) -> AbstractContextManager[None]:
        """While open: the arm cannot follow its commands (a tracking error)."""

    def object_between_jaws(self) -> AbstractContextManager[float | None]:
        """While open: a rigid object between the open jaws; yields its width (m) when known."""


class SimRig:
    """Faults in a PyBullet world: static spheres around or between the jaws, a pinned wrist."""

    def __init__(self, world: SimWorld) -> None:
        self.world = world

    def _jaw_centre(self) -> np.ndarray:
        a, b = self.world.pad_positions()
        return (np.asarray(a) + np.asarray(b)) / 2.0

    @contextmanager
    def _sphere(self, radius: float) -> Iterator[int]:
        c = self.world.client
        shape = p.createCollisionShape(p.GEOM_SPHERE, radius=radius, physicsClientId=c)
        body = p.createMultiBody(0, shape, basePosition=self._jaw_centre().tolist(), physicsClientId=c)
        try:
            yield body
        finally:
            p.removeBody(body, physicsClientId=c)

    @contextmanager
    def obstacle(self) -> Iterator[None]:
        with self._sphere(0.07):  # wider than the open jaws: it presses on the hand
            yield

    @contextmanager
    def object_between_jaws(self) -> Iterator[float]:
        radius = 0.02
        with self._sphere(radius):
            yield 2 * radius

    @contextmanager
    def holdback(self) -> Iterator[None]:
        w = self.world
        wrist = w.arm_joints[-1]
        pos, quat = p.getLinkState(w.robot, wrist, physicsClientId=w.client)[4:6]
        pin = p.createConstraint(
            w.robot, wrist, -1, -1, p.JOINT_FIXED, [0, 0, 0], [0, 0, 0], pos,
            childFrameOrientation=quat, physicsClientId=w.client,
        )  # fmt: skip
        try:
            yield
        finally:
            p.removeConstraint(pin, physicsClientId=w.client)


class FakeURRig:
    """Faults of the fake UR controller and the loopback Robotiq server (tests/fakes)."""

    def __init__(self, robot: FakeController, server: FakeRobotiqServer) -> None:
        self.robot, self.server = robot, server

    @contextmanager
    def obstacle(self) -> Iterator[None]:
        self.robot.protective_stop_at = self.robot.servo_count + 20
        try:
            yield
        finally:
            self.robot.protective_stop_at = None

    @contextmanager
    def holdback(self) -> Iterator[None]:
        lag, self.robot.lag_periods = self.robot.lag_periods, 10_000  # the joints stay where they were
        try:
            yield
        finally:
            self.robot.lag_periods = lag

    @contextmanager
    def object_between_jaws(self) -> Iterator[None]:
        self.server.object_at = 128  # the fingers meet it half-way closed
        try:
            yield
        finally:
            self.server.object_at = None
