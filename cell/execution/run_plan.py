"""Running a grasp plan (``cell.planning.grasp_motion.plan_grasp``) on the HAL, stage by stage:
arm stages through ``arm.execute`` (which validates each trajectory first), gripper stages through
``gripper.open/close``, target contact declared through a ``ContactPolicy``."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from cell.execution.approach import back_off, points_between_jaws
from cell.execution.contact import ContactPolicy, NoContactPolicy
from cell.execution.verify import VerifyResult, verify_hold
from cell.planning.grasp_motion import GraspPlan, Stage
from cell.planning.timing import Limits, time_path
from robots.errors import HardwareError, SensorError
from robots.hal import Arm, CellHardware
from robots.types import ContactEvent, ContactGuard, ExecutionResult, FloatArray, GripperResult, JointTrajectory

NO_CONTACT = NoContactPolicy()
START_TOLERANCE = 0.015  # rad; below every arm's own start check (the UR's and the simulator's: 0.02)
BRIDGE_MAX = 0.1  # rad: larger gaps are not bridged (the bridge is not collision-checked)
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
    plan: GraspPlan | None = None  # the plan to go on with (re-planned after an early close)
    contact: ContactEvent | None = None  # where the guarded approach stopped
    closed_early: float | None = None  # m short of the grasp where it closed instead
    backed_off: bool = False  # the approach backed off from a contact: the candidate failed


@dataclass(frozen=True)
class ApproachGuard:
    """How the approach is guarded (on an arm whose specs say it feels contact): the force that
    stops it, how many perceived target points must lie between the jaws where it stopped to close
    there, the speed of a back-off, and how the rest of the grasp is re-planned after an early
    close (``replan(plan, q_now)`` -> a new plan, or a rejection)."""

    force: float
    min_points: int
    back_off_speed: float
    replan: Callable[[GraspPlan, FloatArray], object] | None = None
    max_force: float | None = None  # N across the approach (None: = force)


def execute_grasp_plan(
    plan: GraspPlan,
    cell: CellHardware,
    cfg: object | None = None,
    *,
    stages: tuple[str, ...] | None = None,
    verify: bool = True,
    contact: ContactPolicy = NO_CONTACT,
    guard: ApproachGuard | None = None,
    raise_errors: bool = False,
    bridge_tolerance: float = 0.005,
    end_tolerance: float = 0.01,
) -> StageExecution:
    """Run the plan's stages (all, or the named ones in plan order) on a ``CellHardware``: arm
    stages through ``arm.execute`` (which validates each trajectory first), gripper stages through
    ``gripper.open/close``. With a ``guard`` the approach stops at the first contact felt: it closes
    there when the jaws straddle the target (the rest re-planned; ``StageExecution.plan`` is the plan
    to go on with), else it backs off and stops (``backed_off``). After ``lift``, when ``verify``
    and ``cfg`` are given, the grasp is checked with ``verify_hold``; a failed check stops before
    the transit. ``contact`` hears when target contact begins (the approach) and ends (the
    release). An arm stage that ends more than ``end_tolerance`` rad off its planned end (pressed
    against something the camera did not see) stops the run. Hardware errors stop the run, are
    returned (or raised) and end target contact; after a blocked stage, a back-off or a failed
    verify it stays allowed, so that a retreat may leave the contact (the retreat ends it)."""
    arm, gripper = cell.arm, cell.gripper
    out = StageExecution(completed=False, plan=plan)
    names = [st.name for st in plan.stages if stages is None or st.name in stages]
    for name in names:
        st = out.plan.stage(name)
        try:
            if st.name == "approach":
                contact.target_contact(True)
            if st.kind == "arm":
                assert st.trajectory is not None
                if not _run_arm_stage(arm, st, out, guard, bridge_tolerance, end_tolerance):
                    return out
            elif st.gripper_command == "close":
                out.gripper = gripper.close()
                out.results[st.name] = out.gripper
            else:
                # a pre-shape the hand's model allows may lie past this gripper's calibrated stroke
                width = None if st.gripper_width is None else min(st.gripper_width, gripper.specs.max_width)
                out.results[st.name] = gripper.open(width)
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
    out.reason = "all stages ran" if out.closed_early is None else f"closed {out.closed_early * 1000:.0f} mm early"
    return out


def _run_arm_stage(
    arm: Arm, st: Stage, out: StageExecution, guard: ApproachGuard | None, bridge_tol: float, end_tol: float
) -> bool:
    """One arm stage (after a short bridge back onto the plan when the arm was pushed off it); the
    approach guarded where the arm feels contact. False when the run must stop here."""
    traj = st.trajectory
    assert traj is not None
    bridge = _bridge(arm, traj, bridge_tol)
    if bridge is not None:  # the arm was pushed off the plan (contact, grip): rejoin it
        out.results[f"{st.name}_bridge"] = arm.execute(bridge)
        out.trajectories[f"{st.name}_bridge"] = bridge
    off = float(np.max(np.abs(np.asarray(arm.joint_positions(), float) - traj.positions[0])))
    if not (off <= START_TOLERANCE):
        # the plan no longer starts where the arm is (pushed further than a bridge may go): the
        # stage is not sent, so the arm never has to refuse a trajectory the planner validated
        out.failed_stage = st.name
        out.reason = f"{st.name}: the arm is {off:.3f} rad off where the stage starts (pushed off the plan)"
        return False
    guarded = st.name == "approach" and guard is not None and arm.specs.feels_contact
    if guarded:
        assert guard is not None
        res = arm.execute_guarded(
            traj, ContactGuard(guard.force, tuple(_approach_direction(arm, traj)), guard.max_force)
        )
    else:
        res = arm.execute(traj)
    out.results[st.name] = res
    out.trajectories[st.name] = traj
    if res.contact is not None:
        assert guard is not None
        return _on_contact(arm, st, res, out, guard)
    gap = float(np.max(np.abs(np.asarray(res.final_positions) - traj.positions[-1])))
    if not (gap <= end_tol):  # held off the plan's end: blocked by something unseen
        out.failed_stage = st.name
        out.reason = f"{st.name}: the arm stopped {gap:.3f} rad short of the planned end (blocked)"
        return False
    return True


def _on_contact(arm: Arm, st: Stage, res: ExecutionResult, out: StageExecution, guard: ApproachGuard) -> bool:
    """The approach stopped at a contact: close there if the jaws straddle the target (and the rest
    can be re-planned from here), else back off. True when the grasp goes on (closed early)."""
    event = res.contact
    assert event is not None and st.trajectory is not None
    out.contact = event
    T_tcp = np.asarray(arm.tcp_pose(), float)
    if not (np.isfinite(event.force) and np.all(np.isfinite(T_tcp))):  # no evidence to close or back off on
        raise SensorError(f"the approach stopped at a contact with force {event.force} N, TCP {T_tcp[:3, 3].tolist()}")
    plan = out.plan
    n = points_between_jaws(plan.target_points, T_tcp, plan.grasp.width if plan.opening is None else plan.opening)
    short = float(np.linalg.norm(plan.T_world_tcp[:3, 3] - T_tcp[:3, 3]))
    where = f"contact ({event.force:.0f} N, {event.where}) {short * 1000:.0f} mm before the grasp"
    if n >= guard.min_points and guard.replan is not None:
        new = guard.replan(plan, np.asarray(arm.joint_positions(), float))
        if isinstance(new, GraspPlan):
            out.plan, out.closed_early = new, short
            out.reason = f"{where}, {n} target points between the jaws: closing there"
            return True
        why = f"{where}: the rest could not be re-planned from there ({new})"
    else:
        why = f"{where}: {n} target points between the jaws (< {guard.min_points})"
    back = back_off(arm, st.trajectory, event, guard.back_off_speed)
    out.results["back_off"] = back
    out.backed_off, out.failed_stage = True, st.name
    out.reason = f"{why}; backed off along the approach"
    return False


def _approach_direction(arm: Arm, traj: JointTrajectory) -> FloatArray:
    """Unit direction of the approach in the world: the TCP's x axis now (it approaches along it)."""
    return np.asarray(arm.tcp_pose(), float)[:3, 0]


def _bridge(arm: Arm, traj: JointTrajectory, tolerance: float) -> JointTrajectory | None:
    """A short, slow straight joint move from where the arm is to where ``traj`` starts, when they
    differ by more than ``tolerance`` rad (e.g. after the close pulled the wrist), else None. Only
    small gaps are bridged (the move is not collision-checked): after a bigger one the stage is
    not run (``_run_arm_stage``)."""
    q_now = np.asarray(arm.joint_positions(), float)
    q0 = np.asarray(traj.positions[0], float)
    gap = float(np.max(np.abs(q_now - q0)))
    if gap <= tolerance or gap > BRIDGE_MAX:
        return None
    specs = arm.specs
    rate = 1.0 / float(traj.times[1] - traj.times[0])
    lim = Limits.of(specs, 0.1, rate)
    return time_path(np.stack([q_now, q0]), lim, joint_names=traj.joint_names)
