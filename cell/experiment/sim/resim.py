"""`cell replay RUN_DIR --attempt K --resim`: rebuild the scene of attempt K in a fresh simulator
(object poses, arm and gripper as recorded when the attempt began), re-execute the recorded grasp
stages, and say whether the outcome (robot-side verify and ground-truth label) reproduces.
With ``--rerun OUT.rrd`` the re-simulation is recorded: the robot, the objects' meshes and their
poses at every physics step, the bin, and the label (under ``sim/``)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cell.errors import UserError
from robots.types import JointTrajectory


@dataclass
class ResimResult:
    round_index: int
    attempt_index: int
    recorded_label: bool | None
    recorded_verify: str | None
    label: bool
    verify: str
    stopped: str | None = None

    @property
    def reproduced(self) -> bool:
        return self.label == bool(self.recorded_label) and self.verify == self.recorded_verify

    def __str__(self) -> str:
        def yn(v: bool | None) -> str:
            return "-" if v is None else ("yes" if v else "no")

        lines = [
            f"attempt {self.attempt_index} of round {self.round_index}",
            f"  recorded:      verify {self.recorded_verify}, ground-truth success {yn(self.recorded_label)}",
            f"  re-simulated:  verify {self.verify}, ground-truth success {yn(self.label)}"
            + (f" (stopped: {self.stopped})" if self.stopped else ""),
            f"  outcome reproduces: {'yes' if self.reproduced else 'NO'}",
        ]
        return "\n".join(lines)


def _find_attempt(run_dir: Path, round_index: int, attempt: int) -> dict[str, Any]:
    from cell.experiment.runfolder import ATTEMPTS, read_jsonl

    rows, _ = read_jsonl(run_dir / ATTEMPTS)
    for r in rows:
        if r["round_index"] == round_index and r["attempt_index"] == attempt:
            return r
    have = ", ".join(f"{r['round_index']}/{r['attempt_index']}" for r in rows) or "none"
    raise UserError(f"{run_dir}: no attempt {attempt} in round {round_index} (round/attempt present: {have})")


def _load_execution(path: Path) -> tuple[list[str], dict[str, JointTrajectory]]:
    with np.load(path) as z:
        seq = [str(s) for s in z["sequence"]]
        trajs = {}
        for name in seq:
            if f"{name}.times" in z:
                trajs[name] = JointTrajectory(z[f"{name}.times"], z[f"{name}.positions"], z[f"{name}.velocities"])
    return seq, trajs


def _record_steps(config: Any, cell: Any, oracle: Any, path: Path, round_index: int, attempt: int) -> Any:
    """A recording of the re-simulation: the scene now, then robot and object poses per step."""
    from cell.experiment.inprocess import make_run_logger

    log = make_run_logger(config, path)
    log.stamp(cell.clock.now(), attempt, round_index)
    log.sim_fixtures(*oracle.fixtures())
    log.sim_objects(None, oracle.scene_meshes())

    def step() -> None:
        log.stamp(cell.clock.now(), attempt, round_index)
        log.sim_poses(None, oracle.object_poses())
        log.joint_state(None, cell.arm.joint_positions(), cell.gripper.width())

    step()
    cell.world.add_step_hook(step)
    return log


def _run_sequence(
    cell: Any, config: Any, seq: list[str], trajs: dict[str, JointTrajectory], opening: float | None = None
) -> tuple[Any, bool]:
    """Run the recorded stages as the attempt ran them: the approach guarded as the run's config
    guarded it (it stops at the same contact), then either the back-off along it or the close there
    and the re-planned lift, each joined to where the arm stopped by the run's short bridge.
    Returns the close's result (None when the gripper did not close) and whether it backed off."""
    from cell.execution.approach import back_off
    from cell.execution.run_plan import _approach_direction, _bridge
    from robots.types import ContactGuard

    arm, pcfg = cell.arm, config.planning
    guarded = pcfg.approach_guard_force > 0 and arm.specs.feels_contact
    close, contact, ran = None, None, set()
    for name in seq:
        if name == "back_off":
            if contact is None:  # the recorded approach stopped at a contact, this one did not
                return close, False
            back_off(arm, trajs["approach"], contact, pcfg.back_off_speed_scale)
            return close, True  # the attempt ended there (the stage named after it is the one that failed)
        if name in ran:
            break  # a failed stage is named again at the end of the record
        ran.add(name)
        if name in trajs:
            traj = trajs[name]
            bridge = _bridge(arm, traj, 0.005)
            if bridge is not None:
                arm.execute(bridge)
            if name == "approach" and guarded:
                guard = ContactGuard(
                    pcfg.approach_guard_force, tuple(_approach_direction(arm, traj)), pcfg.approach_guard_max_force
                )
                contact = arm.execute_guarded(traj, guard).contact
            else:
                arm.execute(traj)
        elif name == "close":
            close = cell.gripper.close()
        else:  # the jaws opened for the approach as far as the run's plan said, fully at the release
            cell.gripper.open(opening if name == "open" else None)
    return close, False


def _collision_as_run(config_file: Path) -> list[str]:
    """A run folder from before ``sim.object_collision`` existed ran with the URDFs' own shapes: say so,
    or it would be re-simulated with today's default (V-HACD for YCB models)."""
    import tomllib

    with config_file.open("rb") as f:
        sim = tomllib.load(f).get("sim", {})
    return [] if "object_collision" in sim else ['sim.object_collision="urdf"']


def resimulate(target: Path, round_index: int, attempt: int, rerun: Path | None = None) -> ResimResult:
    from cell.config import load_config
    from cell.execution.verify import verify_hold
    from cell.experiment.runfolder import CONFIG
    from cell.experiment.sim.oracle import SimGroundTruth
    from robots.errors import HardwareError
    from robots.sim.backend import make_backend
    from robots.sim.objects import ObjectSpec

    run_dir = Path(target)
    if not run_dir.is_dir():
        raise UserError(f"--resim needs a run folder, got {run_dir}")
    row = _find_attempt(run_dir, round_index, attempt)
    if row.get("extra", {}).get("planner") == "floating":
        raise UserError("--resim replays arm trajectories; this attempt was made with the floating hand")
    scene = row.get("extra", {}).get("scene_start")
    exe = row.get("extra", {}).get("execution_file")
    if scene is None or exe is None:
        if scene is None:
            missing = "simulated scene (a hardware run has none)" if exe else "scene or execution"
        else:
            missing = "execution"
        raise UserError(f"attempt {attempt} of round {round_index} has no recorded {missing} to re-simulate")
    seq, trajs = _load_execution(run_dir / exe)
    config = load_config(run_dir / CONFIG, ["sim.gui=false", *_collision_as_run(run_dir / CONFIG)])
    cell = make_backend(config)
    try:
        world = cell.world
        for o in scene["objects"]:
            spec = ObjectSpec(
                name=o["name"].split("#")[0],
                library=o["library"],
                urdf=Path(o["urdf"]),
                collision_mesh=None,
                visual_mesh=None,
                scale=o["scale"],
                mass=o["mass"],
                friction=o["friction"],
            )
            world.add_object(spec, o["position"], o["quaternion_xyzw"])
        cell.arm.move_to(np.asarray(scene["q"], dtype=float))
        cell.gripper.open()
        oracle = SimGroundTruth(cell, config, probe=False)
        oracle.mark()
        log = None if rerun is None else _record_steps(config, cell, oracle, Path(rerun), round_index, attempt)
        cell.arm.allow_contact(oracle.object_body_ids())
        close = None
        stopped, backed_off = None, False
        try:
            close, backed_off = _run_sequence(cell, config, seq, trajs, (row.get("grasp") or {}).get("opening"))
        except HardwareError as exc:
            stopped = f"{type(exc).__name__}: {exc}"
        v = None if stopped or backed_off else verify_hold(cell.gripper, cell.clock, close, config.planning)
        label, name = oracle.label_held(None)  # type: ignore[arg-type]
        if log is not None:
            log.sim_label(
                None, attempt, bool(label), name, None if v is None else ("holding" if v.holding else "missed")
            )
            log.close()
    finally:
        cell.close()
    # the same words as the run's record: a stop during the grasp stages is "fault in GRASP"
    if backed_off:
        outcome = "contact"  # GRASP's outcome for a guarded approach that backed off
    else:
        outcome = "fault in GRASP" if stopped or v is None else ("holding" if v.holding else "missed")
    return ResimResult(
        round_index, attempt, row.get("ground_truth_success"), row.get("verify_outcome"), bool(label), outcome, stopped
    )
