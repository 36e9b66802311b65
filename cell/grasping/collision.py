"""Exact collision check of the hand (two finger boxes + palm box) against a point cloud and a
support plane, vectorised with numpy; reusable by the planner.

The hand is open at ``width`` (default: full stroke). Points between the fingers (the closing
area) are what the hand grasps and never count as collisions. A point on a box face collides.
The plane collides when any box corner lies less than ``plane_margin`` above it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from cell.grasping import box_query
from cell.grasping.box_query import PointGrid
from cell.grasping.hand import ROBOTIQ_2F85, HandGeometry
from cell.types import PlaneModel
from robots.types import FloatArray


@dataclass(frozen=True)
class Box:
    name: str
    lo: FloatArray  # grasp frame
    hi: FloatArray

    def corners(self) -> FloatArray:
        g = np.array(np.meshgrid([0, 1], [0, 1], [0, 1], indexing="ij")).reshape(3, -1).T
        return self.lo + g * (self.hi - self.lo)


def hand_boxes(hand: HandGeometry, width: float | None = None) -> list[Box]:
    """The hand's collision boxes in the grasp frame: left finger, right finger, palm."""
    w = hand.max_width if width is None else width
    L, t, fw = hand.finger_length, hand.finger_thickness, hand.finger_width
    return [
        Box("finger_left", np.array([0.0, -w / 2 - t, -fw / 2]), np.array([L, -w / 2, fw / 2])),
        Box("finger_right", np.array([0.0, w / 2, -fw / 2]), np.array([L, w / 2 + t, fw / 2])),
        Box(
            "palm",
            np.array([-hand.palm_depth, -hand.palm_width / 2, -hand.palm_height / 2]),
            np.array([0.0, hand.palm_width / 2, hand.palm_height / 2]),
        ),
    ]


def _point_hits(pg: FloatArray, hand: HandGeometry, w: float) -> np.ndarray:
    """Mask of grasp-frame points inside a finger or the palm (the closing area excluded)."""
    x, y, z = pg[..., 0], pg[..., 1], pg[..., 2]
    ay, az = np.abs(y), np.abs(z)
    L, t = hand.finger_length, hand.finger_thickness
    finger = (x >= 0.0) & (x <= L) & (ay > w / 2) & (ay <= w / 2 + t) & (az <= hand.finger_width / 2)
    palm = (x >= -hand.palm_depth) & (x < 0.0) & (ay <= hand.palm_width / 2) & (az <= hand.palm_height / 2)
    return finger | palm


def closing_mask(pg: FloatArray, hand: HandGeometry, w: float) -> np.ndarray:
    """Grasp-frame points between the fingers (the same box as ``cell.grasping.crop``)."""
    return (
        (pg[:, 0] >= 0.0)
        & (pg[:, 0] <= hand.finger_length)
        & (np.abs(pg[:, 1]) <= w / 2)
        & (np.abs(pg[:, 2]) <= hand.finger_width / 2)
    )


class HandCollisionChecker:
    """Hand-vs-scene checks for grasp poses ``T_world_grasp`` (paper frame)."""

    def __init__(
        self,
        points: FloatArray,
        hand: HandGeometry = ROBOTIQ_2F85,
        plane: PlaneModel | None = None,
        *,
        plane_margin: float = 0.0,
    ) -> None:
        self.points = np.asarray(points, dtype=float).reshape(-1, 3)
        self.hand = hand
        self.plane = plane
        self.plane_margin = plane_margin
        self._tree = cKDTree(self.points) if len(self.points) else None
        self._grid: PointGrid | None = None  # built at the first batched query (box_query)
        self._corners: dict[float, FloatArray] = {}

    def corners(self, width: float | None = None) -> FloatArray:
        """The hand boxes' 24 corners in the grasp frame (cached per width)."""
        w = self.hand.max_width if width is None else float(width)
        if w not in self._corners:
            self._corners[w] = np.vstack([b.corners() for b in hand_boxes(self.hand, w)])
        return self._corners[w]

    # --- geometry -------------------------------------------------------------------------
    def _extent(self, w: float) -> tuple[FloatArray, FloatArray]:
        h = self.hand
        half_y = max(h.palm_width / 2, w / 2 + h.finger_thickness)
        half_z = max(h.palm_height / 2, h.finger_width / 2)
        return np.array([-h.palm_depth, -half_y, -half_z]), np.array([h.finger_length, half_y, half_z])

    def _near(self, T: FloatArray, w: float, back: float = 0.0) -> FloatArray:
        """Cloud points in grasp-frame coordinates that may touch the hand (pulled back <= back)."""
        if self._tree is None:
            return np.zeros((0, 3))
        lo, hi = self._extent(w)
        lo = lo - np.array([back, 0.0, 0.0])
        centre_g = 0.5 * (lo + hi)
        radius = float(np.linalg.norm(0.5 * (hi - lo))) + 1e-9
        centre_w = T[:3, :3] @ centre_g + T[:3, 3]
        idx = self._tree.query_ball_point(centre_w, radius)
        return (self.points[idx] - T[:3, 3]) @ T[:3, :3]

    def plane_clearance(self, T: FloatArray, width: float | None = None) -> float:
        """Lowest hand corner's height above the plane (inf without a plane)."""
        return float(self.plane_clearances(np.asarray(T)[None], width)[0])

    # --- queries --------------------------------------------------------------------------
    def collides_with_cloud(self, T: FloatArray, width: float | None = None) -> bool:
        w = self.hand.max_width if width is None else width
        return bool(np.any(_point_hits(self._near(T, w), self.hand, w)))

    def collides(self, T: FloatArray, width: float | None = None) -> bool:
        return self.plane_clearance(T, width) < self.plane_margin or self.collides_with_cloud(T, width)

    def _gather_indices(
        self, Ts: FloatArray, boxes: list[Box], splits: list[tuple[int, int, int]], unique: bool = False
    ) -> tuple[np.ndarray, np.ndarray]:
        """(pose index, cloud index) pairs of the points that may lie in ``boxes``.

        Each box is cut into ``splits`` cells and each cell's bounding ball queried (one batched
        tree query): much fewer points come back than from one ball around the whole hand.
        ``unique`` drops the repeats where cells' balls overlap and sorts the pairs (pose-major, then by
        cloud index); without it they come in no particular order."""
        M = len(Ts)
        if self._tree is None or M == 0:
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        finite = np.flatnonzero(np.all(np.isfinite(Ts.reshape(M, 16)), axis=1))  # a non-finite pose holds nothing
        Ts = Ts[finite]
        if len(Ts) == 0:
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        if box_query.compiled():
            if self._grid is None:
                self._grid = PointGrid(self.points)
            pid, idx = self._grid.pairs(Ts, np.stack([b.lo for b in boxes]), np.stack([b.hi for b in boxes]))
        else:
            pid, idx = self._ball_pairs(Ts, boxes, splits)
        pid = finite[pid]
        if unique:
            n = len(self.points)
            key = np.sort(pid * n + idx)  # a sort beats np.unique's hashing here
            first = np.ones(len(key), dtype=bool)  # sized from key: an empty selection stays empty
            first[1:] = key[1:] != key[:-1]
            key = key[first]
            pid, idx = key // n, key % n
        return pid, idx

    def _ball_pairs(
        self, Ts: FloatArray, boxes: list[Box], splits: list[tuple[int, int, int]]
    ) -> tuple[np.ndarray, np.ndarray]:
        """``_gather_indices``'s superset without numba: each box cut into ``splits`` cells, the
        balls around the cells joined with the cloud's tree."""
        assert self._tree is not None
        centres, radius = [], 0.0
        for b, n in zip(boxes, splits, strict=True):
            e = (b.hi - b.lo) / np.asarray(n)
            grid = np.array(np.meshgrid(*[np.arange(k) for k in n], indexing="ij")).reshape(3, -1).T
            centres.append(b.lo + (grid + 0.5) * e)
            radius = max(radius, 0.5 * float(np.linalg.norm(e)))
        C = np.vstack(centres)
        cw = np.einsum("mij,cj->mci", Ts[:, :3, :3], C) + Ts[:, None, :3, 3]
        # the balls as a second tree, joined with the cloud's: the pairs come back as arrays (per-ball
        # Python lists from query_ball_point cost twice the time)
        balls = cKDTree(cw.reshape(-1, 3), balanced_tree=False, compact_nodes=False)
        pairs = self._tree.sparse_distance_matrix(balls, radius + 1e-9, output_type="ndarray")
        return pairs["j"].astype(np.int64) // len(C), pairs["i"].astype(np.int64)

    def _gather(
        self, Ts: FloatArray, boxes: list[Box], splits: list[tuple[int, int, int]], unique: bool = False
    ) -> tuple[np.ndarray, FloatArray]:
        """(pose index, grasp-frame coordinates) of the cloud points that may lie in ``boxes``."""
        pid, idx = self._gather_indices(Ts, boxes, splits, unique)
        pg = np.einsum("nji,nj->ni", Ts[pid, :3, :3], self.points[idx] - Ts[pid, :3, 3])
        return pid, pg

    def plane_clearances(self, Ts: FloatArray, width: float | None = None) -> FloatArray:
        """Lowest hand corner's height above the plane per pose (inf without a plane)."""
        Ts = np.asarray(Ts, dtype=float).reshape(-1, 4, 4)
        if self.plane is None:
            return np.full(len(Ts), np.inf)
        cw = np.einsum("mij,cj->mci", Ts[:, :3, :3], self.corners(width)) + Ts[:, None, :3, 3]
        if len(Ts) == 0:  # no poses: reshape(0, -1) is ambiguous
            return np.zeros(0)
        return self.plane.signed_distance(cw.reshape(-1, 3)).reshape(len(Ts), -1).min(axis=1)

    def collisions(self, Ts: FloatArray, width: float | None = None) -> np.ndarray:
        """Collision flag per pose (M x 4 x 4)."""
        return self.collisions_and_shift(Ts, width)[0]

    def collisions_and_shift(self, Ts: FloatArray, width: float | None = None) -> tuple[np.ndarray, FloatArray]:
        """(collision flag, a lower bound on the pull-back that could free it) per pose. The bound
        counts the cloud points hit now (a finger point at x needs a shift past L - x, a palm point
        one past -x); 0 for free poses. Pulling back less can never free the pose."""
        Ts = np.asarray(Ts, dtype=float).reshape(-1, 4, 4)
        w = self.hand.max_width if width is None else width
        hit = self.plane_clearances(Ts, w) < self.plane_margin
        broken = ~np.all(np.isfinite(Ts.reshape(len(Ts), 16)), axis=1)  # no pose: never free
        hit |= broken
        pid, pg = self._gather(Ts, hand_boxes(self.hand, w), [(1, 1, 1), (1, 1, 1), (3, 4, 2)])
        hits = _point_hits(pg, self.hand, w)
        hit |= np.bincount(pid[hits], minlength=len(Ts)) > 0
        need = np.zeros(len(Ts))
        if np.any(hits):
            x = pg[hits, 0]
            np.maximum.at(need, pid[hits], np.where(x >= 0.0, self.hand.finger_length - x, -x))
        need[broken] = np.inf  # no pull-back frees it
        return hit, need

    def _closing_box(self, w: float, beyond: float = 0.0) -> Box:
        h = self.hand
        return Box(
            "closing",
            np.array([0.0, -w / 2, -h.finger_width / 2]),
            np.array([h.finger_length + beyond, w / 2, h.finger_width / 2]),
        )

    def closing_candidate_pairs(
        self, Ts: FloatArray, width: float | None = None, beyond: float = 0.0
    ) -> tuple[np.ndarray, np.ndarray]:
        """(pose index, cloud index) of the cloud points that may lie in each pose's closing area,
        or ``beyond`` further along the approach past the fingertips (a superset: filter with
        ``cell.grasping.crop``); pose-major, each pose's cloud indices sorted."""
        Ts = np.asarray(Ts, dtype=float).reshape(-1, 4, 4)
        w = self.hand.max_width if width is None else width
        return self._gather_indices(Ts, [self._closing_box(w, beyond)], [(1, 3, 1)], unique=True)

    def closing_counts(self, Ts: FloatArray, width: float | None = None) -> np.ndarray:
        """Number of cloud points in the closing area per pose."""
        Ts = np.asarray(Ts, dtype=float).reshape(-1, 4, 4)
        h = self.hand
        w = h.max_width if width is None else width
        pid, pg = self._gather(Ts, [self._closing_box(w)], [(1, 3, 1)], unique=True)
        return np.bincount(pid[closing_mask(pg, h, w)], minlength=len(Ts)).astype(np.int64)

    def points_in_closing_area(self, T: FloatArray, width: float | None = None) -> int:
        return int(self.closing_counts(T[None], width)[0])

    def pull_back(self, T: FloatArray, max_distance: float, width: float | None = None) -> float | None:
        """Smallest shift d >= 0 along -approach that makes the hand collision-free (cloud and
        plane), or None when none up to ``max_distance`` exists. Exact: every cloud point forbids
        an interval of d, the plane a half-line."""
        h = self.hand
        w = h.max_width if width is None else width
        pg = self._near(T, w, back=max_distance)
        x, ay, az = pg[:, 0], np.abs(pg[:, 1]), np.abs(pg[:, 2])
        in_finger = (ay > w / 2) & (ay <= w / 2 + h.finger_thickness) & (az <= h.finger_width / 2)
        in_palm = (ay <= h.palm_width / 2) & (az <= h.palm_height / 2)
        # shifted by d the fingers span [-d, L - d] and the palm [-d - D, -d)
        lo = np.concatenate([-x[in_finger], -x[in_palm] - h.palm_depth])
        hi = np.concatenate([h.finger_length - x[in_finger], -x[in_palm]])
        closed_hi = np.concatenate([np.ones(in_finger.sum(), bool), np.zeros(in_palm.sum(), bool)])
        d_min = 0.0
        if self.plane is not None:
            dist = self.plane.signed_distance(self.corners(w) @ T[:3, :3].T + T[:3, 3])
            rate = -float(T[:3, 0] @ self.plane.normal)  # d(distance)/d(shift)
            need = self.plane_margin - dist  # distance must rise by this much
            if np.any(need > 0):
                if rate <= 1e-12:
                    return None
                d_min = float(np.max(need[need > 0]) / rate) + 1e-9
        cands = np.concatenate([[d_min], hi[hi >= d_min] + 1e-9])
        cands = np.sort(cands[cands <= max_distance])
        for d in cands:  # few candidates: the first one outside every interval wins
            inside = (d >= lo) & np.where(closed_hi, d <= hi, d < hi)
            if not np.any(inside):
                return float(d)
        return None
