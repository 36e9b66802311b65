"""All rounds of one config into one run folder, in this process: build the cells (a fresh
simulated one per round, or the one real cell with an operator), their scenes and stages, run the
rounds with a progress bar, and add the recording's size to the summary."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from cell.config import CellConfig
from cell.errors import UserError
from robots.hal import CellHardware


def make_run_logger(config: CellConfig, path: Path, viewer: str | None = None) -> Any:
    """The run's Rerun log: the robot from its URDF placed by ``config.robot``, FK for the paths;
    ``viewer``: a viewer's address the recording streams to as well."""
    from cell.logging.blueprint import scene_eye
    from cell.logging.rerun_log import RerunLog
    from cell.planning.kinematics import base_pose_from_config

    urdf, joints, gripper_joint, fk = None, (), None, None
    try:
        from robots import description as D

        urdf, joints, gripper_joint = D.arm_2f85_urdf(config.robot.model), D.ARM_JOINTS, D.GRIPPER_DRIVE_JOINT
    except Exception:  # no robot model installed: the recording goes without the robot
        pass
    try:
        from cell.planning.kinematics import kinematics_from_config

        fk = kinematics_from_config(config).fk
    except Exception:
        pass
    w = config.world
    return RerunLog(
        path,
        config.supervisor.rerun,
        urdf=urdf,
        arm_joints=joints,
        gripper_joint=gripper_joint,
        fk=fk,
        viewer=viewer,
        recording_id=path.parent.name if viewer else None,  # scorers streamed to one viewer stay apart
        T_world_base=base_pose_from_config(config.robot),
        eye=scene_eye(w.work_area_center, w.work_area_size, w.table_top_z, tuple(config.robot.base_position[:2])),
    )


StopAfter = Callable[[dict[str, Any]], str | None]


def _rounds(
    config: CellConfig, hw: CellHardware, *, yes: bool, allow_hardware: bool
) -> tuple[Any, Callable[[], None], StopAfter | None]:
    """(parts_for, close, stop_after), with round 0's parts built: a fresh simulated cell per round
    (``SimRounds``, ``hw`` the first), or the hardware harness on ``hw`` with an operator (the
    virtual cell's stand-in behind virtual devices, else the terminal)."""
    from robots.sim.backend import SimCell

    if isinstance(hw, SimCell):
        from cell.experiment.sim.setup import SimRounds

        if config.scene.reset != "each_round":
            hw.close()
            raise UserError(f"scene.reset = {config.scene.reset!r} is for hardware runs; a simulated round resets")
        sim = SimRounds(config, first=hw)
        first = sim(0)
        return (lambda r: first if r == 0 else sim(r)), sim.close, None
    try:
        if not allow_hardware:
            raise UserError(
                f"backend {config.backend!r} drives a real cell: its rounds run one after another in this process "
                "(drop --workers / --executor)"
            )
        from cell.experiment.episode import same_parts
        from cell.experiment.hardware.operator import TerminalOperator
        from cell.experiment.hardware.setup import hardware_parts
        from cell.experiment.sim.virtual import VirtualOperator, virtual_cell_of

        virtual = virtual_cell_of(hw)
        operator = VirtualOperator(virtual, config) if virtual is not None else TerminalOperator(yes=yes)
        scene, stages, stop_after = hardware_parts(hw, config, operator)
    except BaseException:
        hw.close()
        raise
    return same_parts(hw, stages, scene), hw.close, stop_after


def run_one(
    config: CellConfig,
    out: Path,
    *,
    rerun: bool = True,
    progress: bool = True,
    hw: CellHardware | None = None,
    done: frozenset[int] = frozenset(),
    yes: bool = False,
    allow_hardware: bool = True,
    recording: str | None = None,
    first_round: int = 0,
    viewer: str | None = None,
    resume: bool = False,
    on_start: Callable[[], None] | None = None,
) -> dict[str, Any]:
    """All rounds of one config into run folder ``out``; returns the summary. ``hw``: a cell built
    already; ``done``: rounds already in the folder (a resumed hardware run); ``yes``: the operator
    is not asked (scripted hardware runs); ``recording``: the Rerun file's name in the folder (else
    run.rrd); ``first_round``: the run's index of the first round (a unit's one round);
    ``viewer``: a viewer's address that the recording streams to as well (``cell run --viewer``);
    ``resume``: append to the folder's run (``--resume``, also when no round of it finished);
    ``on_start``: called once the start checks passed and the folder is open (a resume's log row)."""
    from cell.experiment.runfolder import RunFolder
    from cell.logging.base import NullLog
    from cell.scoring.scorers import engine_description
    from robots.registry import make_cell

    # the first round's cell and stages (scorer weights, start checks) before the run folder: a
    # start that fails leaves no half-made folder behind
    if hw is None:
        from cell.experiment.hardware.checks import check_config_before_connecting

        check_config_before_connecting(config)
    cell = hw or make_cell(config)
    parts_for, close, stop_after = _rounds(config, cell, yes=yes, allow_hardware=allow_hardware)
    try:
        folder = RunFolder(out, config, resume=resume or bool(done))
    except BaseException:
        close()
        raise
    log = None
    try:
        _started(config, cell, folder.path)
        if on_start is not None:
            on_start()
        rrd = folder.path / recording if recording else folder.recording_path
        log = NullLog()
        if rerun and config.supervisor.rerun.enabled:  # no recording: no empty recordings/ either
            rrd.parent.mkdir(parents=True, exist_ok=True)
            log = make_run_logger(config, rrd, viewer)
        summary = _run(config, parts_for, folder, log, progress, done, stop_after, first_round)
        size = log.size_bytes()
        static = getattr(log, "static_bytes", 0)
        summary["rrd_bytes"] = size
        summary["rrd_bytes_static"] = static  # robot model, logged once
        summary["rrd_bytes_per_attempt"] = (size - static) / summary["attempts"] if summary.get("attempts") else None
        summary["run_folder"] = str(out)
        summary["scoring_engine"] = engine_description(config.scoring)
        folder.write_summary(summary)
        return summary
    finally:
        if log is not None:
            log.close()
        folder.close()
        close()


def _started(config: CellConfig, cell: CellHardware, folder: Path) -> None:
    """A hardware run keeps the camera calibration it picks with (``--resume`` checks it)."""
    from robots.sim.backend import SimCell

    if not isinstance(cell, SimCell):
        from cell.experiment.hardware.camera_record import record_camera

        record_camera(folder, config, cell.camera)


def _run(
    config: CellConfig,
    parts_for: Any,
    folder: Any,
    log: Any,
    progress: bool,
    done: frozenset[int],
    stop_after: StopAfter | None,
    first_round: int = 0,
) -> dict[str, Any]:
    from tqdm import tqdm

    from cell.experiment.episode import run_rounds

    name = config.scoring.scorer
    rounds = config.supervisor.rounds
    bar = tqdm(total=rounds, initial=len(done), desc=name, unit="round", disable=not progress, leave=False)
    tally = {"attempts": 0, "successes": 0}

    def on_attempt(rec: Any) -> None:
        tally["attempts"] += 1
        ok = rec.ground_truth_success if rec.ground_truth_success is not None else rec.verify_success
        tally["successes"] += bool(ok)
        bar.set_postfix(attempts=tally["attempts"], gsr=f"{tally['successes'] / tally['attempts']:.2f}")

    try:
        return run_rounds(
            config,
            parts_for,
            folder=folder,
            log=log,
            on_attempt=on_attempt,
            on_round=lambda row: bar.update(1),
            scorer_name=name,
            done=done,
            stop_after=stop_after,
            first_round=first_round,
        )
    finally:
        bar.close()
