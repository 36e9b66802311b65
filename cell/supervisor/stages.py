"""The algorithms the behaviours call, bound to the real stages (imported lazily, so the
supervisor imports and its tests run without them).

``RealStages`` uses ``cell.perception.process_frame``, ``cell.grasping.gpg.sample_grasps`` and
``cell.scoring.make_scorer``; for motion ``cell.planning.grasp_motion`` (``plan_grasp`` per
candidate against a planning scene built once per perception, ``execute_grasp_plan`` for the grasp
stages and for the drop stages, ``plan_joint_motion`` to go home) and for VERIFY
``cell.planning.verify.verify_hold`` (robot-side signals only).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

import numpy as np

from cell.supervisor.records import GraspExecution, PlanResult
from cell.types import ExecutionResult, Grasp

if TYPE_CHECKING:
    from cell.config import CellConfig
    from cell.supervisor.context import Context
    from robots.hal import CellHardware


def module_available(name: str) -> bool:
    try:
        importlib.import_module(name)
    except ModuleNotFoundError as exc:
        if exc.name and name.startswith(exc.name):
            return False
        raise
    return True


def stage_status() -> dict[str, bool]:
    """Which real stages are importable (what ``RealStages`` can use)."""
    return {
        name: module_available(name)
        for name in (
            "cell.perception",
            "cell.grasping.gpg",
            "cell.scoring",
            "cell.planning.kinematics",
            "cell.planning.grasp_motion",
            "robots.sim.backend",
            "robots.sim.scenes",
        )
    }


def _section(config: CellConfig, name: str, module: str, cls: str) -> Any:
    value = getattr(config, name, None)
    if value is None:
        value = getattr(importlib.import_module(module), cls)()
    return value


def _translate(T: np.ndarray, d: np.ndarray) -> np.ndarray:
    out = np.array(T, dtype=float)
    out[:3, 3] += d
    return out


class RealStages:
    def __init__(self, config: CellConfig, hw: CellHardware, scorer: Any = None) -> None:
        from cell.grasping.hand import ROBOTIQ_2F85
        from cell.planning.kinematics import kinematics_from_config

        self.hw = hw
        self.config = config  # the sim world and the planning scene share config.world
        self.perception_cfg = _section(config, "perception", "cell.config.perception", "PerceptionConfig")
        self.sampling_cfg = _section(config, "sampling", "cell.config.perception", "SamplingConfig")
        if scorer is None:
            from cell.scoring import make_scorer

            scorer = make_scorer(config.scoring.scorer, config.scoring)
        self.scorer = scorer
        self.hand = ROBOTIQ_2F85
        self.kin = kinematics_from_config(self.config)
        self._scene: Any = None
        self._scene_for: int | None = None

    # --- perception, sampling, scoring ---------------------------------------------------------
    def perceive(self, frame: Any) -> Any:
        from cell.perception import process_frame

        return process_frame(frame, self.perception_cfg)

    def sample(self, perception: Any, rng: np.random.Generator) -> list[Grasp]:
        from cell.grasping.gpg import sample_grasps

        return sample_grasps(perception.cloud, perception.plane, self.hand, self.sampling_cfg, rng)

    def score(self, grasps: list[Grasp], cloud: Any) -> np.ndarray:
        return self.scorer(grasps, cloud)

    # --- motion --------------------------------------------------------------------------------
    def planning_scene(self, ctx: Context) -> Any:
        """The planning scene of the current perception (built once per PERCEIVE)."""
        from cell.planning.scene import scene_from_config

        key = id(ctx.perception)
        if self._scene is None or self._scene_for != key:
            cloud = None
            if ctx.perception is not None:
                cloud = getattr(ctx.perception, "scene_cloud", None)
                if cloud is None or not len(cloud):
                    cloud = ctx.perception.cloud
            self._scene = scene_from_config(self.kin, self.config, cloud)
            self._scene_for = key
        return self._scene

    def plan(self, grasp: Grasp, ctx: Context) -> PlanResult:
        from cell.planning.grasp_motion import GraspPlan, arm_limits_from_specs, plan_grasp

        # Plan against the arm we drive (its limits and control rate), not the config's copy: a
        # real UR refuses samples above its own limits, whatever the simulator allowed.
        limits = arm_limits_from_specs(self.hw.arm.specs)
        q = self.hw.arm.joint_positions()
        res = plan_grasp(grasp, q, self.planning_scene(ctx), self.config, hand=self.hand, limits=limits)
        if ctx.record is not None:
            ctx.record.extra.setdefault("plan_timings", []).append(
                {k: round(float(v), 5) for k, v in getattr(res, "timings", {}).items()}
            )
        if not isinstance(res, GraspPlan):
            return PlanResult(False, reason=str(res))
        pre = res.stage("pre_grasp").trajectory
        return PlanResult(True, plan=res, trajectory=pre)

    def _contact_bodies(self, ctx: Context) -> list[int] | None:
        # sim only: the fingers may touch objects during the approach without a protective stop
        return None if ctx.oracle is None else list(ctx.oracle.object_body_ids())

    def execute(self, plan: Any, ctx: Context) -> GraspExecution:
        from cell.planning.grasp_motion import GRASP_STAGES, execute_grasp_plan

        ex = execute_grasp_plan(
            plan,
            self.hw,
            self.config,
            stages=GRASP_STAGES,
            verify=False,
            allowed_contact_bodies=self._contact_bodies(ctx),
        )
        seq = list(ex.results)
        trajectories = dict(ex.trajectories)
        if ex.failed_stage and ex.failed_stage in {st.name for st in plan.stages}:
            seq.append(ex.failed_stage)
            failed = plan.stage(ex.failed_stage)
            if failed.trajectory is not None:  # what was commanded when it stopped
                trajectories[ex.failed_stage] = failed.trajectory
        out = GraspExecution(ex.completed, ex.reason, ex.gripper, trajectories, seq)
        if ex.error is not None:
            ctx.execution = out  # what ran before the error, for the record and --resim
            raise _with_stage(ex.error, ex.failed_stage)
        return out

    def verify(self, ctx: Context) -> dict[str, Any]:
        from cell.planning.verify import verify_hold

        close = None if ctx.execution is None else ctx.execution.gripper
        return verify_hold(self.hw.gripper, self.hw.clock, close, self.config.planning).as_dict()

    def move_to_drop(self, ctx: Context) -> ExecutionResult:
        from cell.planning.grasp_motion import execute_grasp_plan

        ex = execute_grasp_plan(ctx.plan, self.hw, self.config, stages=("transit",), verify=False, raise_errors=True)
        for name, traj in ex.trajectories.items():
            ctx.log.executed(ctx, traj, name=name)
        q = self.hw.arm.joint_positions()
        return ExecutionResult(ex.completed, 0.0, q, 0.0, stop_reason=ex.reason if not ex.completed else None)

    def release_and_home(self, ctx: Context) -> ExecutionResult:
        from cell.planning.grasp_motion import execute_grasp_plan

        ex = execute_grasp_plan(
            ctx.plan, self.hw, self.config, stages=("release", "home"), verify=False, raise_errors=True
        )
        for name, traj in ex.trajectories.items():
            ctx.log.executed(ctx, traj, name=name)
        self._clear_contacts()
        q = self.hw.arm.joint_positions()
        return ExecutionResult(ex.completed, 0.0, q, 0.0, stop_reason=ex.reason if not ex.completed else None)

    def _clear_contacts(self) -> None:
        clear = getattr(self.hw.arm, "clear_allowed_contacts", None)
        if clear is not None:
            clear()

    def retreat_home(self, ctx: Context) -> ExecutionResult:
        """After a failed grasp: a collision-free joint motion home (planned against the last
        perceived scene); a straight joint move when the planner finds none."""
        from cell.planning.grasp_motion import plan_joint_motion

        arm = self.hw.arm
        home = np.asarray(self.config.robot.home, dtype=float)
        q = arm.joint_positions()
        if float(np.max(np.abs(q - home))) < 1e-3:
            self._clear_contacts()
            return ExecutionResult(True, 0.0, q, 0.0)
        try:
            traj = plan_joint_motion(self.planning_scene(ctx), q, home, self.config)
        except Exception as exc:  # PathError / TimingError: the start may touch the observed cloud
            from robots.sim.scripted import joint_move

            if ctx.record is not None:
                ctx.record.extra["recover_fallback"] = f"{type(exc).__name__}: {exc}"
            traj = joint_move(q, home, arm.specs, min_duration=1.0)
        result = arm.execute(traj)
        ctx.log.executed(ctx, traj, name="recover")
        self._clear_contacts()
        return result


def _with_stage(err: Exception, stage: str | None) -> Exception:
    """The same error, its message prefixed with the plan stage it happened in."""
    if stage and err.args:
        err.args = (f"in stage {stage}: {err.args[0]}", *err.args[1:])
    return err
