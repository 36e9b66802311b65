"""The ``ur_robotiq_shadow`` backend: the simulated cell, seen through the real drivers' checks.

Every arm trajectory first goes through exactly what ``URArm.execute`` checks before motion
(limits, the servo stream at the hardware control rate, the workspace box) with the
``[hardware]`` settings; every gripper command is turned into the Robotiq registers it would set.
What would be sent is printed (and optionally appended to a JSONL file); then the simulator
executes it. Nothing connects to hardware. A trajectory the real arm would refuse is refused
here too, before the simulator moves.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from robots.hal import Arm, Gripper
from robots.robotiq.calibration import RobotiqCalibration
from robots.robotiq.gripper import registers_for_close, registers_for_open
from robots.settings import CellSettings
from robots.sim.backend import SimCell
from robots.sim.backend import make_backend as make_sim
from robots.types import (
    ContactGuard,
    ExecutionResult,
    FloatArray,
    GripperResult,
    GripperSpecs,
    JointTrajectory,
    SafetyState,
)
from robots.ur.checks import check_planned, prepare_stream, ur_specs
from robots.ur.kinematics import tcp_poses

BACKEND_NAME = "ur_robotiq_shadow"


class ShadowLog:
    """What the hardware would have received, in order."""

    def __init__(self, *, echo: bool = True, path: str | None = None) -> None:
        self.records: list[dict[str, Any]] = []
        self.echo = echo
        self.path = Path(path) if path else None

    def add(self, device: str, command: str, **fields: Any) -> None:
        rec = {"device": device, "command": command, **fields}
        self.records.append(rec)
        if self.echo:
            extra = " ".join(f"{k}={v}" for k, v in fields.items())
            print(f"[shadow] {device}: {command} {extra}".rstrip(), file=sys.stderr)
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with self.path.open("a") as f:  # an append-only log, like attempts.jsonl
                f.write(json.dumps(rec) + "\n")


class ShadowArm(Arm):
    def __init__(self, inner: Arm, config: CellSettings, log: ShadowLog) -> None:
        self.inner, self.log = inner, log
        self.cfg = config.hardware.ur
        # what the real arm would enforce; and what the simulated one can do (feel contact, unlock)
        self.specs = dataclasses.replace(
            ur_specs(self.cfg, config.robot),
            feels_contact=inner.specs.feels_contact,
            unlock_wait_s=inner.specs.unlock_wait_s,
        )

    def joint_positions(self) -> FloatArray:
        return self.inner.joint_positions()

    def joint_velocities(self) -> FloatArray:
        return self.inner.joint_velocities()

    def tcp_pose(self) -> FloatArray:
        return self.inner.tcp_pose()

    def safety_state(self) -> SafetyState:
        return self.inner.safety_state()

    def execute(self, trajectory: JointTrajectory) -> ExecutionResult:
        self._shadow_checks(trajectory)
        return self.inner.execute(trajectory)

    def execute_guarded(self, trajectory: JointTrajectory, guard: ContactGuard) -> ExecutionResult:
        self._shadow_checks(trajectory)
        self.log.add("ur", "startContactDetection", force_n=guard.force)
        return self.inner.execute_guarded(trajectory, guard)

    def check_motion(self, trajectory: JointTrajectory) -> None:
        check_planned(trajectory, self.cfg, self.specs)  # what the real arm would refuse at PLAN

    def unlock_protective_stop(self) -> None:
        self.log.add("dashboard", "unlockProtectiveStop")
        self.inner.unlock_protective_stop()

    def _shadow_checks(self, trajectory: JointTrajectory) -> None:
        """What URArm.execute checks before motion, and what it would send, logged."""
        stream = prepare_stream(trajectory, self.inner.joint_positions(), self.cfg, self.specs)
        q = stream.positions
        speed = np.abs(np.diff(q, axis=0)).max(axis=0) / stream.dt if len(q) > 1 else np.zeros(q.shape[1])
        z = tcp_poses(q, self.cfg.model, self.cfg.tcp_offset)[:, 2, 3]
        self.log.add(
            "ur",
            "servoJ stream",
            targets=len(stream),
            rate_hz=self.cfg.control_rate_hz,
            duration_s=round(trajectory.duration, 4),
            lookahead_s=self.cfg.servo_lookahead_s,
            gain=self.cfg.servo_gain,
            q_start=np.round(q[0], 4).tolist(),
            q_end=np.round(q[-1], 4).tolist(),
            peak_speed_frac=round(float((speed / self.specs.velocity_limits).max()), 3),
            tcp_z_min_base=round(float(z.min()), 4),
        )
        self.log.add("ur", "servoStop", a=self.cfg.servo_stop_deceleration)

    def stop(self) -> None:
        self.log.add("ur", "stopJ", a=self.cfg.stop_deceleration)
        self.inner.stop()


class ShadowGripper(Gripper):
    def __init__(self, inner: Gripper, config: CellSettings, log: ShadowLog) -> None:
        self.inner, self.log = inner, log
        rq = config.hardware.robotiq
        self.cal = RobotiqCalibration.from_config(rq)
        self.default_speed, self.default_force = config.gripper.close_speed, config.gripper.close_force
        self.specs = GripperSpecs(
            min_width=rq.closed_width, max_width=rq.open_width, max_force=rq.max_force, max_speed=rq.max_speed
        )

    def _send(self, regs: tuple[int, int, int]) -> None:
        pos, spe, force = regs
        self.log.add("robotiq", f"SET POS {pos} SPE {spe} FOR {force} GTO 1")

    def open(self, width: float | None = None, speed: float | None = None) -> GripperResult:
        self._send(registers_for_open(self.cal, width, speed or self.default_speed, self.default_force))
        return self.inner.open(width, speed)

    def close(self, speed: float | None = None, force: float | None = None) -> GripperResult:
        self._send(registers_for_close(self.cal, speed or self.default_speed, force or self.default_force))
        return self.inner.close(speed, force)

    def width(self) -> float:
        return self.inner.width()


@dataclass
class ShadowCell(SimCell):
    """The simulated cell with the real drivers' checks in front of its arm and gripper; the
    simulator's own controls stay those of the simulated arm."""

    shadow_log: ShadowLog | None = None


def make_backend(config: CellSettings) -> ShadowCell:
    cell = make_sim(config)
    log = ShadowLog(echo=config.hardware.shadow_print, path=config.hardware.shadow_log)
    fields = {f.name: getattr(cell, f.name) for f in dataclasses.fields(SimCell)}
    fields.update(
        arm=ShadowArm(cell.arm, config, log),
        gripper=ShadowGripper(cell.gripper, config, log),
        backend_name=BACKEND_NAME,
    )
    return ShadowCell(**fields, shadow_log=log)
