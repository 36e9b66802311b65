"""Rounds of clutter removal: set a scene, run the FSM until DONE/FAULT, write the run folder and
the recording, recompute the summary from the rows after every round."""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from cell.config import CellConfig
from cell.experiment.failure_classes import FAILURE_KEY
from cell.experiment.metrics import summarize_run
from cell.experiment.runfolder import RunFolder
from cell.logging.base import EpisodeLog, NullLog
from cell.supervisor.context import Context
from cell.supervisor.runner import Behaviour, Runner, Transition, safe_stop
from cell.supervisor.states import State
from cell.types import AttemptRecord, SceneMesh
from robots.errors import HardwareError
from robots.hal import CellHardware
from robots.types import FloatArray


class GroundTruth(Protocol):
    """The simulator's view of an attempt (experiment labels only; VERIFY never sees it)."""

    def mark(self, ctx: Context) -> None:
        """An attempt begins (after PERCEIVE): remember the scene to compare against."""

    def object_body_ids(self) -> list[int]: ...

    def scene_state(self) -> dict[str, Any]:
        """What ``cell replay --resim`` needs to rebuild the scene as the attempt began."""

    def label_held(self, ctx: Context) -> tuple[bool, str | None]:
        """After VERIFY: is an object lifted clear of the table and the work area, and which."""

    def attempt_target(self, ctx: Context) -> str | None:
        """Name of the object the attempt went for: nearest the chosen grasp when PLAN passed it
        (attributes failures to objects)."""

    def observe(self, ctx: Context, transition: Transition) -> None:
        """Every transition, after ``mark``/``label_held``: the stage the attempt is in."""

    def failure(self, ctx: Context, record: AttemptRecord, delivered: bool) -> dict[str, Any] | None:
        """Why the attempt failed (docs/failures.md: the class and its evidence), or None."""

    def after_attempt(self, ctx: Context) -> Tidied:
        """Tidy the scene between attempts: remove objects in the bin or off the table, and say which."""

    def objects_in_area(self) -> int: ...

    # what the recording shows of the simulated scene (under sim/)
    def scene_meshes(self) -> list[SceneMesh]:
        """The objects in the scene now, each mesh in its body frame (named as in ``object_poses``)."""

    def object_poses(self) -> dict[str, FloatArray]:
        """Each object's body pose in the world now."""

    def fixtures(self) -> tuple[list[SceneMesh], list[FloatArray]]:
        """The fixed bodies (bin, table) and their poses."""


@dataclass(frozen=True)
class Tidied:
    """Objects taken out of the scene after an attempt: the ones the robot delivered to the bin
    (what the declutter rate counts) and the ones that left the table otherwise (pushed off)."""

    in_bin: tuple[str, ...] = ()
    off_table: tuple[str, ...] = ()


SKIPPED = "SKIPPED"  # end_state of a round whose scene could not be built
RELEASED = "released_over_bin"  # without a ground truth: the robot let go of a held object over the bin


class RoundSkipped(Exception):
    """A scene provider could not build this round's scene (e.g. the objects drawn do not fit the
    work area): the round is recorded as skipped, with the reason, and the run goes on."""


class SceneProvider(Protocol):
    oracle: GroundTruth | None

    def reset(self, seed: int) -> int:
        """Build the scene of one round; return the number of objects placed (raise
        ``RoundSkipped`` when this seed's scene cannot be built)."""


@dataclass
class FixedScene:
    """A scene provider for dry runs and tests: a fixed object count, no ground truth."""

    objects: int = 0
    oracle: GroundTruth | None = None

    def reset(self, seed: int) -> int:
        return self.objects


class EpisodeObserver:
    """Writes every transition and attempt to the run folder and the log; where the experiment has
    a ground truth (the simulator), labels each attempt with it. The supervisor never sees the
    oracle: it is consulted here, after the supervisor's own decisions."""

    def __init__(
        self,
        folder: RunFolder | None,
        on_attempt: Callable[[AttemptRecord], None] | None = None,
        oracle: GroundTruth | None = None,
    ) -> None:
        self.folder = folder
        self.callback = on_attempt
        self.oracle = oracle

    def on_transition(self, ctx: Context, transition: Transition) -> None:
        if self.folder is not None:
            self.folder.append_transition(transition.as_dict())
        ctx.log.transition(ctx, transition)
        rec, oracle = ctx.record, self.oracle
        if oracle is None:
            return
        ctx.log.sim_poses(ctx, oracle.object_poses())  # the simulated scene at every state change
        if transition.source == State.PERCEIVE.value:
            oracle.mark(ctx)
            if rec is not None:
                rec.extra["scene_start"] = oracle.scene_state()
        if transition.source == State.VERIFY.value and rec is not None:
            held, name = oracle.label_held(ctx)
            rec.ground_truth_success = bool(held)
            if name:
                rec.extra["object"] = name
            ctx.log.sim_label(ctx, rec.attempt_index, bool(held), name, rec.verify_outcome)
        oracle.observe(ctx, transition)

    def on_attempt(self, ctx: Context, record: AttemptRecord) -> None:
        oracle = self.oracle
        if oracle is None and ctx.released_over_bin:
            # the robot's own account: it let go of a held object over the bin, in DROP (whatever
            # the move home did after) or in RECOVER's carry; DROP's outcome alone missed both
            record.extra[RELEASED] = True
        if oracle is not None:
            if "object" not in record.extra and ctx.chosen is not None:
                record.extra["object"] = oracle.attempt_target(ctx)
            if record.ground_truth_success is None:
                record.ground_truth_success = False  # the grasp never got as far as VERIFY
                ctx.log.sim_label(ctx, record.attempt_index, False, record.extra.get("object"), record.verify_outcome)
            tidied = oracle.after_attempt(ctx)
            failure = oracle.failure(ctx, record, record.extra.get("object") in tidied.in_bin)
            if failure is not None:
                record.extra[FAILURE_KEY] = failure
            if tidied.in_bin:
                record.extra["delivered_to_bin"] = list(tidied.in_bin)
            if tidied.off_table:
                record.extra["fell_off_table"] = list(tidied.off_table)
            ctx.log.sim_removed(ctx, tidied.in_bin + tidied.off_table)
        if self.folder is not None and ctx.execution is not None and ctx.execution.trajectories:
            name = self.folder.save_execution(record.round_index, record.attempt_index, ctx.execution)
            record.extra["execution_file"] = name  # before the recording logs the row, so both carry it
        ctx.log.attempt(ctx, record)
        if self.folder is not None:
            self.folder.append_attempt(record)
        if self.callback is not None:
            self.callback(record)


@dataclass
class RoundParts:
    """What one round runs on: the devices, the stages bound to them, the scene provider."""

    hw: CellHardware
    stages: Any
    scene: SceneProvider


PartsFor = Callable[[int], RoundParts]  # round index -> the parts that round runs on


def same_parts(hw: CellHardware, stages: Any, scene: SceneProvider) -> PartsFor:
    """Every round on the same devices (a real cell; tests). The caller closes them."""
    parts = RoundParts(hw, stages, scene)
    return lambda r: parts


def run_rounds(
    config: CellConfig,
    parts_for: PartsFor,
    *,
    folder: RunFolder | None,
    log: EpisodeLog | None = None,
    behaviours: Mapping[State, Behaviour] | None = None,
    rounds: int | None = None,
    seed: int | None = None,
    on_attempt: Callable[[AttemptRecord], None] | None = None,
    on_round: Callable[[dict[str, Any]], None] | None = None,
    scorer_name: str | None = None,
    done: frozenset[int] = frozenset(),
    stop_after: Callable[[dict[str, Any]], str | None] | None = None,
    first_round: int = 0,
) -> dict[str, Any]:
    """Run ``rounds`` rounds (scene seeds ``seed``, ``seed + 1``, ...), round r on ``parts_for(r)``,
    and return the summary. ``done``: rounds already in the run folder (a resumed hardware run),
    not run again. ``stop_after(row)``: a reason to end the run after this round (a hardware run
    stops at a FAULT), kept in the summary as ``stopped``. ``first_round``: the index the first of
    these rounds has in its run (a unit running round r of a run labels its rows and recording r;
    seeds and ``parts_for`` take the local index)."""
    if behaviours is None:
        from cell.supervisor.runner import default_behaviours

        behaviours = default_behaviours()
    log = log or NullLog()
    observer = EpisodeObserver(folder, on_attempt)
    runner = Runner(behaviours, observers=[observer])
    n_rounds = rounds if rounds is not None else config.supervisor.rounds
    base_seed = config.scene.seed if seed is None else seed
    scorer = scorer_name or config.scoring.scorer
    summary: dict[str, Any] = {}
    try:
        for k in range(n_rounds):
            r = first_round + k
            if r in done:
                continue
            parts = parts_for(k)
            observer.oracle = parts.scene.oracle
            row = _one_round(config, parts, runner, r, base_seed + k, scorer, log)
            summary = _record_round(row, folder, on_round, summary)
            why = stop_after(row) if stop_after is not None else None
            if why:
                summary["stopped"] = why
                if folder is not None:
                    folder.write_summary(summary)
                break
    finally:
        log.flush()
    if not summary and folder is not None:  # no round ran (a resume of a run whose rounds are all done)
        summary = _folder_summary(folder, scorer)
    return summary


def _one_round(
    config: CellConfig, parts: RoundParts, runner: Runner, r: int, scene_seed: int, scorer: str, log: EpisodeLog
) -> dict[str, Any]:
    """Set round r's scene and run the machine to DONE/FAULT; its rounds.csv row."""
    hw, scene = parts.hw, parts.scene
    ctx = Context(
        hw=hw,
        config=config,
        stages=parts.stages,
        rng=np.random.default_rng(scene_seed),
        round_index=r,
        scene_seed=scene_seed,
        log=log,
    )
    try:
        placed = scene.reset(scene_seed)
    except RoundSkipped as exc:
        return _skipped_row(r, scene_seed, scorer, str(exc))
    except HardwareError as exc:  # the move home / gripper before the round: outside the machine, same stop
        why = safe_stop(ctx, f"fault: before the round: {type(exc).__name__}: {exc}")
        row = {**_skipped_row(r, scene_seed, scorer, why), "end_state": State.FAULT.value, "end_reason": why}
        log.round_end(ctx, row)
        return row
    if scene.oracle is not None:
        _log_scene(log, ctx, scene.oracle)
    t_clock, t_wall = hw.clock.now(), time.perf_counter()
    result = runner.run_round(ctx)
    left = scene.oracle.objects_in_area() if scene.oracle is not None else None
    successes = sum(
        bool(a.ground_truth_success if a.ground_truth_success is not None else a.verify_success)
        for a in result.attempts
    )
    # Removed = delivered to the bin. Not the success count: a grasp that held but that
    # VERIFY judged missed drops its object back on the pile, to be picked again.
    delivered = {n for a in result.attempts for n in a.extra.get("delivered_to_bin", ())}
    if scene.oracle is None:  # no ground truth: what the robot released over the bin
        delivered = {f"attempt {a.attempt_index}" for a in result.attempts if a.extra.get(RELEASED)}
    row = {
        "round_index": r,
        "scene_seed": scene_seed,
        "scorer": scorer,
        "objects_placed": placed,
        "objects_removed": len(delivered),
        "objects_left": left,
        "attempts": len(result.attempts),
        "successes": successes,
        "verify_successes": sum(bool(a.verify_success) for a in result.attempts),
        "end_state": result.end_state.value,
        "end_reason": result.end_reason,
        "sim_s": round(hw.clock.now() - t_clock, 6),
        "wall_s": round(time.perf_counter() - t_wall, 6),
    }
    log.round_end(ctx, row)
    return row


def _log_scene(log: EpisodeLog, ctx: Context, oracle: GroundTruth) -> None:
    """The simulator's scene into the recording: its fixtures (static: the same every round) and
    the round's objects."""
    log.sim_fixtures(*oracle.fixtures())
    log.sim_objects(ctx, oracle.scene_meshes())
    log.sim_poses(ctx, oracle.object_poses())


def _skipped_row(r: int, scene_seed: int, scorer: str, reason: str) -> dict[str, Any]:
    """A round without a scene: no objects, no attempts, so it adds nothing to GSR or DR;
    summary.json counts it under ``rounds_skipped``."""
    return {
        "round_index": r,
        "scene_seed": scene_seed,
        "scorer": scorer,
        "objects_placed": 0,
        "objects_removed": 0,
        "objects_left": 0,
        "attempts": 0,
        "successes": 0,
        "verify_successes": 0,
        "end_state": SKIPPED,
        "end_reason": f"scene not built: {reason}",
        "sim_s": 0.0,
        "wall_s": 0.0,
    }


def _record_round(
    row: dict[str, Any],
    folder: RunFolder | None,
    on_round: Callable[[dict[str, Any]], None] | None,
    summary: dict[str, Any],
) -> dict[str, Any]:
    if folder is not None:
        folder.append_round(row)
        summary = _folder_summary(folder, row["scorer"])
        folder.write_summary(summary)
    if on_round is not None:
        on_round(row)
    return summary


def _folder_summary(folder: RunFolder, scorer: str) -> dict[str, Any]:
    """The summary of the folder's rows: every round in it, this process's or an earlier one's."""
    summary = summarize_run(folder.path)
    summary["scorer"] = scorer
    return summary
