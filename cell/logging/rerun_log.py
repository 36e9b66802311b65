"""The one Rerun writer: a recording (.rrd) per run (``RerunLog``), and a detection's recording
(``write_detection``, for ``cell detect --rerun``), with the same entities, gripper drawing and colours.
Both carry a default layout (``cell.logging.blueprint``); entity paths are named in
``cell.logging.entities``.

Timelines: ``sim_time`` (the backend's clock; a round whose clock restarts, a fresh simulated
cell's, is placed after the previous round), ``attempt`` (grasp attempt number in its round) and
``round``. Entities:
    robot/<urdf>/...          the robot from its URDF (static), posed by ``robot/joint_transforms``
    camera/rgb, camera/depth  camera frames, downsampled by ``image_stride``
    perception/cloud          the perceived object cloud, once per PERCEIVE, at most max_cloud_points
    grasps/candidates         every candidate as an approach arrow coloured by score (red 0 -> green 1)
    grasps/chosen             the chosen grasp as a gripper outline
    motion/planned, motion/executed   TCP paths (when a forward-kinematics function is given)
    fsm/state, fsm/transitions        text logs
    timeline/fsm, timeline/verify     state changes (the attempt timeline)
    attempts/log, attempts/table      each attempt as a line, the round's attempts as a table
    attempts/row, rounds/row  each finished attempt / round as JSON (read by ``cell replay``; in no view)
    rounds/log                each round as a line
    metrics/...               outcomes and running metrics as scalars
    sim/...                   what the experiment tells about the simulated scene (``sim_*``): object
                              meshes and poses, the bin, the ground-truth label; never on hardware
A detection's recording has perception/cloud, perception/scene (the work area with the table),
grasps/candidates (every candidate drawn as a gripper outline coloured by score) and a summary.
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
from cell.logging import entities as E
from cell.logging.base import EpisodeLog
from cell.logging.blueprint import DETECTION_SUMMARY, Eye, detect_blueprint, run_blueprint
from cell.logging.entities import ATTEMPT_ENTITY, ROUND_ENTITY, STATE_ENTITY, TRANSITION_ENTITY
from cell.logging.rows import attempt_line, attempts_markdown, round_line
from cell.types import SceneMesh, jsonable
from robots.fileio import atomic_path

__all__ = ["ATTEMPT_ENTITY", "ROUND_ENTITY", "STATE_ENTITY", "TRANSITION_ENTITY", "RerunLog", "write_detection"]

ROUND_GAP_S = 1.0  # s of sim_time between a round and the next when their clocks overlap
WORLD_FRAME = "tf#/"  # Rerun's name for the frame of the root entity (the world, z up)

# colours of the attempt timeline's lanes (RGBA)
STATE_COLORS = {
    "PERCEIVE": 0x5B8DEFFF,
    "SAMPLE": 0x7E6BE0FF,
    "SCORE": 0xB070D8FF,
    "PLAN": 0xE0A030FF,
    "GRASP": 0xE07030FF,
    "VERIFY": 0x30B0B0FF,
    "DROP": 0x40B050FF,
    "RECOVER": 0xC05050FF,
    "FAULT": 0x900000FF,
    "DONE": 0x808080FF,
}
VERIFY_COLORS = {"holding": 0x40B050FF, "missed": 0xD04040FF}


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
    """A run's recording. ``viewer``: a viewer's gRPC address (``rerun+http://HOST:PORT/proxy``)
    that the recording streams to as well, while the file is written."""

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
        viewer: str | None = None,
        T_world_base: np.ndarray | None = None,
        eye: Eye | None = None,
    ) -> None:
        import rerun as rr

        self.rr = rr
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.cfg = cfg or RerunLogConfig()
        self.fk = fk
        tree = (
            None
            if urdf is None
            else rr.urdf.UrdfTree.from_file_path(
                urdf, entity_path_prefix=E.ROBOT, static_transform_entity_path=f"{E.ROBOT}/tf_static"
            )
        )
        self.robot_root = None if tree is None else f"{E.ROBOT}/{tree.name}"
        self.blueprint = run_blueprint(self.robot_root, eye=eye)
        self.rec = rr.RecordingStream(app_id, recording_id=recording_id or self.path.stem)
        if viewer is None:
            self.rec.save(str(self.path), default_blueprint=self.blueprint)
        else:
            self.rec.set_sinks(rr.FileSink(str(self.path)), rr.GrpcSink(url=viewer), default_blueprint=self.blueprint)
        self._joints: dict[str, Any] = {}
        self._mimics: list[tuple[Any, str, float, float]] = []
        self._gripper_joint = gripper_joint
        self._gripper_range = gripper_range
        self._gripper_max_width = gripper_max_width
        self._last_size = 0
        self._closed = False
        self._round_rows: list[dict[str, Any]] = []
        self._fixtures_logged = False
        self._round: int | None = None  # the round being stamped, its clock offset, the latest time
        self._offset = 0.0
        self._latest = 0.0
        self._round_of_rows: int | None = None
        self._rng = np.random.default_rng(0)  # cloud downsampling; fixed so that logs are reproducible
        self._log_static(eye)
        if tree is not None:
            self._log_robot(tree, arm_joints, np.eye(4) if T_world_base is None else np.asarray(T_world_base))
        self.static_bytes = self.size_bytes()  # the robot model: paid once per run, not per attempt
        self._last_size = self.static_bytes

    # --- set-up --------------------------------------------------------------------------------
    def _log_static(self, eye: Eye | None) -> None:
        rr = self.rr
        self.rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        if eye is not None:  # so that a merged or cut recording's layout keeps this cell's view
            view = json.dumps({"position": list(eye[0]), "target": list(eye[1])})
            self.rec.log(E.VIEW_ENTITY, rr.TextDocument(view, media_type="text/plain"), static=True)
        for entity, colors in ((E.TIMELINE_FSM, STATE_COLORS), (E.TIMELINE_VERIFY, VERIFY_COLORS)):
            self.rec.log(entity, rr.StateConfiguration(values=list(colors), colors=list(colors.values())), static=True)

    def _log_robot(self, tree: Any, arm_joints: Sequence[str], T_world_base: np.ndarray) -> None:
        tree.log_urdf_to_recording(self.rec)
        # The URDF's links are named frames; without this edge from the world (the root entity's
        # frame) to the robot's root link, nothing logged by entity path would share its 3D space.
        self.rec.log(
            f"{E.ROBOT}/world_to_base",
            self.rr.Transform3D(
                translation=T_world_base[:3, 3],
                mat3x3=T_world_base[:3, :3],
                parent_frame=WORLD_FRAME,
                child_frame=tree.root_link().name,
            ),
            static=True,
        )
        names = list(arm_joints) + ([self._gripper_joint] if self._gripper_joint else [])
        for name in names:
            j = tree.get_joint_by_name(name)
            if j is not None:
                self._joints[name] = j
        for j in tree.joints():
            m = j.mimic
            if m is not None and m.joint in self._joints:
                self._mimics.append((j, m.joint, float(m.multiplier or 1.0), float(m.offset or 0.0)))

    def stamp(self, sim_time: float, attempt: int = 0, round_index: int = 0) -> None:
        """Set the time of what is logged next (the supervisor's calls stamp it from ``ctx``).
        A round whose clock starts over (a fresh simulated cell per round) is placed after the
        previous round on ``sim_time``, so that the recording's rounds follow each other."""
        if round_index != self._round:
            if self._round is not None and sim_time + self._offset < self._latest + ROUND_GAP_S:
                self._offset = self._latest + ROUND_GAP_S - sim_time
            self._round = round_index
        t = float(sim_time) + self._offset
        self._latest = max(self._latest, t)
        self.rec.set_time(E.SIM_TIME, duration=t)
        self.rec.set_time(E.ATTEMPT, sequence=int(attempt))
        self.rec.set_time(E.ROUND, sequence=int(round_index))

    def _time(self, ctx: Any, t: float | None = None) -> None:
        if ctx is None:  # a caller without a supervisor context stamped the time itself
            return
        self.stamp(ctx.hw.clock.now() if t is None else t, getattr(ctx, "attempts", 0), getattr(ctx, "round_index", 0))

    # --- what the supervisor reports -----------------------------------------------------------
    def state(self, ctx: Any, name: str) -> None:
        rr = self.rr
        self._time(ctx)
        self.rec.log(STATE_ENTITY, rr.TextLog(name, level="INFO"))
        self.rec.log(E.TIMELINE_FSM, rr.StateChange(state=name))
        if name == "GRASP":  # a new attempt: VERIFY's verdict of the last one no longer holds
            self.rec.log(E.TIMELINE_VERIFY, rr.StateChange.cleared())

    def transition(self, ctx: Any, transition: Any) -> None:
        self._time(ctx)
        t = transition
        level = "ERROR" if t.target == "FAULT" else ("WARN" if t.outcome not in ("ok", "holding") else "INFO")
        self.rec.log(
            TRANSITION_ENTITY, self.rr.TextLog(f"{t.source} --{t.outcome}--> {t.target}: {t.reason}", level=level)
        )
        if t.source == "VERIFY":  # its verdict, shown until the next grasp
            self.rec.log(E.TIMELINE_VERIFY, self.rr.StateChange(state=str(t.outcome)))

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
        """Log the finished attempt: its row (JSON for read-back, a readable line, the round's
        table), VERIFY's verdict and the scalars; flush, and measure what it cost on disk."""
        rr = self.rr
        self._time(ctx)
        row = jsonable(asdict(record))
        self.rec.log(ATTEMPT_ENTITY, rr.TextDocument(json.dumps(row, sort_keys=True), media_type="text/plain"))
        ok = bool(record.verify_success)
        self.rec.log(E.ATTEMPT_LOG, rr.TextLog(attempt_line(row), level="INFO" if ok else "WARN"))
        if self._round_of_rows != record.round_index:
            self._round_rows, self._round_of_rows = [], record.round_index
        self._round_rows.append(row)
        self.rec.log(E.ATTEMPT_TABLE, rr.TextDocument(attempts_markdown(self._round_rows), media_type="text/markdown"))
        if record.verify_outcome and not any(t.get("source") == "VERIFY" for t in record.transitions):
            self.rec.log(E.TIMELINE_VERIFY, rr.StateChange(state=str(record.verify_outcome)))  # e.g. a fault
        self.rec.log(f"{E.METRICS}/verify_success", rr.Scalars(float(ok)))
        if record.grasp and record.grasp.get("score") is not None:
            self.rec.log(f"{E.METRICS}/chosen_score", rr.Scalars(float(record.grasp["score"])))
        for key in ("decision_wall_s", "attempt_sim_s", "attempt_wall_s"):
            if key in record.timings:
                self.rec.log(f"{E.METRICS}/{key}", rr.Scalars(float(record.timings[key])))
        if ctx.attempts:
            self.rec.log(f"{E.METRICS}/gsr_round_verify", rr.Scalars(ctx.successes / ctx.attempts))
        size = self.size_bytes()
        record.extra["rrd_bytes_attempt"] = size - self._last_size
        record.extra["rrd_bytes_total"] = size
        self._last_size = size

    def round_end(self, ctx: Any, round_row: dict[str, Any]) -> None:
        rr = self.rr
        self._time(ctx)
        att, placed = round_row.get("attempts") or 0, round_row.get("objects_placed") or 0
        if att:
            self.rec.log(f"{E.METRICS}/round_gsr", rr.Scalars(float(round_row.get("successes") or 0) / att))
        if placed:
            self.rec.log(f"{E.METRICS}/round_dr", rr.Scalars(float(round_row.get("objects_removed") or 0) / placed))
        row = jsonable(round_row)
        self.rec.log(ROUND_ENTITY, rr.TextDocument(json.dumps(row, sort_keys=True), media_type="text/plain"))
        self.rec.log(E.ROUND_LOG, rr.TextLog(round_line(row), level="INFO"))
        self.flush()

    # --- what the experiment reports about a simulated scene (never called on hardware) ---------
    def sim_objects(self, ctx: Any, meshes: Sequence[SceneMesh]) -> None:
        """The objects of a new scene: the previous ones cleared, each mesh logged in its body frame."""
        rr = self.rr
        self._time(ctx)
        self.rec.log(E.SIM_OBJECTS, rr.Clear(recursive=True))
        for m in meshes:
            self.rec.log(
                f"{E.SIM_OBJECTS}/{_entity_name(m.name)}",
                rr.Mesh3D(
                    vertex_positions=np.asarray(m.vertices, dtype=np.float32),
                    triangle_indices=np.asarray(m.triangles, dtype=np.uint32),
                    albedo_factor=[*m.color, 255],
                ),
            )

    def sim_fixtures(self, meshes: Sequence[SceneMesh], poses: Sequence[np.ndarray]) -> None:
        """Fixed bodies of the simulated cell (the bin, the table), static: logged once per
        recording (every round's fresh cell has the same)."""
        rr = self.rr
        if self._fixtures_logged:
            return
        self._fixtures_logged = True
        for m, T in zip(meshes, poses, strict=True):
            path = f"{E.SIM}/{_entity_name(m.name)}"
            T = np.asarray(T, dtype=float)
            self.rec.log(path, rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]), static=True)
            self.rec.log(
                path,
                rr.Mesh3D(
                    vertex_positions=np.asarray(m.vertices, dtype=np.float32),
                    triangle_indices=np.asarray(m.triangles, dtype=np.uint32),
                    albedo_factor=[*m.color, 255],
                ),
                static=True,
            )

    def sim_poses(self, ctx: Any, poses: dict[str, np.ndarray]) -> None:
        """Object poses (body frame in the world) now."""
        self._time(ctx)
        for name, T in poses.items():
            T = np.asarray(T, dtype=float)
            self.rec.log(
                f"{E.SIM_OBJECTS}/{_entity_name(name)}", self.rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3])
            )

    def sim_removed(self, ctx: Any, names: Sequence[str]) -> None:
        """Objects taken out of the scene (tidied into the bin or off the table)."""
        self._time(ctx)
        for name in names:
            self.rec.log(f"{E.SIM_OBJECTS}/{_entity_name(name)}", self.rr.Clear(recursive=True))

    def sim_label(self, ctx: Any, attempt: int, held: bool, obj: str | None, verify: str | None) -> None:
        """The simulator's label of an attempt, next to VERIFY's verdict."""
        rr = self.rr
        self._time(ctx)
        agree = verify is None or (verify == "holding") == held
        text = (
            f"attempt {attempt}: ground truth {'held' if held else 'not held'}"
            + (f" ({obj})" if obj else "")
            + f"; VERIFY {verify or '-'}"
            + ("" if agree else " (disagrees)")
        )
        self.rec.log(E.SIM_TRUTH_LOG, rr.TextLog(text, level="INFO" if agree else "WARN"))
        self.rec.log(E.SIM_TRUTH_TIMELINE, rr.StateChange(state="held" if held else "not held"))
        self.rec.log(E.SIM_TRUTH_SCALAR, rr.Scalars(float(held)))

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


def _entity_name(name: str) -> str:
    """An object name as one entity path part (``#`` and ``/`` would split or escape it)."""
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)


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

    rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    _points(rec, E.CLOUD, det.perception.cloud, max_points)
    _points(rec, E.SCENE_CLOUD, det.perception.scene_cloud, max_points, color=[150, 150, 150], radius=0.001)
    strips, colours = [], []
    for g in det.grasps:
        c = [40, 160, 255] if g.score is None else score_colors(np.array([g.score]))[0].tolist()
        for s in gripper_outline(np.asarray(g.T_world_grasp, dtype=float), float(g.width), hand):
            strips.append(s)
            colours.append(c)
    if strips:
        rec.log(E.CANDIDATES, rr.LineStrips3D(strips, colors=colours, radii=0.0008))
        rec.log(E.CANDIDATE_ORIGINS, rr.Points3D(np.array([g.position for g in det.grasps]), radii=0.002))
    rec.log(DETECTION_SUMMARY, rr.TextDocument(detection_summary(det), media_type="text/markdown"))


def detection_summary(det: Any, top: int = 10) -> str:
    """Markdown: what perception found, and the best candidates (by score when scored)."""
    p = det.perception
    lines = [
        f"**{'ok' if det.ok else 'not ok: ' + str(p.reason)}**",
        "",
        f"- {len(p.cloud)} object points, {len(p.scene_cloud)} work-area points",
        f"- table: {'-' if p.plane is None else f'normal {np.round(p.plane.normal, 3).tolist()}, d {p.plane.d:.4f} m'}",
        f"- {len(det.grasps)} candidates",
    ]
    ranked = sorted(det.grasps, key=lambda g: -1.0 if g.score is None else -float(g.score))[:top]
    if ranked:
        lines += ["", "| # | score | width (mm) | position (m) |", "|---:|---:|---:|---|"]
        for i, g in enumerate(ranked):
            sc = "-" if g.score is None else f"{g.score:.3f}"
            lines.append(f"| {i} | {sc} | {1000 * float(g.width):.1f} | {np.round(g.position, 3).tolist()} |")
    return "\n".join(lines)


def write_detection(path: str | Path, det: Any, app_id: str = "cell-detect") -> Path:
    """Save a recording with the detection and its layout; written to a temporary name, then renamed."""
    import rerun as rr

    p = Path(path)
    with atomic_path(p) as tmp:
        rec = rr.RecordingStream(app_id, recording_id=app_id)
        rec.save(str(tmp), default_blueprint=detect_blueprint())
        log_detection(rec, det)
        rec.flush()
        rec.disconnect()
    return p
