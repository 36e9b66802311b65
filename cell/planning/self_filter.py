"""The robot's own body as a region of the camera's cloud to leave out (a self filter): at the
joints it stands at, each collision geometry's box, grown by a margin, and the box that holds
both open fingers (the jaws' envelope: the planner models the fingers open, and closed fingers, or
what they hold, lie between them). A home pose in the camera's view put the gripper into the object
cloud, where it was sampled and scored as an object."""

from __future__ import annotations

import contextlib

import numpy as np
import pinocchio as pin

from cell.perception.fixtures import Region, cell_fixtures
from cell.planning.kinematics import Kinematics
from cell.planning.scene import _robot_geoms
from robots.types import FloatArray

_LOCAL: dict[tuple[str, tuple[int, ...]], tuple[np.ndarray, FloatArray, FloatArray, FloatArray]] = {}


def _local_boxes(kin: Kinematics) -> tuple[np.ndarray, FloatArray, FloatArray, FloatArray]:
    """Per geometry, and for the jaws' envelope (the box around every finger part, in their joint's
    frame): parent joint, placement (G x 4 x 4), box centre and half size in its frame."""
    key = (str(kin.urdf), tuple(kin.locked_joint_ids))  # as the scene's geometry cache: an id() is reused
    if key not in _LOCAL:
        geoms = _robot_geoms(kin)
        lo = np.stack([g.corners.min(axis=0) for g in geoms])
        hi = np.stack([g.corners.max(axis=0) for g in geoms])
        joints = [g.joint for g in geoms]
        placements = [g.placement for g in geoms]
        fingers = [g for g in geoms if g.finger]
        if fingers and len({g.joint for g in fingers}) == 1:
            corners = np.concatenate([g.corners @ g.placement[:3, :3].T + g.placement[:3, 3] for g in fingers])
            lo = np.vstack([lo, corners.min(axis=0)])
            hi = np.vstack([hi, corners.max(axis=0)])
            joints.append(fingers[0].joint)
            placements.append(np.eye(4))
        _LOCAL[key] = (np.array(joints), np.stack(placements), (lo + hi) / 2, (hi - lo) / 2)
    return _LOCAL[key]


class RobotBody:
    """The robot's geometry boxes at joints ``q``, those reaching into ``within`` (lower, upper
    corner: the camera's crop) only; ``contains`` as a perception region."""

    def __init__(
        self, kin: Kinematics, q: FloatArray, margin: float, within: tuple[FloatArray, FloatArray] | None = None
    ) -> None:
        q = np.asarray(q, dtype=float)
        if q.shape != (kin.model.nq,) or not np.all(np.isfinite(q)):
            raise ValueError(f"joint positions {q.tolist()} are not {kin.model.nq} finite values")
        joints, placements, centre, half = _local_boxes(kin)
        data = kin.model.createData()
        pin.forwardKinematics(kin.model, data, q)
        oMi = np.stack([m.homogeneous for m in data.oMi])
        T = kin.T_world_base @ (oMi[joints] @ placements)  # G x 4 x 4
        R = T[:, :3, :3]
        c = np.einsum("gij,gj->gi", R, centre) + T[:, :3, 3]
        h = half + margin
        reach = np.einsum("gij,gj->gi", np.abs(R), h)  # each box's world AABB half size
        keep = np.ones(len(c), dtype=bool)
        if within is not None:
            lo, hi = np.asarray(within[0], float), np.asarray(within[1], float)
            keep = np.all(c + reach >= lo, axis=1) & np.all(c - reach <= hi, axis=1)
        self.R, self.centre, self.half, self.reach = R[keep], c[keep], h[keep], reach[keep]

    def contains(self, points: FloatArray) -> np.ndarray:
        inside = np.zeros(len(points), dtype=bool)
        if len(self.centre) == 0 or len(points) == 0:
            return inside
        lo, hi = (self.centre - self.reach).min(axis=0), (self.centre + self.reach).max(axis=0)
        x, y, z = points[:, 0], points[:, 1], points[:, 2]
        sub = np.flatnonzero((z >= lo[2]) & (z <= hi[2]) & (y >= lo[1]) & (y <= hi[1]) & (x >= lo[0]) & (x <= hi[0]))
        if len(sub) == 0:
            return inside
        pts = points[sub]
        x, y, z = pts[:, 0], pts[:, 1], pts[:, 2]
        for R, c, h, r in zip(self.R, self.centre, self.half, self.reach, strict=True):
            # the box's world AABB first (most points are far), then the exact test on those;
            # element-wise: a small BLAS product spawns threads that fight other processes
            near = np.flatnonzero((np.abs(x - c[0]) <= r[0]) & (np.abs(y - c[1]) <= r[1]) & (np.abs(z - c[2]) <= r[2]))
            if len(near) == 0:
                continue
            d = pts[near] - c
            ok = np.ones(len(near), dtype=bool)
            for k in range(3):
                ok &= np.abs(d[:, 0] * R[0, k] + d[:, 1] * R[1, k] + d[:, 2] * R[2, k]) <= h[k]
            inside[sub[near[ok]]] = True
        return inside


def not_objects(config: object, kin: Kinematics, q: FloatArray | None) -> tuple[Region, ...]:
    """What a cell's perception leaves out of the cloud: the bin (``cell_fixtures``) and, with
    ``perception.remove_robot``, the robot at joints ``q`` (None, or not finite: the robot stays
    in; the pre-motion checks refuse such a reading)."""
    regions = cell_fixtures(config)
    p = config.perception  # type: ignore[attr-defined]
    if p.remove_robot and q is not None:
        with contextlib.suppress(ValueError):
            regions += (RobotBody(kin, q, p.robot_margin, within=(p.crop_min, p.crop_max)),)
    return regions
