"""The simulator's truth about an attempt: the experiment's labels, never the supervisor's.

Ground-truth success (the label): after VERIFY, an object has risen more than ``lift_threshold``
since the attempt began, is clear of the table by ``table_clearance`` (out of the work area where the
pile lies: its geometry, not only its bounding box, which PyBullet makes larger than a turned object)
and is in the hand (its bounding box within ``near_tcp`` of the TCP). Between attempts,
objects in the bin or off the table are removed (tidying).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
import pybullet as p

from cell.experiment.episode import Tidied
from cell.experiment.failure_classes import failure_row
from cell.experiment.sim.probe import AttemptProbe
from cell.types import SceneMesh
from robots.types import FloatArray, pos_quat_from_pose

if TYPE_CHECKING:
    from cell.config import CellConfig
    from cell.supervisor.context import Context
    from cell.supervisor.runner import Transition
    from cell.types import AttemptRecord
    from robots.sim.backend import SimCell


class SimGroundTruth:
    def __init__(
        self,
        cell: SimCell,
        config: CellConfig,
        *,
        lift_threshold: float = 0.05,
        table_clearance: float = 0.02,
        near_tcp: float = 0.03,
        area_height: float = 0.10,
        probe: bool = True,
    ) -> None:
        self.cell = cell
        self.world = cell.world
        self.config = config
        self.lift_threshold = lift_threshold
        self.area_height = area_height
        self.table_clearance = table_clearance
        self.near_tcp = near_tcp
        self._start_z: dict[str, float] = {}
        self._planned: str | None = None  # the object the attempt's grasp was planned on
        # the failure taxonomy's probe; it watches the arm's hand (the floating hand's attempts go
        # unclassified) and hears the gripper's commands through ``ProbedGripper``
        self.probe = AttemptProbe(self.world, float(cell.gripper.specs.max_width)) if probe else None

    def object_body_ids(self) -> list[int]:
        return [o.body_id for o in self.world.objects]

    def scene_meshes(self) -> list[SceneMesh]:
        from cell.experiment.sim.meshes import object_meshes

        return object_meshes(self.world)

    def object_poses(self) -> dict[str, FloatArray]:
        return self.world.object_poses()

    def fixtures(self) -> tuple[list[SceneMesh], list[FloatArray]]:
        from cell.experiment.sim.meshes import bin_mesh, table_mesh

        parts = [bin_mesh(self.world), table_mesh(self.world)]
        return [m for m, _ in parts], [T for _, T in parts]

    def mark(self, ctx: Context | None = None) -> None:
        """Remember every object's height at the start of an attempt."""
        self._start_z = {o.name: float(self.world.aabb(o.body_id)[0][2]) for o in self.world.objects}
        self._planned = None
        if self.probe is not None:
            self.probe.begin()

    def observe(self, ctx: Context, transition: Transition) -> None:
        """Every transition of the attempt: the target at PLAN, the probe the stage (after ``mark``)."""
        src, outcome = transition.source, transition.outcome
        if src == "PLAN" and outcome == "ok":
            self._planned = self.target_object(ctx)
        if self.probe is None:
            return
        if src == "PLAN" and outcome == "ok":
            self.probe.target_chosen(self._planned)
        elif src == "GRASP":
            self.probe.grasp_ended(outcome, transition.reason)
        elif src == "VERIFY":
            self.probe.verified(bool(ctx.record is not None and ctx.record.ground_truth_success), outcome == "holding")

    def failure(self, ctx: Context, record: AttemptRecord, delivered: bool) -> dict[str, Any] | None:
        """The attempt's failure class and evidence (``cell.experiment.failure_classes``), or None."""
        if self.probe is None:
            return None
        ev = self.probe.end()
        if ev.target is None:
            return None  # the probe saw no grasp chosen
        return failure_row(ev, bool(record.ground_truth_success), delivered)

    def scene_state(self) -> dict[str, Any]:
        """What ``cell replay --resim`` needs to rebuild this moment: objects, arm, gripper."""

        objects = []
        for o in self.world.objects:
            pos, quat = pos_quat_from_pose(self.world.object_pose(o.body_id))
            sp = o.spec
            objects.append(
                {
                    "name": o.name,
                    "urdf": str(sp.urdf),
                    "library": sp.library,
                    "scale": sp.scale,
                    "mass": sp.mass,
                    "mass_kg": o.mass,
                    "friction": sp.friction,
                    "position": pos.tolist(),
                    "quaternion_xyzw": quat.tolist(),
                }
            )
        return {
            "objects": objects,
            "q": np.asarray(self.cell.arm.joint_positions(), dtype=float).tolist(),
            "gripper_width": float(self.cell.gripper.width()),
            "sim_time": float(self.cell.clock.now()),
        }

    def _in_area_xy(self, p: np.ndarray) -> bool:
        cx, cy = self.config.world.work_area_center
        h = self.config.world.work_area_size / 2.0
        return abs(p[0] - cx) <= h and abs(p[1] - cy) <= h

    def label_held(self, ctx: Context | None) -> tuple[bool, str | None]:
        tcp = np.asarray(self.cell.arm.tcp_pose(), dtype=float)[:3, 3]
        table = float(self.world.table_height)
        best: tuple[float, str] | None = None
        for o in self.world.objects:
            lo, hi = self.world.aabb(o.body_id)
            risen = lo[2] - self._start_z.get(o.name, lo[2])
            gap = float(np.linalg.norm(np.clip(tcp, lo, hi) - tcp))  # 0 when the TCP is inside its box
            held = risen > self.lift_threshold and self._clear_of_table(o.body_id, lo, table) and gap < self.near_tcp
            if held and (best is None or gap < best[0]):
                best = (gap, o.name)
        return (best is not None), (None if best is None else best[1])

    def _clear_of_table(self, body: int, lo: np.ndarray, table: float) -> bool:
        """More than ``table_clearance`` above the table top: by the bounding box where that says
        so, else by the body's own geometry (a turned object's box reaches below the object)."""
        if lo[2] > table + self.table_clearance:
            return True
        w = self.world
        return not p.getClosestPoints(body, w.table_id, self.table_clearance, physicsClientId=w.client)

    def attempt_target(self, ctx: Context) -> str | None:
        """The object the attempt went for: the one nearest the chosen grasp when PLAN passed it
        (a failed grasp may push its target away, and the nearest object afterwards is then a
        neighbour), else the one nearest it now."""
        return self._planned if self._planned is not None else self.target_object(ctx)

    def target_object(self, ctx: Context) -> str | None:
        if ctx.chosen is None or not self.world.objects:
            return None
        g = np.asarray(ctx.chosen.T_world_grasp, dtype=float)[:3, 3]
        d = []
        for o in self.world.objects:
            lo, hi = self.world.aabb(o.body_id)
            d.append((float(np.linalg.norm(np.clip(g, lo, hi) - g)), o.name))
        return min(d)[1]

    def after_attempt(self, ctx: Context | None = None) -> Tidied:
        """Remove objects that left the table top (in the bin, on the floor, off the edge)."""
        in_bin, off = [], []
        table = float(self.world.table_height)
        geo = self.world.config.world
        bx, by, bz = geo.bin_center  # bz: the bin's bottom, which may stand above the table
        x0, x1, y0, y1 = geo.table_extent
        for o in list(self.world.objects):
            lo, hi = self.world.aabb(o.body_id)
            c = (lo + hi) / 2.0
            in_bin_now = (
                abs(c[0] - bx) < geo.bin_size[0] / 2
                and abs(c[1] - by) < geo.bin_size[1] / 2
                and bz <= c[2]  # the centre: a tilted body's AABB reaches below the floor it rests on
                and hi[2] < bz + 0.3  # resting in it, not held above it
            )
            off_table = c[2] < table - 0.02 or not (x0 <= c[0] <= x1) or not (y0 <= c[1] <= y1)
            if in_bin_now or off_table:
                self.world.remove_object(o.body_id)
                (in_bin if in_bin_now else off).append(o.name)
        return Tidied(tuple(in_bin), tuple(off))

    def drop_outside_area(self) -> tuple[str, ...]:
        """Remove the objects whose centre lies outside the work area: a scene that settled with an
        object there (a cup rolled off the pile) hands the cell an object it was never asked to clear
        and its camera crop may not even hold, and the declutter rate counted it as left."""
        gone = []
        for o in list(self.world.objects):
            lo, hi = self.world.aabb(o.body_id)
            if not self._in_area_xy((lo + hi) / 2.0):
                self.world.remove_object(o.body_id)
                gone.append(o.name)
        return tuple(gone)

    def objects_in_area(self) -> int:
        table = float(self.world.table_height)
        n = 0
        for o in self.world.objects:
            lo, hi = self.world.aabb(o.body_id)
            if self._in_area_xy((lo + hi) / 2.0) and lo[2] > table - 0.02 and lo[2] < table + self.area_height:
                n += 1
        return n
