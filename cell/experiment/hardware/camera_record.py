"""The camera calibration a hardware run used, kept in its run folder (``camera.json``): the pose
the camera driver read (T_world_camera) and, when it came from ``hardware.realsense.extrinsics_file``,
that file's absolute path and SHA-256. ``cell run --resume`` refuses a calibration file that has
changed since: the rounds before the cut were picked with the recorded pose, and a review's resume
read another cell's file (5 cm off; every grasp missed, every start check passed)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from cell.config import CellConfig
from cell.experiment.rows import RunFolderError, file_sha256
from robots.fileio import write_text_atomic

CAMERA = "camera.json"
FIELD = "hardware.realsense.extrinsics_file"


def calibration_file(config: CellConfig) -> Path | None:
    """The extrinsics file the camera driver reads, if the config names one."""
    rs = config.hardware.realsense
    if config.hardware.camera != "realsense" or rs.extrinsics_file is None:
        return None
    return Path(rs.extrinsics_file)


def record_camera(folder: Path, config: CellConfig, camera: object) -> None:
    """Write ``camera.json`` (atomically) unless the folder has one: a resume keeps the first run's
    record, which it was checked against before it started."""
    if (folder / CAMERA).exists():
        return
    record: dict[str, Any] = {}
    T = getattr(camera, "T_world_camera", None)  # the pose the driver uses (a RealSenseCamera's)
    if T is not None:
        record["T_world_camera"] = [[float(v) for v in row] for row in T]
    path = calibration_file(config)
    if path is not None:
        record.update(extrinsics_file=str(path), sha256=file_sha256(path, FIELD))
    if record:
        write_text_atomic(folder / CAMERA, json.dumps(record, indent=2, sort_keys=True) + "\n")


def check_camera(folder: Path, config: CellConfig) -> None:
    """Refuse to resume ``folder`` with a calibration file other than the one its rounds used."""
    recorded = _read_record(folder)
    if not recorded.get("sha256"):
        return
    was = f"{folder / CAMERA} recorded {recorded.get('extrinsics_file')} with SHA-256 {recorded['sha256']}"
    how = (
        "the rounds so far were picked with the recorded pose: put that file back to finish this run, or "
        "start a new run (cell run --config ... --out NEW_FOLDER) to use the new calibration"
    )
    path = calibration_file(config)
    if path is None or not path.is_file():
        raise RunFolderError(f"--resume {folder}: {FIELD} {path} does not exist; {was}; {how}")
    now = file_sha256(path, FIELD)
    if now != recorded["sha256"]:
        raise RunFolderError(
            f"--resume {folder}: the camera calibration changed since the run started: {FIELD} {path} "
            f"has SHA-256 {now}, but {was}; {how}"
        )


def _read_record(folder: Path) -> dict[str, Any]:
    p = folder / CAMERA
    if not p.exists():
        return {}
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RunFolderError(f"{p} cannot be read: {exc}") from None
    if not isinstance(data, dict) or not isinstance(data.get("sha256", ""), str):
        raise RunFolderError(f"{p}: expected an object with a string sha256, got {str(data)[:120]}")
    return data
