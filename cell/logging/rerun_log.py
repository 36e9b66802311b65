"""The one Rerun writer: a recording (.rrd) per run (``RerunLog``), and a detection's recording
(``write_detection``, for ``cell detect --rerun``), with the same entities, gripper drawing and colours.

Timelines: ``sim_time`` (the backend's clock) and ``attempt`` (grasp attempt number in the run).
Entities:
    robot/...                 the robot from its URDF (static), posed by ``robot/joint_transforms``
    camera/rgb, camera/depth  camera frames, downsampled by ``image_stride``
    perception/cloud          the perceived object cloud, once per PERCEIVE, at most max_cloud_points
    grasps/candidates         every candidate as an approach arrow coloured by score (red 0 -> green 1)
    grasps/chosen             the chosen grasp as a gripper outline
    motion/planned, motion/executed   TCP paths (when a forward-kinematics function is given)
    fsm/state, fsm/transitions        text logs
    attempts/row              each finished attempt as a JSON text document (read by ``cell replay``)
    metrics/...               outcomes and running metrics as scalars
A detection's recording has perception/cloud, perception/scene (the work area with the table) and
grasps/candidates, every candidate drawn as a gripper outline coloured by score.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from cell.config.supervisor import RerunLogConfig
from cell.grasping.hand import ROBOTIQ_2F85, HandGeometry
from cell.logging.base import EpisodeLog
from cell.types import jsonable
from robots.fileio import atomic_path

ATTEMPT_ENTITY = "attempts/row"
ROUND_ENTITY = "rounds/row"
STATE_ENTITY = "fsm/state"
TRANSITION_ENTITY = "fsm/transitions"


def score_colors(scores: np.ndarray) -> np.ndarray:
    """uint8 RGB from red (0) through yellow to green (1)."""
    s = np.clip(np.asarray(scores, dtype=float), 0.0, 1.0)
    rgb = np.stack([np.minimum(1.0, 2.0 * (1.0 - s)), np.minimum(1.0, 2.0 * s), np.zeros_like(s)], axis=-1)
    return (255 * rgb).astype(np.uint8)


def gripper_outline(T_world_grasp: np.ndarray, width: float, hand: HandGeometry = ROBOTIQ_2F85) -> list[np.ndarray]:
    """Line strips of a parallel hand (palm bar, two fingers, approach stem) in the world frame."""
    half = min(max(width, 0.0), hand.max_width) / 2.0
    L = hand.finger_length
    local = [
        np.array([[L, -half, 0.0], [0.0, -half, 0.0], [0.0, half, 0.0], [L, half, 0.0]]),  # fingers + palm
        np.array([[0.0, 0.0, 0.0], [-hand.palm_depth, 0.0, 0.0]]),  # stem towards the wrist
    ]
    R, t = T_world_grasp[:3, :3], T_world_grasp[:3, 3]
    return [pts @ R.T + t for pts in local]


class RerunLog(EpisodeLog):
    def __init__(
        self,
        path: str | Path,
        cfg: RerunLogConfig | None = None,
        *,
        urdf: Path | None = None,
        arm_joints: Sequence[str] = (),
        gripper_joint: str | None = None,
        gripper_range: tuple[float, float] = (0.0, 0.8),
        gripper_max_width: float = 0.085,
        fk: Callable[[np.ndarray], np.ndarray] | None = None,
        recording_id: str | None = None,
        app_id: str = "cell",
    ) -> None:
        import rerun as rr

        self.rr = rr
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.cfg = cfg or RerunLogConfig()
        self.fk = fk
        self.rec = rr.RecordingStream(app_id, recording_id=recording_id or self.path.stem)
        self.rec.save(str(self.path))
        self._joints: dict[str, Any] = {}
        self._mimics: list[tuple[Any, str, float, float]] = []
        self._gripper_joint = gripper_joint
        self._gripper_range = gripper_range
        self._gripper_max_width = gripper_max_width
        self._last_size = 0
        self._closed = False
        self._rng = np.random.default_rng(0)  # cloud downsampling; fixed so that logs are reproducible
        if urdf is not None:
            self._log_robot(Path(urdf), arm_joints)
        self.static_bytes = self.size_bytes()  # the robot model: paid once per run, not per attempt
        self._last_size = self.static_bytes

    # --- set-up --------------------------------------------------------------------------------
    def _log_robot(self, urdf: Path, arm_joints: Sequence[str]) -> None:
        rr = self.rr
        self.rec.log_file_from_path(urdf, static=True)
        tree = rr.urdf.UrdfTree.from_file_path(urdf)
        names = list(arm_joints) + ([self._gripper_joint] if self._gripper_joint else [])
        for name in names:
            j = tree.get_joint_by_name(name)
            if j is not None:
                self._joints[name] = j
        for j in tree.joints():
            m = j.mimic
            if m is not None and m.joint in self._joints:
                self._mimics.append((j, m.joint, float(m.multiplier or 1.0), float(m.offset or 0.0)))

    def _time(self, ctx: Any, t: float | None = None) -> None:
        self.rec.set_time("sim_time", duration=float(ctx.hw.clock.now() if t is None else t))
        self.rec.set_time("attempt", sequence=int(getattr(ctx, "attempts", 0)))
        self.rec.set_time("round", sequence=int(getattr(ctx, "round_index", 0)))

    # --- what the supervisor reports -----------------------------------------------------------
    def state(self, ctx: Any, name: str) -> None:
        self._time(ctx)
        self.rec.log(STATE_ENTITY, self.rr.TextLog(name, level="INFO"))

    def transition(self, ctx: Any, transition: Any) -> None:
        self._time(ctx)
        t = transition
        level = "ERROR" if t.target == "FAULT" else ("WARN" if t.outcome not in ("ok", "holding") else "INFO")
        self.rec.log(
            TRANSITION_ENTITY, self.rr.TextLog(f"{t.source} --{t.outcome}--> {t.target}: {t.reason}", level=level)
        )

    def frame(self, ctx: Any, frame: Any) -> None:
        if not self.cfg.log_images:
            return
        rr, k = self.rr, self.cfg.image_stride
        self._time(ctx)
        intr = frame.intrinsics
        T = np.asarray(frame.T_world_camera, dtype=float)
        self.rec.log("camera", rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))
        self.rec.log(
            "camera",
            rr.Pinhole(
                focal_length=[intr.fx / k, intr.fy / k],
                principal_point=[intr.cx / k, intr.cy / k],
                width=int(np.ceil(intr.width / k)),
                height=int(np.ceil(intr.height / k)),
                camera_xyz=rr.ViewCoordinates.RDF,
            ),
        )
        self.rec.log("camera/rgb", rr.Image(np.ascontiguousarray(frame.rgb[::k, ::k])).compress(jpeg_quality=80))
        depth = np.nan_to_num(np.asarray(frame.depth[::k, ::k], dtype=np.float32), nan=0.0)
        self.rec.log("camera/depth", rr.DepthImage(depth, meter=1.0))

    def cloud(self, ctx: Any, cloud: Any) -> None:
        self._time(ctx)
        pts = np.asarray(cloud.points, dtype=np.float32)
        colors = None if cloud.colors is None else np.asarray(cloud.colors, dtype=np.float32)
        n = self.cfg.max_cloud_points
        if len(pts) > n:
            idx = np.sort(self._rng.choice(len(pts), n, replace=False))
            pts = pts[idx]
            colors = None if colors is None else colors[idx]
        self.rec.log("perception/cloud", self.rr.Points3D(pts, colors=colors, radii=0.0015))

    def candidates(self, ctx: Any, grasps: list[Any], scores: Any) -> None:
        self._time(ctx)
        if not grasps:
            self.rec.log("grasps/candidates", self.rr.Clear(recursive=False))
            return
        T = np.stack([np.asarray(g.T_world_grasp, dtype=float) for g in grasps])
        self.rec.log(
            "grasps/candidates",
            self.rr.Arrows3D(
                origins=(T[:, :3, 3] - 0.05 * T[:, :3, 0]).astype(np.float32),
                vectors=(0.05 * T[:, :3, 0]).astype(np.float32),
                colors=score_colors(np.asarray(scores)),
                radii=0.001,
            ),
        )

    def chosen(self, ctx: Any, grasp: Any) -> None:
        self._time(ctx)
        strips = gripper_outline(np.asarray(grasp.T_world_grasp, dtype=float), float(grasp.width))
        color = score_colors(np.array([grasp.score if grasp.score is not None else 0.5]))[0]
        self.rec.log("grasps/chosen", self.rr.LineStrips3D(strips, colors=color, radii=0.002))

    def _tcp_path(self, trajectory: Any) -> np.ndarray | None:
        if self.fk is None or trajectory is None or not len(trajectory):
            return None
        q = np.asarray(trajectory.positions, dtype=float)
        step = max(1, len(q) // 100)
        return np.array([self.fk(qi)[:3, 3] for qi in q[::step]] + [self.fk(q[-1])[:3, 3]])

    def planned_path(self, ctx: Any, trajectory: Any, name: str = "plan") -> None:
        path = self._tcp_path(trajectory)
        if path is not None:
            self._time(ctx)
            self.rec.log("motion/planned", self.rr.LineStrips3D([path], colors=[80, 160, 255], radii=0.002))

    def executed(self, ctx: Any, trajectory: Any, name: str = "executed") -> None:
        """The executed trajectory: joint states over sim time (animates the robot) and its TCP path.
        Called after the motion, so its samples are stamped backwards from now."""
        if trajectory is None or not len(trajectory):
            return
        now = float(ctx.hw.clock.now())
        t0 = now - float(trajectory.duration)
        q = np.asarray(trajectory.positions, dtype=float)
        stride = self.cfg.joint_state_stride
        idx = list(range(0, len(q), stride))
        if idx[-1] != len(q) - 1:
            idx.append(len(q) - 1)
        for i in idx:
            self._time(ctx, t0 + float(trajectory.times[i]))
            self._log_joints(q[i], getattr(trajectory, "joint_names", ()) or ())
        path = self._tcp_path(trajectory)
        if path is not None:
            self._time(ctx)
            self.rec.log(f"motion/executed/{name}", self.rr.LineStrips3D([path], colors=[255, 140, 0], radii=0.002))

    def joint_state(self, ctx: Any, q: Any, gripper_width: float | None = None) -> None:
        self._time(ctx)
        self._log_joints(np.asarray(q, dtype=float), (), gripper_width)

    def _log_joints(self, q: np.ndarray, names: Sequence[str], gripper_width: float | None = None) -> None:
        if not self._joints:
            return
        arm = [n for n in self._joints if n != self._gripper_joint]
        names = list(names) if len(names) == len(q) else arm[: len(q)]
        values = dict(zip(names, (float(v) for v in q), strict=False))
        if gripper_width is not None and self._gripper_joint in self._joints:
            lo, hi = self._gripper_range
            frac = 1.0 - np.clip(gripper_width / self._gripper_max_width, 0.0, 1.0)
            values[self._gripper_joint] = lo + frac * (hi - lo)
        for name, v in values.items():
            j = self._joints.get(name)
            if j is not None:
                self.rec.log("robot/joint_transforms", j.compute_transform(v, clamp=True))
        for j, src, mult, off in self._mimics:
            if src in values:
                self.rec.log("robot/joint_transforms", j.compute_transform(mult * values[src] + off, clamp=True))

    def attempt(self, ctx: Any, record: Any) -> None:
        """Log the finished attempt row and its scalars, flush, and measure what it cost on disk."""
        rr = self.rr
        self._time(ctx)
        row = jsonable(asdict(record))
        self.rec.log(ATTEMPT_ENTITY, rr.TextDocument(json.dumps(row, sort_keys=True), media_type="text/plain"))
        success = record.ground_truth_success
        if success is None:
            success = bool(record.verify_success)
        self.rec.log("metrics/success", rr.Scalars(float(success)))
        self.rec.log("metrics/verify_success", rr.Scalars(float(bool(record.verify_success))))
        if record.grasp and record.grasp.get("score") is not None:
            self.rec.log("metrics/chosen_score", rr.Scalars(float(record.grasp["score"])))
        for key in ("decision_wall_s", "attempt_sim_s", "attempt_wall_s"):
            if key in record.timings:
                self.rec.log(f"metrics/{key}", rr.Scalars(float(record.timings[key])))
        if ctx.attempts:
            self.rec.log("metrics/gsr_round_verify", rr.Scalars(ctx.successes / ctx.attempts))
        size = self.size_bytes()
        record.extra["rrd_bytes_attempt"] = size - self._last_size
        record.extra["rrd_bytes_total"] = size
        self._last_size = size

    def round_end(self, ctx: Any, round_row: dict[str, Any]) -> None:
        self._time(ctx)
        att, placed = round_row.get("attempts") or 0, round_row.get("objects_placed") or 0
        if att:
            self.rec.log("metrics/round_gsr", self.rr.Scalars(float(round_row.get("successes") or 0) / att))
        if placed:
            self.rec.log("metrics/round_dr", self.rr.Scalars(float(round_row.get("objects_removed") or 0) / placed))
        self.rec.log(
            ROUND_ENTITY, self.rr.TextDocument(json.dumps(jsonable(round_row), sort_keys=True), media_type="text/plain")
        )
        self.flush()

    def scalars(self, ctx: Any, values: dict[str, float]) -> None:
        self._time(ctx)
        for k, v in values.items():
            if v is not None:
                self.rec.log(f"metrics/{k}", self.rr.Scalars(float(v)))

    def flush(self) -> None:
        if not self._closed:
            self.rec.flush(timeout_sec=30.0)

    def size_bytes(self) -> int:
        self.flush()
        return os.path.getsize(self.path) if self.path.exists() else 0

    def close(self) -> None:
        if self._closed:
            return
        self.rec.flush(timeout_sec=30.0)
        self.rec.disconnect()
        self._closed = True


def _points(rec: Any, entity: str, cloud: Any, max_points: int, color: Any = None, radius: float = 0.0015) -> None:
    """A cloud, every k-th point so that at most ``max_points`` are logged (recordings stay small)."""
    import rerun as rr

    if not len(cloud):
        return
    step = max(1, len(cloud) // max_points)
    colors = color
    if colors is None and cloud.colors is not None:
        colors = (np.asarray(cloud.colors)[::step] * 255).astype(np.uint8)
    rec.log(entity, rr.Points3D(np.asarray(cloud.points)[::step], colors=colors, radii=radius))


def log_detection(rec: Any, det: Any, hand: HandGeometry = ROBOTIQ_2F85, max_points: int = 20000) -> None:
    """A ``cell.perception.detect.Detection``: the object cloud, the work-area cloud and every
    candidate as a gripper outline coloured by score (unscored candidates in blue)."""
    import rerun as rr

    _points(rec, "perception/cloud", det.perception.cloud, max_points)
    _points(rec, "perception/scene", det.perception.scene_cloud, max_points, color=[150, 150, 150], radius=0.001)
    strips, colours = [], []
    for g in det.grasps:
        c = [40, 160, 255] if g.score is None else score_colors(np.array([g.score]))[0].tolist()
        for s in gripper_outline(np.asarray(g.T_world_grasp, dtype=float), float(g.width), hand):
            strips.append(s)
            colours.append(c)
    if strips:
        rec.log("grasps/candidates", rr.LineStrips3D(strips, colors=colours, radii=0.0008))
        rec.log("grasps/candidate_origins", rr.Points3D(np.array([g.position for g in det.grasps]), radii=0.002))


def write_detection(path: str | Path, det: Any, app_id: str = "cell-detect") -> Path:
    """Save a recording with the detection; written to a temporary name, then renamed."""
    import rerun as rr

    p = Path(path)
    with atomic_path(p) as tmp:
        rec = rr.RecordingStream(app_id, recording_id=app_id)
        rec.save(str(tmp))
        log_detection(rec, det)
        rec.flush()
        rec.disconnect()
    return p
