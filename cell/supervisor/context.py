"""What the behaviours share during a round: the hardware, the config, the stages, the blackboard
of the current perceive -> grasp cycle, and the counters behind the termination guards.

Only what a real robot knows is here: the HAL devices and what the stages computed from them. The
simulator's truth lives in the experiment layer (``cell.experiment``), never on the context."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from cell.logging.base import EpisodeLog, NullLog
from cell.types import AttemptRecord, Grasp, PointCloud
from robots.types import CameraFrame, ExecutionResult

if TYPE_CHECKING:
    from cell.config import CellConfig
    from cell.execution.held import PutAway
    from cell.perception.pipeline import PerceptionResult
    from cell.supervisor.records import GraspExecution, PlanResult
    from cell.supervisor.states import State
    from robots.hal import CellHardware

# Stages whose sum is the decision latency (perceive + sample + score + plan).
DECISION_STAGES = ("perceive", "sample", "score", "plan")


class Stages(Protocol):
    """What the behaviours ask of the algorithms and of motion; tests give fakes of it."""

    def perceive(self, frame: CameraFrame) -> PerceptionResult: ...

    def sample(self, perception: PerceptionResult, rng: np.random.Generator) -> list[Grasp]: ...

    def score(self, grasps: list[Grasp], cloud: PointCloud | None) -> np.ndarray: ...

    def plan(self, grasp: Grasp, ctx: Context) -> PlanResult: ...

    def execute(self, plan: Any, ctx: Context) -> GraspExecution: ...

    def verify(self, ctx: Context) -> dict[str, Any]: ...

    def move_to_drop(self, ctx: Context) -> ExecutionResult: ...

    def release_and_home(self, ctx: Context) -> ExecutionResult: ...

    def put_away_held(self, ctx: Context) -> PutAway: ...

    def retreat_home(self, ctx: Context) -> ExecutionResult: ...


@dataclass
class Context:
    hw: CellHardware
    config: CellConfig
    stages: Stages
    rng: np.random.Generator
    round_index: int = 0
    scene_seed: int = 0
    log: EpisodeLog = field(default_factory=NullLog)

    # set by the runner
    state: State | None = None
    reason: str = ""  # a behaviour writes why it returned its outcome
    deadline: float | None = None  # clock time the current state must finish by
    state_started: float | None = None  # clock time the current state began (every motion before it had ended)
    record: AttemptRecord | None = None

    # counters (per round)
    attempts: int = 0
    successes: int = 0
    consecutive_failures: int = 0
    perceive_failures: int = 0
    recover_count: int = 0
    unlock_count: int = 0  # protective stops unlocked this round
    failed_grasps: list[np.ndarray] = field(default_factory=list)  # 4x4 poses of this round's failed grasps

    # blackboard of the current cycle
    grasp_started: bool = False  # GRASP was entered: the cycle is an attempt
    frame: CameraFrame | None = None
    perception: PerceptionResult | None = None
    candidates: list[Grasp] = field(default_factory=list)
    scores: np.ndarray | None = None
    order: list[int] = field(default_factory=list)  # candidate indices best first
    cursor: int = 0  # next position in ``order`` PLAN tries
    chosen: Grasp | None = None
    chosen_index: int | None = None
    plan: Any = None
    plan_rejections: list[str] = field(default_factory=list)
    execution: GraspExecution | None = None
    jaws_opened: bool = False  # the jaws opened since this cycle's close (the release, a recovery)
    released_over_bin: bool = False  # the robot let go of what it held over the bin (DROP's release, RECOVER's carry)
    verify: dict[str, Any] = field(default_factory=dict)
    _stage_clock: dict[str, float] = field(default_factory=dict)
    _stage_wall: dict[str, float] = field(default_factory=dict)
    _cycle_t0: tuple[float, float] = (0.0, 0.0)

    def time_left(self) -> float:
        """Clock seconds the current state has left (inf outside a state)."""
        if self.deadline is None:
            return float("inf")
        return self.deadline - self.hw.clock.now()

    def reset_round_counters(self) -> None:
        self.attempts = self.successes = self.consecutive_failures = 0
        self.perceive_failures = self.recover_count = self.unlock_count = 0
        self.failed_grasps = []

    def begin_cycle(self) -> None:
        self.grasp_started = False
        self.frame = self.perception = self.scores = self.chosen = self.chosen_index = None
        self.plan = self.execution = None
        self.jaws_opened = self.released_over_bin = False
        self.candidates, self.order, self.plan_rejections = [], [], []
        self.cursor = 0
        self.verify = {}
        self._stage_clock, self._stage_wall = {}, {}
        self._cycle_t0 = (self.hw.clock.now(), time.perf_counter())
        self.record = AttemptRecord(
            round_index=self.round_index, attempt_index=self.attempts + 1, scene_seed=self.scene_seed
        )
        self.record.extra["clock_start"] = self._cycle_t0[0]

    def add_stage_time(self, state: State, clock_s: float, wall_s: float) -> None:
        key = state.value.lower()
        self._stage_clock[key] = self._stage_clock.get(key, 0.0) + clock_s
        self._stage_wall[key] = self._stage_wall.get(key, 0.0) + wall_s

    def cycle_timings(self) -> dict[str, float]:
        """Clock ("sim") and wall seconds per stage and for the whole attempt."""
        out: dict[str, float] = {}
        for k, v in self._stage_wall.items():
            out[f"{k}_wall_s"] = round(v, 6)
        for k, v in self._stage_clock.items():
            out[f"{k}_sim_s"] = round(v, 6)
        out["decision_wall_s"] = round(sum(self._stage_wall.get(k, 0.0) for k in DECISION_STAGES), 6)
        out["attempt_sim_s"] = round(self.hw.clock.now() - self._cycle_t0[0], 6)
        out["attempt_wall_s"] = round(time.perf_counter() - self._cycle_t0[1], 6)
        return out
