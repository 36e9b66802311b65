"""The simulated cell: a PyBullet client owned by one ``SimWorld`` (never the global client).

World frame: z up; the table top at ``config.world.table_top_z`` (0 by default), the floor
``world.floor_depth`` below. Table, pedestal and bin geometry come from ``config.world``, the section
the planning scene is built from too.
The UR5 stands on a pedestal beside the table (base at ``robot.base_position`` + pedestal height,
yawed by ``robot.base_yaw``); the table extends along +x, the ~30 x 30 cm work area is a marked
region on it, and a drop-off bin sits on the table within reach.
"""

from __future__ import annotations

import atexit
import contextlib
import logging
import math
import os
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet as p

from robots import description as D
from robots.errors import HardwareError
from robots.settings import CellSettings
from robots.sim.gripper_joints import GripperJoints, link_pose
from robots.sim.objects import FOLDER_LIBRARY, ObjectSpec
from robots.types import FloatArray, pose_from_pos_quat

MAX_OBJECT_SPAN = 2.0  # m; no object a 2F-85 cell handles is larger

PAD_LATERAL_FRICTION_DEFAULT = 1.5


class SimStateError(HardwareError):
    """A snapshot no longer matches the world (bodies were added or removed since)."""


@dataclass
class SimObject:
    name: str
    body_id: int
    spec: ObjectSpec
    mass: float = 0.0  # kg the simulator gives it (the URDF's or the spec's, raised to sim.min_object_mass)


log = logging.getLogger(__name__)
_PROCESS_COLLISION: tuple[int, Path] | None = None  # (pid, folder): V-HACD pieces without a cache


def _collision_folder(config: CellSettings) -> Path:
    """Where the V-HACD pieces go: ``sim.collision_cache``, else one temporary folder per process
    (every world of a run shares it: a round builds a new world), removed when that process exits."""
    global _PROCESS_COLLISION
    if config.sim.collision_cache:
        return Path(config.sim.collision_cache).expanduser()
    pid = os.getpid()
    if _PROCESS_COLLISION is None or _PROCESS_COLLISION[0] != pid:  # a forked worker makes its own
        folder = Path(tempfile.mkdtemp(prefix="cell-vhacd-"))
        _PROCESS_COLLISION = (pid, folder)
        atexit.register(_remove_folder, pid, folder)
    return _PROCESS_COLLISION[1]


def _remove_folder(pid: int, folder: Path) -> None:
    if os.getpid() == pid:  # a forked child inherits the handler, not the folder
        shutil.rmtree(folder, ignore_errors=True)


class SimWorld:
    """One PyBullet simulation of the cell. DIRECT by default, GUI with ``config.sim.gui``."""

    def __init__(self, config: CellSettings, *, gui: bool | None = None) -> None:
        self.config = config
        self.gui = config.sim.gui if gui is None else gui
        if self.gui and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            # PyBullet's GUI aborts the process without a display; refuse cleanly instead
            raise HardwareError("sim.gui = true (--gui) needs a display, and $DISPLAY is not set")
        self.client = p.connect(p.GUI if self.gui else p.DIRECT)
        if self.client < 0:
            raise HardwareError("could not connect to PyBullet" + (" (GUI needs a display)" if self.gui else ""))
        self.time_step = float(config.sim.time_step)
        self._steps = 0
        self._generation = 0  # bumped when bodies are added/removed (snapshots keep it)
        self._snapshots: dict[int, tuple[int, list[object]]] = {}
        self._state_hooks: list[tuple[Callable[[], object], Callable[[object], None]]] = []
        self._step_hooks: list[Callable[[], None]] = []
        self._decomposed: dict[tuple[Path, int], Path] = {}  # (object URDF, resolution) -> its V-HACD copy
        self._egl_plugin: int | None = None
        self.objects: list[SimObject] = []
        c = self.client
        p.resetSimulation(physicsClientId=c)
        p.setGravity(0, 0, -9.81, physicsClientId=c)
        p.setPhysicsEngineParameter(
            fixedTimeStep=self.time_step,
            numSolverIterations=int(config.sim.solver_iterations),
            deterministicOverlappingPairs=1,
            physicsClientId=c,
        )
        if self.gui:
            p.configureDebugVisualizer(p.COV_ENABLE_GUI, 0, physicsClientId=c)
        elif config.sim.renderer in ("egl", "auto") and not self._load_egl() and config.sim.renderer == "egl":
            p.disconnect(c)
            raise HardwareError("sim.renderer = 'egl' but the PyBullet EGL plugin did not load; use 'tiny' or 'auto'")
        self.table_height = float(config.world.table_top_z)
        self._build_static()
        self._build_robot()

    # ------------------------------------------------------------------ construction
    def _box(
        self,
        half: tuple[float, float, float],
        pos: tuple[float, float, float],
        rgba: tuple[float, float, float, float],
        *,
        collide: bool = True,
    ) -> int:
        c = self.client
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=c) if collide else -1
        vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=rgba, physicsClientId=c)
        return p.createMultiBody(0.0, col, vis, basePosition=pos, physicsClientId=c)

    def _build_static(self) -> None:
        c, cfg = self.client, self.config
        geo, t0 = cfg.world, self.table_height
        floor_z = t0 - geo.floor_depth
        bx, by, _ = cfg.robot.base_position  # the floor under the cell, wherever the world's origin is
        self.floor_id = self._box((3.0, 3.0, 0.01), (bx, by, floor_z - 0.01), (0.55, 0.55, 0.55, 1))
        x0, x1, y0, y1 = geo.table_extent
        self.table_id = self._box(
            ((x1 - x0) / 2, (y1 - y0) / 2, geo.floor_depth / 2),
            ((x0 + x1) / 2, (y0 + y1) / 2, t0 - geo.floor_depth / 2),
            (0.72, 0.6, 0.45, 1),
        )
        bx, by, bz = cfg.robot.base_position
        top = bz + cfg.robot.pedestal_height
        ped_h = top - floor_z
        if ped_h <= 0.01:
            raise HardwareError(f"robot base z {top} is at or below the floor ({floor_z} m)")
        ps = max(geo.pedestal_size, 0.02) / 2  # the sim always stands the robot on something
        self.pedestal_id = self._box((ps, ps, ped_h / 2), (bx, by, top - ped_h / 2), (0.3, 0.3, 0.32, 1))
        # work area: a marked square outline, visual only (no collision), flush with the table
        cx, cy = cfg.world.work_area_center
        s, w, h = cfg.world.work_area_size, 0.006, 0.0005
        self.work_area_ids = [
            self._box(
                (s / 2 + w, w / 2, h), (cx, cy + sgn * (s / 2 + w / 2), t0 + h), (0.1, 0.1, 0.1, 1), collide=False
            )
            for sgn in (-1, 1)
        ] + [
            self._box(
                (w / 2, s / 2 + w, h), (cx + sgn * (s / 2 + w / 2), cy, t0 + h), (0.1, 0.1, 0.1, 1), collide=False
            )
            for sgn in (-1, 1)
        ]
        # bin: floor + 4 walls in one static body
        ox, oy, oz = geo.bin_size
        t = geo.bin_wall
        parts = [
            ((ox / 2, oy / 2, t / 2), (0, 0, t / 2)),
            ((t / 2, oy / 2, oz / 2), (ox / 2 - t / 2, 0, oz / 2)),
            ((t / 2, oy / 2, oz / 2), (-ox / 2 + t / 2, 0, oz / 2)),
            ((ox / 2, t / 2, oz / 2), (0, oy / 2 - t / 2, oz / 2)),
            ((ox / 2, t / 2, oz / 2), (0, -oy / 2 + t / 2, oz / 2)),
        ]
        halves = [list(hh) for hh, _ in parts]
        offs = [list(o) for _, o in parts]
        col = p.createCollisionShapeArray(
            [p.GEOM_BOX] * 5, halfExtents=halves, collisionFramePositions=offs, physicsClientId=c
        )
        vis = p.createVisualShapeArray(
            [p.GEOM_BOX] * 5,
            halfExtents=halves,
            visualFramePositions=offs,
            rgbaColors=[[0.2, 0.35, 0.7, 1]] * 5,
            physicsClientId=c,
        )
        self.bin_id = p.createMultiBody(0.0, col, vis, basePosition=geo.bin_center, physicsClientId=c)
        self.bin_pose = np.eye(4)
        self.bin_pose[:3, 3] = geo.bin_center

    def _build_robot(self) -> None:
        c, cfg = self.client, self.config
        bx, by, bz = cfg.robot.base_position
        yaw = float(cfg.robot.base_yaw)
        self.T_world_base = np.eye(4)
        self.T_world_base[:3, :3] = [[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]]
        self.T_world_base[:3, 3] = (bx, by, bz + cfg.robot.pedestal_height)
        self.robot = p.loadURDF(
            str(D.arm_2f85_urdf(cfg.robot.model)),
            basePosition=self.T_world_base[:3, 3].tolist(),
            baseOrientation=p.getQuaternionFromEuler((0, 0, yaw)),
            useFixedBase=True,
            flags=p.URDF_USE_INERTIA_FROM_FILE,
            physicsClientId=c,
        )
        self.joint_index: dict[str, int] = {}
        self.link_index: dict[str, int] = {D.BASE_LINK: -1}
        for i in range(p.getNumJoints(self.robot, physicsClientId=c)):
            info = p.getJointInfo(self.robot, i, physicsClientId=c)
            self.joint_index[info[1].decode()] = i
            self.link_index[info[12].decode()] = i
        self.arm_joints = [self.joint_index[n] for n in D.ARM_JOINTS]
        self.arm_links = set(range(-1, self.joint_index[D.GRIPPER_DRIVE_JOINT]))
        # every movable joint starts without its default velocity motor (which would brake it)
        for i in self.joint_index.values():
            p.setJointMotorControl2(self.robot, i, p.VELOCITY_CONTROL, force=0.0, physicsClientId=c)
        self.gripper_joints = GripperJoints(c, self.robot, self.joint_index, self.link_index)
        self.drive_joint = self.gripper_joints.drive_joint
        self.gear_constraints = self.gripper_joints.couple()
        self.gripper_joints.set_pad_friction(cfg.gripper.pad_friction)
        self.pad_links = self.gripper_joints.pad_links
        self.gripper_links = set(self.link_index.values()) - self.arm_links
        self.set_arm_positions(np.asarray(cfg.robot.home, dtype=float))
        self.set_gripper_angle(0.0)

    # ------------------------------------------------------------------ state
    @property
    def time(self) -> float:
        """Simulated seconds since the world was built (monotonic; not rewound by restore)."""
        return self._steps * self.time_step

    def step(self, n: int = 1) -> None:
        for _ in range(int(n)):
            p.stepSimulation(physicsClientId=self.client)
            self._steps += 1
            for hook in self._step_hooks:
                hook()

    def add_step_hook(self, hook: Callable[[], None]) -> None:
        """Call ``hook()`` after every physics step (e.g. to record the scene at each step)."""
        self._step_hooks.append(hook)

    def set_arm_positions(self, q: FloatArray) -> None:
        """Teleport the arm (no dynamics) and hold it there."""
        for j, v in zip(self.arm_joints, q, strict=True):
            p.resetJointState(self.robot, j, float(v), 0.0, physicsClientId=self.client)
        self.hold_arm(q)

    def hold_arm(self, q: FloatArray) -> None:
        self.command_arm(q, np.zeros(6))

    def command_arm(self, q: FloatArray, qd: FloatArray) -> None:
        """Position-control the arm towards ``q`` moving at ``qd`` (held until the next command)."""
        p.setJointMotorControlArray(
            self.robot,
            self.arm_joints,
            p.POSITION_CONTROL,
            targetPositions=[float(v) for v in q],
            targetVelocities=[float(v) for v in qd],
            forces=list(ARM_EFFORTS),
            positionGains=[ARM_KP] * 6,
            velocityGains=[ARM_KD] * 6,
            physicsClientId=self.client,
        )

    def arm_state(self) -> tuple[FloatArray, FloatArray]:
        states = p.getJointStates(self.robot, self.arm_joints, physicsClientId=self.client)
        return np.array([s[0] for s in states]), np.array([s[1] for s in states])

    # the gripper: thin delegates to ``GripperJoints`` (SimGripper and the tests call these)
    def set_gripper_angle(self, angle: float) -> None:
        """Teleport the fingers to ``finger_joint`` = angle (mimic joints follow) and hold."""
        self.gripper_joints.set_angle(angle)

    def drive_gripper(self, target: float, torque: float, max_velocity: float) -> None:
        self.gripper_joints.drive(target, torque, max_velocity)

    def gripper_angle(self) -> float:
        return self.gripper_joints.angle()

    def link_pose(self, link: str) -> FloatArray:
        return link_pose(self.client, self.robot, self.link_index[link])

    def pad_positions(self) -> tuple[FloatArray, FloatArray]:
        return self.gripper_joints.pad_positions()

    def jaw_width(self) -> float:
        """Gap between the pads' inner faces (what the gripper's encoder reports)."""
        return self.gripper_joints.jaw_width()

    # ------------------------------------------------------------------ objects
    def add_object(
        self,
        spec: ObjectSpec,
        position: FloatArray | tuple[float, float, float],
        quat_xyzw: FloatArray | tuple[float, float, float, float] = (0, 0, 0, 1),
    ) -> SimObject:
        c = self.client
        urdf = spec.urdf
        mode = self.config.sim.object_collision
        if mode == "vhacd" or (mode == "auto" and spec.library == FOLDER_LIBRARY):
            urdf = self._decomposed_urdf(spec, explicit=mode == "vhacd")
        from robots.sim.decompose import quiet_stdout

        try:
            with quiet_stdout() if spec.merge_links else contextlib.nullcontext():  # the merge prints each link
                body = p.loadURDF(
                    str(urdf),
                    basePosition=[float(v) for v in position],
                    baseOrientation=[float(v) for v in quat_xyzw],
                    globalScaling=float(spec.scale),
                    flags=p.URDF_MERGE_FIXED_LINKS if spec.merge_links else 0,
                    physicsClientId=c,
                )
        except p.error as exc:
            from robots.sim.objects import ObjectLibraryError

            raise ObjectLibraryError(f"PyBullet could not load object URDF {spec.urdf}: {exc}") from None
        lo, hi = p.getAABB(body, -1, physicsClientId=c)
        span = float(np.max(np.subtract(hi, lo)))
        if not (span <= MAX_OBJECT_SPAN):  # a mesh in millimetres read as metres: every round skipped, unexplained
            from robots.sim.objects import ObjectLibraryError

            p.removeBody(body, physicsClientId=c)
            raise ObjectLibraryError(
                f"object URDF {spec.urdf}: the object spans {span:.3g} m (more than {MAX_OBJECT_SPAN} m): a mesh in"
                ' millimetres? give its <mesh> scale="0.001 0.001 0.001"'
            )
        kw: dict[str, float] = {"lateralFriction": float(spec.friction)}
        urdf_mass = float(p.getDynamicsInfo(body, -1, physicsClientId=c)[0])
        mass = urdf_mass if spec.mass is None else float(spec.mass)
        if 0.0 < mass < self.config.sim.min_object_mass:
            # a placeholder mass (the YCB marbles' URDFs say 1 g for a fist-sized bag): the solver
            # cannot hold so light a body in a pinch of tens of newtons and pushes it out of the pads
            mass = float(self.config.sim.min_object_mass)
        if mass != urdf_mass:
            kw["mass"] = mass
        # objects may sleep once at rest (a settled 10-object pile steps ~15x faster); contact with
        # a moving body (the fingers) wakes them
        p.changeDynamics(
            body,
            -1,
            frictionAnchor=True,
            activationState=p.ACTIVATION_STATE_ENABLE_SLEEPING,
            physicsClientId=c,
            **kw,
        )
        names = {o.name for o in self.objects}
        name, k = spec.name, 1
        while name in names:  # two copies of one model get distinct names
            k += 1
            name = f"{spec.name}#{k}"
        obj = SimObject(name=name, body_id=body, spec=spec, mass=mass)
        self.objects.append(obj)
        self._generation += 1
        return obj

    def remove_object(self, body_id: int) -> None:
        for o in self.objects:
            if o.body_id == body_id:
                p.removeBody(body_id, physicsClientId=self.client)
                self.objects.remove(o)
                self._generation += 1
                self.wake_objects()  # what rested on it must not stay asleep in the air
                return
        raise KeyError(f"no object with body id {body_id} (objects: {[o.body_id for o in self.objects]})")

    def wake_objects(self) -> None:
        for o in self.objects:
            p.changeDynamics(o.body_id, -1, activationState=p.ACTIVATION_STATE_WAKE_UP, physicsClientId=self.client)

    def clear_objects(self) -> None:
        for o in list(self.objects):
            self.remove_object(o.body_id)

    def object_pose(self, body_id: int) -> FloatArray:
        pos, quat = p.getBasePositionAndOrientation(body_id, physicsClientId=self.client)
        return pose_from_pos_quat(pos, quat)

    def object_poses(self) -> dict[str, FloatArray]:
        """Ground-truth poses by object name (for scoring experiments only, never for the pipeline)."""
        return {o.name: self.object_pose(o.body_id) for o in self.objects}

    def aabb(self, body_id: int) -> tuple[FloatArray, FloatArray]:
        lo, hi = p.getAABB(body_id, -1, physicsClientId=self.client)
        return np.array(lo), np.array(hi)

    def static_bodies(self) -> set[int]:
        return {self.table_id, self.bin_id, self.floor_id, self.pedestal_id}

    # ------------------------------------------------------------------ snapshot / restore
    def snapshot(self) -> int:
        """Save the physics state and the devices' commands (motor targets are not in PyBullet's state)."""
        sid = p.saveState(physicsClientId=self.client)
        self._snapshots[sid] = (self._generation, [save() for save, _ in self._state_hooks])
        return sid

    def restore(self, state_id: int) -> None:
        entry = self._snapshots.get(state_id)
        if entry is None:
            raise SimStateError(f"unknown snapshot id {state_id}")
        gen, saved = entry
        if gen != self._generation:
            raise SimStateError(f"snapshot {state_id} was taken with other bodies in the world (objects changed since)")
        p.restoreState(stateId=state_id, physicsClientId=self.client)
        self.wake_objects()  # activation state is not part of the saved state
        for (_, load), value in zip(self._state_hooks, saved, strict=False):
            load(value)

    def add_state_hook(self, save: Callable[[], object], load: Callable[[object], None]) -> None:
        """A device's command state: ``save()`` at every snapshot, ``load(value)`` after its restore."""
        self._state_hooks.append((save, load))

    # ------------------------------------------------------------------ rendering
    def _load_egl(self) -> bool:
        """Load the EGL plugin (headless hardware OpenGL). It must come before any body exists:
        the plugin only renders visual shapes created after it loaded."""
        try:
            import pkgutil

            egl = pkgutil.get_loader("eglRenderer")
            if egl is not None:
                pid = p.loadPlugin(egl.get_filename(), "_eglRendererPlugin", physicsClientId=self.client)
            else:
                pid = p.loadPlugin("eglRendererPlugin", physicsClientId=self.client)
        except Exception:
            pid = -1
        self._egl_plugin = pid if pid >= 0 else None
        return self._egl_plugin is not None

    @property
    def egl_active(self) -> bool:
        """True when getCameraImage renders through OpenGL (EGL plugin, or the GUI's context)."""
        return self.gui or self._egl_plugin is not None

    def _decomposed_urdf(self, spec: ObjectSpec, explicit: bool) -> Path:
        """The object's URDF copy with V-HACD pieces (once per world: not the mesh read and hashed
        every round). Under ``auto`` a model V-HACD cannot take (a visual mesh that is no .obj) keeps
        its own shapes, with a warning; asked for explicitly, it is an error naming the file."""
        from robots.sim.decompose import decomposed_urdf
        from robots.sim.objects import ObjectLibraryError

        key = (spec.urdf, self.config.sim.vhacd_resolution)
        if key not in self._decomposed:
            try:
                self._decomposed[key] = decomposed_urdf(spec, _collision_folder(self.config), key[1], self.client)
            except ObjectLibraryError as exc:
                if explicit:
                    raise
                log.warning("%s keeps its URDF's collision shapes: %s", spec.name, exc)
                self._decomposed[key] = spec.urdf
        return self._decomposed[key]

    def close(self) -> None:
        if self.client >= 0 and p.isConnected(self.client):
            if self._egl_plugin is not None:
                p.unloadPlugin(self._egl_plugin, physicsClientId=self.client)
            p.disconnect(self.client)
        self.client = -1

    def __enter__(self) -> SimWorld:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# Position control of the arm: efforts from the UR5 URDF, gains that track a 240 Hz reference
# within a few mrad on planned trajectories.
ARM_EFFORTS = (150.0, 150.0, 150.0, 28.0, 28.0, 28.0)
ARM_KP = 0.6
ARM_KD = 1.0
