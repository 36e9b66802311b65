"""The algorithms the behaviours call (``cell.supervisor.context.Stages``) bound to the real ones,
on the HAL devices only.

``RealStages`` uses ``cell.perception.process_frame``, ``cell.grasping.gpg.sample_grasps`` and a
``cell.scoring`` scorer; for motion ``cell.planning.grasp_motion.plan_grasp`` per candidate against
a planning scene built once per perception, ``cell.execution`` to run the grasp and drop stages
and to retreat home, and ``cell.execution.verify.verify_hold`` for VERIFY (robot-side signals only).
What the arm may touch comes from a ``ContactPolicy``, and a move home that cannot be planned may
fall back to a backend's ``unplanned_home`` move: both are given by the layer that built the cell.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from cell.execution.contact import ContactPolicy, NoContactPolicy
from cell.execution.held import PutAway, put_away_held
from cell.execution.retreat import UnplannedMove, retreat_home
from cell.execution.run_plan import GRASP_STAGES, ApproachGuard, execute_grasp_plan
from cell.execution.verify import verify_hold
from cell.grasping.gpg import sample_grasps
from cell.grasping.hand import ROBOTIQ_2F85
from cell.perception import process_frame
from cell.perception.fixtures import Region
from cell.perception.pipeline import PerceptionResult
from cell.planning.grasp_motion import GraspPlan, arm_limits_from_specs, plan_grasp, replan_from_contact
from cell.planning.kinematics import kinematics_from_config
from cell.planning.scene import PlanningScene, scene_from_config
from cell.planning.self_filter import not_objects
from cell.supervisor.records import GraspExecution, PlanResult
from cell.types import Grasp, PointCloud
from robots.errors import InvalidTrajectoryError
from robots.types import CameraFrame, ExecutionResult

if TYPE_CHECKING:
    from cell.config import CellConfig
    from cell.scoring.scorers import Scorer
    from cell.supervisor.context import Context
    from robots.hal import CellHardware


class RealStages:
    def __init__(
        self,
        config: CellConfig,
        hw: CellHardware,
        scorer: Scorer | None = None,
        *,
        contact: ContactPolicy | None = None,
        unplanned_home: UnplannedMove | None = None,
    ) -> None:
        self.hw = hw
        self.config = config  # the sim world and the planning scene share config.world
        if scorer is None:
            from cell.scoring import make_scorer

            scorer = make_scorer(config.scoring.scorer, config.scoring)
        self.scorer = scorer
        self.hand = ROBOTIQ_2F85
        self.kin = kinematics_from_config(self.config)
        self.contact = contact or NoContactPolicy()
        self.unplanned_home = unplanned_home
        self._scene: PlanningScene | None = None
        self._scene_for: PerceptionResult | None = None

    # --- perception, sampling, scoring ---------------------------------------------------------
    def perceive(self, frame: CameraFrame) -> PerceptionResult:
        return process_frame(frame, self.config.perception, self.not_objects())

    def not_objects(self) -> tuple[Region, ...]:
        """What the cloud must leave out: the bin, and the robot where it stands now (read from the arm)."""
        q = None if self.hw is None else self.hw.arm.joint_positions()
        return not_objects(self.config, self.kin, q)

    def sample(self, perception: PerceptionResult, rng: np.random.Generator) -> list[Grasp]:
        return sample_grasps(
            perception.cloud, perception.plane, self.hand, self.config.sampling, rng, views=perception.views
        )

    def score(self, grasps: list[Grasp], cloud: PointCloud | None) -> np.ndarray:
        return self.scorer(grasps, cloud)

    # --- motion --------------------------------------------------------------------------------
    def planning_scene(self, ctx: Context) -> PlanningScene:
        """The planning scene of the current perception (built once per PERCEIVE)."""
        # the perception itself, not its id(): a freed result's address is reused by the next one,
        # which then got the last attempt's scene
        key = ctx.perception
        if self._scene is None or self._scene_for is not key:
            cloud = None
            if ctx.perception is not None:
                cloud = ctx.perception.scene_cloud
                if cloud is None or not len(cloud):
                    cloud = ctx.perception.cloud
            self._scene = scene_from_config(self.kin, self.config, cloud)
            self._scene_for = key
        return self._scene

    def plan(self, grasp: Grasp, ctx: Context) -> PlanResult:
        # Plan against the arm we drive (its limits and control rate), not the config's copy: a
        # real UR refuses samples above its own limits, whatever the simulator allowed.
        limits = arm_limits_from_specs(self.hw.arm.specs)
        q = self.hw.arm.joint_positions()
        res = plan_grasp(grasp, q, self.planning_scene(ctx), self.config, hand=self.hand, limits=limits)
        if ctx.record is not None:
            ctx.record.extra.setdefault("plan_timings", []).append(
                {k: round(float(v), 5) for k, v in res.timings.items()}
            )
        if not isinstance(res, GraspPlan):
            return PlanResult(False, reason=str(res))
        refused = self._arm_refuses(res)
        if refused:
            return PlanResult(False, reason=refused)
        pre = res.stage("pre_grasp").trajectory
        return PlanResult(True, plan=res, trajectory=pre, opening=res.opening, drop=res.drop)

    def _arm_refuses(self, plan: GraspPlan) -> str:
        """Why the arm would refuse one of the plan's motions (a UR's workspace box, which the
        planning scene does not model), or "": it refused mid-attempt, a fault that stopped the run."""
        for stage in plan.stages:
            if stage.trajectory is None:
                continue
            try:
                self.hw.arm.check_motion(stage.trajectory)
            except InvalidTrajectoryError as exc:
                return f"arm_refuses ({stage.name}): {exc}"
        return ""

    def approach_guard(self, ctx: Context) -> ApproachGuard | None:
        """The guarded approach of [planning] (None when ``approach_guard_force`` is 0): the arm
        stops at a contact felt above the force, closes there when the perceived target lies between
        the jaws (the rest re-planned in this perception's scene), else backs off. Only an arm whose
        specs say it feels contact is guarded (``execute_grasp_plan``)."""
        p = self.config.planning
        if p.approach_guard_force <= 0:
            return None
        scene, limits = self.planning_scene(ctx), arm_limits_from_specs(self.hw.arm.specs)

        def replan(plan: GraspPlan, q_now: np.ndarray) -> object:
            new = replan_from_contact(plan, q_now, scene, self.config, limits=limits)
            refused = self._arm_refuses(new) if isinstance(new, GraspPlan) else ""
            if refused:  # the arm would refuse it mid-way: back off instead
                return refused
            if isinstance(new, GraspPlan) and new.drop is not None and ctx.record is not None:
                ctx.record.extra["drop"] = {**new.drop, "replanned": True}  # the drop that runs now
            return new

        return ApproachGuard(
            p.approach_guard_force, p.early_close_min_points, p.back_off_speed_scale, replan, p.approach_guard_max_force
        )

    def execute(self, plan: GraspPlan, ctx: Context) -> GraspExecution:
        ex = execute_grasp_plan(
            plan, self.hw, self.config, stages=GRASP_STAGES, verify=False, contact=self.contact,
            guard=self.approach_guard(ctx),
        )  # fmt: skip
        if ex.plan is not plan:  # closed early: DROP goes on with the lift and transit re-planned from there
            ctx.plan = ex.plan
        seq = list(ex.results)
        trajectories = dict(ex.trajectories)
        if ex.failed_stage and ex.failed_stage in {st.name for st in plan.stages}:
            seq.append(ex.failed_stage)
            failed = plan.stage(ex.failed_stage)
            if failed.trajectory is not None:  # what was commanded when it stopped
                trajectories[ex.failed_stage] = failed.trajectory
        out = GraspExecution(
            ex.completed, ex.reason, ex.gripper, trajectories, seq, ex.contact, ex.closed_early, ex.backed_off
        )
        if ex.error is not None:
            ctx.execution = out  # what ran before the error, for the record and --resim
            raise _with_stage(ex.error, ex.failed_stage)
        return out

    def verify(self, ctx: Context) -> dict[str, Any]:
        close = None if ctx.execution is None else ctx.execution.gripper
        return verify_hold(self.hw.gripper, self.hw.clock, close, self.config.planning).as_dict()

    def _run_stages(self, ctx: Context, names: tuple[str, ...]) -> ExecutionResult:
        ex = execute_grasp_plan(
            ctx.plan, self.hw, self.config, stages=names, verify=False, raise_errors=True, contact=self.contact
        )
        for name, traj in ex.trajectories.items():
            ctx.log.executed(ctx, traj, name=name)
        q = self.hw.arm.joint_positions()
        return ExecutionResult(ex.completed, 0.0, q, 0.0, stop_reason=ex.reason if not ex.completed else None)

    def move_to_drop(self, ctx: Context) -> ExecutionResult:
        return self._run_stages(ctx, ("transit",))

    def release_and_home(self, ctx: Context) -> ExecutionResult:
        try:
            result = self._run_stages(ctx, ("release",))
            if result.completed:
                ctx.jaws_opened = True  # from here on an open width is the release's, not an object's
                ctx.released_over_bin = True  # delivered, whatever the move home does next
                result = self._run_stages(ctx, ("home",))
        finally:
            self.contact.target_contact(False)
        return result

    def put_away_held(self, ctx: Context) -> PutAway:
        """RECOVER with an object in the jaws: carried to the bin, else put back where it was taken
        (``cell.execution.held``); the jaws open only there."""
        self.contact.target_contact(True)  # it is carried as in the transit
        try:
            out = put_away_held(self.hw.arm, self.hw.gripper, self.planning_scene(ctx), ctx.plan, self.config)
        finally:
            self.contact.target_contact(False)
        if out.trajectory is not None:
            ctx.log.executed(ctx, out.trajectory, name="recover_held")
        if ctx.record is not None:
            ctx.record.extra["recover_held"] = out.how
        ctx.released_over_bin = ctx.released_over_bin or out.in_bin
        return out

    def retreat_home(self, ctx: Context) -> ExecutionResult:
        """After a failed grasp: a collision-free joint motion home (planned against the last
        perceived scene)."""
        home = np.asarray(self.config.robot.home, dtype=float)
        came_by = []
        if ctx.execution is not None:  # what ran this attempt, in order (the way back, if need be)
            came_by = [ctx.execution.trajectories[n] for n in ctx.execution.sequence if n in ctx.execution.trajectories]
        r = retreat_home(
            self.hw.arm,
            self.planning_scene(ctx),
            home,
            self.config,
            contact=self.contact,
            unplanned_home=self.unplanned_home,
            came_by=came_by,
        )
        if r.fallback is not None and ctx.record is not None:
            ctx.record.extra["recover_fallback"] = r.fallback
        if r.trajectory is not None:
            ctx.log.executed(ctx, r.trajectory, name="recover")
        return r.result


def _with_stage(err: Exception, stage: str | None) -> Exception:
    """The same error, its message prefixed with the plan stage it happened in."""
    if stage and err.args:
        err.args = (f"in stage {stage}: {err.args[0]}", *err.args[1:])
    return err
