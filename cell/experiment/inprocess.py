"""All rounds of one config into one run folder, in this process: build the cell, its scene and
stages, run the rounds with a progress bar, and add the recording's size to the summary."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from cell.config import CellConfig
from cell.errors import UserError


def make_run_logger(config: CellConfig, path: Path, hw: Any, viewer: str | None = None) -> Any:
    """The run's Rerun log: the robot from its URDF placed by ``config.robot``, FK for the paths."""
    from cell.logging.rerun_log import RerunLog
    from cell.planning.kinematics import base_pose_from_config

    urdf, joints, gripper_joint, fk = None, (), None, None
    try:
        from robots import description as D

        urdf, joints, gripper_joint = D.ur5_2f85_urdf(), D.ARM_JOINTS, D.GRIPPER_DRIVE_JOINT
    except Exception:  # no robot model installed: the recording goes without the robot
        pass
    try:
        from cell.planning.kinematics import kinematics_from_config

        fk = kinematics_from_config(config).fk
    except Exception:
        pass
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
    )


def run_one(
    config: CellConfig,
    out: Path,
    *,
    rerun: bool = True,
    progress: bool = True,
    first_round: int = 0,
    viewer: str | None = None,
) -> dict[str, Any]:
    """All rounds of one config into run folder ``out``; returns the summary. ``first_round``: the
    run's index of the first round (a worker's one round); ``viewer``: a viewer's address that the
    recording streams to as well (``cell run --viewer``)."""
    from tqdm import tqdm

    from cell.experiment.episode import run_rounds
    from cell.experiment.runfolder import RunFolder
    from cell.logging.base import NullLog
    from robots.registry import make_cell
    from robots.sim.backend import SimCell

    folder = RunFolder(out, config)
    hw = make_cell(config)
    log = None
    try:
        if not isinstance(hw, SimCell):
            raise UserError(
                f"backend {config.backend!r} drives a real cell: simulated scenes and their ground truth need the "
                "simulator. A real cell needs an operator who sets each round's scene and VERIFY's labels instead "
                "(hardware runs; see docs/hardware.md)"
            )
        from cell.experiment.sim.setup import sim_parts

        hw, scene, stages = sim_parts(hw, config)
        log = (
            make_run_logger(config, folder.recording_path, hw, viewer)
            if rerun and config.supervisor.rerun.enabled
            else NullLog()
        )
        rounds = config.supervisor.rounds
        bar = tqdm(total=rounds, desc=f"{config.scoring.scorer}", unit="round", disable=not progress, leave=False)
        tally = {"attempts": 0, "successes": 0}

        def on_attempt(rec: Any) -> None:
            tally["attempts"] += 1
            tally["successes"] += bool(rec.ground_truth_success)
            bar.set_postfix(attempts=tally["attempts"], gsr=f"{tally['successes'] / tally['attempts']:.2f}")

        summary = run_rounds(
            config,
            hw,
            stages,
            scene,
            folder=folder,
            log=log,
            on_attempt=on_attempt,
            on_round=lambda row: bar.update(1),
            scorer_name=config.scoring.scorer,
            first_round=first_round,
        )
        bar.close()
        size = log.size_bytes()
        static = getattr(log, "static_bytes", 0)
        summary["rrd_bytes"] = size
        summary["rrd_bytes_static"] = static  # robot model, logged once
        summary["rrd_bytes_per_attempt"] = (size - static) / summary["attempts"] if summary.get("attempts") else None
        summary["run_folder"] = str(out)
        folder.write_summary(summary)
        return summary
    finally:
        if log is not None:
            log.close()
        folder.close()
        hw.close()
