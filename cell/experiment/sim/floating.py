"""``--hand floating``: grasps executed by the floating hand (``robots.sim.floating``) instead of
the arm, as in the VGN/GIGA simulation protocol: teleported to the pre-grasp pose, a straight
approach, close, lift, carried over the bin. Perception, sampling, scoring, verify, labels and
metrics are those of the arm runs."""

from __future__ import annotations

from typing import Any

import numpy as np

from cell.config import CellConfig
from cell.execution.held import PutAway
from cell.supervisor.records import GraspExecution, PlanResult
from cell.supervisor.stages import RealStages
from cell.types import Grasp
from robots.sim.floating import FloatingHand
from robots.types import ExecutionResult


class FloatingStages(RealStages):
    """RealStages' perception, sampling and scoring; motion by the floating hand."""

    def __init__(self, config: CellConfig, hw: Any, hand: FloatingHand, scorer: Any = None) -> None:
        super().__init__(config, hw, scorer)
        self.hand_body = hand
        self.approach = float(config.planning.approach_offset)
        self.lift = float(config.planning.lift_height)

    def plan(self, grasp: Grasp, ctx: Any) -> PlanResult:
        from cell.planning.grasp_motion import grasp_tcp_pose

        T_tcp = grasp_tcp_pose(grasp, self.hand)
        if T_tcp[2, 0] > 0.0:
            return PlanResult(False, reason="approach from below the table plane")
        T_pre = T_tcp.copy()
        T_pre[:3, 3] -= T_tcp[:3, 0] * self.approach
        if ctx.record is not None:
            ctx.record.extra["planner"] = "floating"
        return PlanResult(True, plan={"pre": T_pre, "grasp": T_tcp})

    def execute(self, plan: Any, ctx: Any) -> GraspExecution:
        h, g = self.hand_body, self.hw.gripper
        h.teleport_tcp(plan["pre"])
        g.open()
        err = h.move_tcp(plan["grasp"])
        closed = g.close()
        up = h.tcp_pose()
        up[:3, 3] += (0.0, 0.0, self.lift)
        h.move_tcp(up)
        ctx.record.extra["approach_error_m"] = round(err, 4) if ctx.record is not None else None
        return GraspExecution(True, gripper=closed, sequence=["open", "approach", "close", "lift"])

    def move_to_drop(self, ctx: Any) -> ExecutionResult:
        w = ctx.config.world
        T = self.hand_body.tcp_pose()
        T[:3, 3] = (w.bin_center[0], w.bin_center[1], max(T[2, 3], w.bin_center[2] + w.bin_size[2] + 0.2))
        self.hand_body.move_tcp(T, speed=0.3)
        return ExecutionResult(True, 0.0, np.zeros(6), 0.0)

    def release_and_home(self, ctx: Any) -> ExecutionResult:
        self.hw.gripper.open()
        ctx.jaws_opened = ctx.released_over_bin = True
        self.hand_body.step(round(0.5 / self.hand_body.time_step))
        return self._park()

    def put_away_held(self, ctx: Any) -> PutAway:
        """The floating hand carries what it holds to the bin and lets go there."""
        self.move_to_drop(ctx)
        self.hw.gripper.open()
        return PutAway(ExecutionResult(True, 0.0, np.zeros(6), 0.0), "carried to the bin", in_bin=True)

    def retreat_home(self, ctx: Any) -> ExecutionResult:
        self.hw.gripper.open()
        up = self.hand_body.tcp_pose()
        up[:3, 3] += (0.0, 0.0, 0.1)
        self.hand_body.move_tcp(up)
        return self._park()

    def _park(self) -> ExecutionResult:
        self.hand_body.park()
        return ExecutionResult(True, 0.0, np.zeros(6), 0.0)
