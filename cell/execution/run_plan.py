"""Running a grasp plan (``cell.planning.grasp_motion.plan_grasp``) on the HAL, stage by stage:
arm stages through ``arm.execute`` (which validates each trajectory first), gripper stages through
``gripper.open/close``, target contact declared through a ``ContactPolicy``."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cell.execution.contact import ContactPolicy, NoContactPolicy
from cell.execution.verify import VerifyResult, verify_hold
from cell.planning.grasp_motion import GraspPlan
from cell.planning.timing import Limits, time_path
from robots.errors import HardwareError
from robots.hal import Arm, CellHardware
from robots.types import GripperResult, JointTrajectory

NO_CONTACT = NoContactPolicy()
GRASP_STAGES = ("open", "pre_grasp", "approach", "close", "lift")
DROP_STAGES = ("transit", "release", "home")


@dataclass
class StageExecution:
    """What running (some of) a plan's stages gave. Field names follow the supervisor's record."""

    completed: bool
    reason: str = ""
    gripper: GripperResult | None = None  # the close command's result (width, object detected)
    trajectories: dict[str, JointTrajectory] = field(default_factory=dict)  # executed arm stages
    results: dict[str, object] = field(default_factory=dict)  # stage -> ExecutionResult / GripperResult
    failed_stage: str | None = None
    verify: VerifyResult | None = None
    error: Exception | None = None


def execute_grasp_plan(
    plan: GraspPlan,
    cell: CellHardware,
    cfg: object | None = None,
    *,
    stages: tuple[str, ...] | None = None,
    verify: bool = True,
    contact: ContactPolicy = NO_CONTACT,
    raise_errors: bool = False,
    bridge_tolerance: float = 0.005,
    end_tolerance: float = 0.01,
) -> StageExecution:
    """Run the plan's stages (all, or the named ones in plan order) on a ``CellHardware``: arm
    stages through ``arm.execute`` (which validates each trajectory first), gripper stages through
    ``gripper.open/close``. After ``lift``, when ``verify`` and ``cfg`` are given, the grasp is
    checked with ``verify_hold``; a failed check stops before the transit. ``contact`` hears when
    target contact begins (the approach) and ends (the release). An arm stage that ends more than
    ``end_tolerance`` rad off its planned end (pressed against something the camera did not see)
    stops the run. Hardware errors stop the run, are returned (or raised) and end target contact;
    after a blocked stage or a failed verify it stays allowed, so that a retreat may leave the
    contact (the retreat ends it)."""
    arm, gripper = cell.arm, cell.gripper
    wanted = set(stages) if stages is not None else None
    out = StageExecution(completed=False)
    for st in plan.stages:
        if wanted is not None and st.name not in wanted:
            continue
        try:
            if st.name == "approach":
                contact.target_contact(True)
            if st.kind == "arm":
                assert st.trajectory is not None
                bridge = _bridge(arm, st.trajectory, bridge_tolerance)
                if bridge is not None:  # the arm was pushed off the plan (contact, grip): rejoin it
                    out.results[f"{st.name}_bridge"] = arm.execute(bridge)
                    out.trajectories[f"{st.name}_bridge"] = bridge
                res = arm.execute(st.trajectory)
                out.results[st.name] = res
                out.trajectories[st.name] = st.trajectory
                gap = float(np.max(np.abs(np.asarray(res.final_positions) - st.trajectory.positions[-1])))
                if gap > end_tolerance:  # held off the plan's end: blocked by something unseen
                    out.failed_stage = st.name
                    out.reason = f"{st.name}: the arm stopped {gap:.3f} rad short of the planned end (blocked)"
                    return out
            elif st.gripper_command == "close":
                out.gripper = gripper.close()
                out.results[st.name] = out.gripper
            else:
                out.results[st.name] = gripper.open(st.gripper_width if st.gripper_width is not None else None)
                if st.name == "release":
                    contact.target_contact(False)
        except (HardwareError, ValueError) as exc:
            out.failed_stage, out.error = st.name, exc
            out.reason = f"{st.name}: {type(exc).__name__}: {exc}"
            contact.target_contact(False)  # whatever comes next must not touch objects unchecked
            if raise_errors:
                raise
            return out
        if st.name == "lift" and verify and cfg is not None:
            out.verify = verify_hold(gripper, cell.clock, out.gripper, cfg.planning)  # type: ignore[attr-defined]
            if not out.verify.holding:
                out.failed_stage = "verify"
                out.reason = f"verify: {out.verify.reason}"
                return out
    out.completed = True
    out.reason = "all stages ran"
    return out


def _bridge(arm: Arm, traj: JointTrajectory, tolerance: float) -> JointTrajectory | None:
    """A short, slow straight joint move from where the arm is to where ``traj`` starts, when they
    differ by more than ``tolerance`` rad (e.g. after the close pulled the wrist), else None. Only
    small gaps are bridged (the move is not collision-checked): a big one is left to the arm's
    own start check."""
    q_now = np.asarray(arm.joint_positions(), float)
    q0 = np.asarray(traj.positions[0], float)
    gap = float(np.max(np.abs(q_now - q0)))
    if gap <= tolerance or gap > 0.1:
        return None
    specs = arm.specs
    rate = 1.0 / float(traj.times[1] - traj.times[0])
    lim = Limits(np.asarray(specs.velocity_limits) * 0.1, np.asarray(specs.acceleration_limits) * 0.1, rate)
    return time_path(np.stack([q_now, q0]), lim, joint_names=traj.joint_names)
