"""Grasp sampling on object meshes (paper Section IV-A, "Sampling").

A contact pair: p1 drawn uniformly by area; p2 where a ray from p1 along its inward normal
leaves the mesh. The closing axis y runs p1 -> p2, the grasp centre (p1 + p2)/2 is the TCP (pad
centre), the approach x is drawn at an angle in [0, pi/2) about y from a reference direction
that is itself drawn at random per pair (so that the approaches of many pairs cover the circle).
The grasp frame is the paper's (cell.grasping.hand): origin at the hand bottom, i.e. the centre
minus a contact depth along x (drawn along the pads; the TCP depth ``tcp_offset`` by default),
so cell.grasping.crop.grasp_crop applies to it directly. The ray from p1 may be tilted off the
normal within a cone, so that the pairs cover all friction levels (along the normal, convex
shapes give only perfect pairs).

Rejected: width above the stroke; a hand (palm + open fingers, python-fcl boxes) that hits
the mesh anywhere on its approach path or at the grasp pose; jaws whose closing sweep meets the
mesh more than ``closing_clearance`` before the sampled contacts (then they would touch
elsewhere first); hand boxes lying inside the mesh (a BVH test sees surfaces only). The closing
sweep is by default the jaws' line of action (a 2 mm bar at the contacts), not the whole flat
pad: a pad sweep rejects every contact whose normal is off the closing line on a flat face, so
only perfect grasps would remain and the labels would lose their range.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import fcl
import numpy as np

from cell.dataset.mesh import MeshQuery
from cell.grasping.hand import HandGeometry
from robots.types import FloatArray


@dataclass
class Candidates:
    """N candidate grasps (arrays over the first axis) in the object (mesh) frame."""

    p1: FloatArray
    p2: FloatArray
    n1: FloatArray  # outward normals
    n2: FloatArray
    T: FloatArray  # (N, 4, 4) grasp frames (paper frame, origin at the hand bottom)
    width: FloatArray  # contact distance

    def __len__(self) -> int:
        return int(len(self.width))

    def take(self, idx: np.ndarray) -> Candidates:
        return Candidates(self.p1[idx], self.p2[idx], self.n1[idx], self.n2[idx], self.T[idx], self.width[idx])


def sample_contact_pairs(
    query: MeshQuery,
    n: int,
    rng: np.random.Generator,
    hand: HandGeometry,
    cone_deg: float = 0.0,
    min_width: float = 0.001,
    tilt_bands_deg: list[float] | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Up to n pairs (p1, p2, n1, n2) whose distance fits the stroke. The ray from p1 runs
    along its inward normal tilted by an angle drawn uniformly in [0, cone_deg] (0: along the
    normal), so that the pairs span the friction levels of the sweep, not only perfect ones."""
    p1, f1 = query.sample_surface(n, rng)
    n1 = query.normals[f1]
    d = -n1
    if cone_deg > 0:
        if tilt_bands_deg is None:
            tilt = np.deg2rad(rng.uniform(0.0, cone_deg, size=n))
        else:
            # stratified: a band drawn uniformly, then an angle within it, so that narrow
            # friction levels (0.45, 0.5: 2.4 degrees each) get as many pairs as wide ones
            edges = np.clip(np.asarray(tilt_bands_deg, float), 0.0, cone_deg)
            band = rng.integers(0, len(edges) - 1, size=n)
            tilt = np.deg2rad(rng.uniform(edges[band], edges[band + 1]))
        axis = np.cross(d, rng.normal(size=(n, 3)))
        axis /= np.maximum(np.linalg.norm(axis, axis=1, keepdims=True), 1e-12)
        perp = np.cross(axis, d)  # unit, perpendicular to d
        d = np.cos(tilt)[:, None] * d + np.sin(tilt)[:, None] * perp
    step = 1e-4  # start just inside the surface so the ray does not re-hit its own face
    t, f2 = query.cast(p1 + step * d, d)
    width = t + step
    ok = (f2 >= 0) & np.isfinite(width) & (width <= hand.max_width) & (width >= min_width)
    p1, d, width = p1[ok], d[ok], width[ok]
    return p1, p1 + width[:, None] * d, n1[ok], query.normals[f2[ok]]


def grasp_frames(p1: FloatArray, p2: FloatArray, angle: FloatArray, ref: FloatArray, depth: FloatArray) -> FloatArray:
    """(N, 4, 4) paper-frame grasp poses: y along p1 -> p2, x the approach at ``angle`` about y
    from ``ref`` (projected perpendicular to y), origin ``depth`` behind the centre along x."""
    y = p2 - p1
    y /= np.linalg.norm(y, axis=1, keepdims=True)
    r = ref - np.sum(ref * y, axis=1, keepdims=True) * y
    r /= np.linalg.norm(r, axis=1, keepdims=True)
    s = np.cross(y, r)
    x = np.cos(angle)[:, None] * r + np.sin(angle)[:, None] * s
    z = np.cross(x, y)
    T = np.tile(np.eye(4), (len(p1), 1, 1))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2] = x, y, z
    T[:, :3, 3] = 0.5 * (p1 + p2) - np.asarray(depth, float).reshape(-1, 1) * x
    return T


def sample_candidates(
    query: MeshQuery,
    n_pairs: int,
    angles_per_pair: int,
    rng: np.random.Generator,
    hand: HandGeometry,
    *,
    cone_deg: float = 0.0,
    contact_depth: tuple[float, float] | None = None,
    gammas: tuple[float, ...] | None = None,
) -> Candidates:
    """Candidates from n_pairs contact pairs x angles_per_pair approach angles. The contacts sit
    at a depth along the pads drawn in ``contact_depth`` (default: at the TCP, tcp_offset).
    With ``gammas`` the ray tilts are stratified over the friction-cone bands of the sweep."""
    bands = None
    if gammas is not None:
        bands = [0.0, *np.rad2deg(np.arctan(np.asarray(gammas, float))).tolist(), cone_deg]
    p1, p2, n1, n2 = sample_contact_pairs(query, n_pairs, rng, hand, cone_deg, tilt_bands_deg=bands)
    m = len(p1)
    rep = np.repeat(np.arange(m), angles_per_pair)
    ref = np.repeat(rng.normal(size=(m, 3)), angles_per_pair, axis=0)
    angle = rng.uniform(0.0, 0.5 * np.pi, size=len(rep))
    lo, hi = contact_depth if contact_depth is not None else (hand.tcp_offset, hand.tcp_offset)
    depth = rng.uniform(lo, hi, size=len(rep))
    T = grasp_frames(p1[rep], p2[rep], angle, ref, depth)
    width = np.linalg.norm(p2 - p1, axis=1)[rep]
    return Candidates(p1[rep], p2[rep], n1[rep], n2[rep], T, width)


def _box(size: tuple[float, float, float], centre: tuple[float, float, float]) -> tuple[fcl.Box, FloatArray]:
    T = np.eye(4)
    T[:3, 3] = centre
    return fcl.Box(*size), T


class HandCollision:
    """The hand as fcl boxes in the grasp frame, tested against one mesh's BVH."""

    def __init__(self, query: MeshQuery, hand: HandGeometry) -> None:
        self.hand = hand
        self.query = query
        mesh = query.mesh
        bvh = fcl.BVHModel()
        bvh.beginModel(len(mesh.vertices), len(mesh.faces))
        bvh.addSubModel(np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int32))
        bvh.endModel()
        self._mesh_obj = fcl.CollisionObject(bvh, fcl.Transform())
        self._req = fcl.CollisionRequest()

    def _open_boxes(self) -> list[tuple[fcl.Box, FloatArray]]:
        h = self.hand
        yc = 0.5 * h.max_width + 0.5 * h.finger_thickness
        fs = (h.finger_length, h.finger_thickness, h.finger_width)
        return [
            _box((h.palm_depth, h.palm_width, h.palm_height), (-0.5 * h.palm_depth, 0.0, 0.0)),
            _box(fs, (0.5 * h.finger_length, -yc, 0.0)),
            _box(fs, (0.5 * h.finger_length, yc, 0.0)),
        ]

    def _sweep_boxes(
        self, width: float, clearance: float, depth: float, line_radius: float | None
    ) -> list[tuple[fcl.Box, FloatArray]]:
        """The volume each pad crosses while closing from full stroke to ``width`` + clearance:
        the whole pad, or (``line_radius`` set) a thin bar around the closing line at the
        contact depth (the jaw line of action, as dex-net closes its fingers)."""
        h = self.hand
        lo = 0.5 * width + clearance
        hi = 0.5 * h.max_width
        if hi - lo <= 1e-5:
            return []
        mid = 0.5 * (lo + hi)
        if line_radius is None:
            size, x = (h.finger_length, hi - lo, h.finger_width), 0.5 * h.finger_length
        else:
            size, x = (2 * line_radius, hi - lo, 2 * line_radius), depth
        return [_box(size, (x, -mid, 0.0)), _box(size, (x, mid, 0.0))]

    def _hits(self, boxes: list[tuple[fcl.Box, FloatArray]], T: FloatArray) -> bool:
        for shape, T_gb in boxes:
            Tw = T @ T_gb
            obj = fcl.CollisionObject(shape, fcl.Transform(Tw[:3, :3], Tw[:3, 3]))
            if fcl.collide(obj, self._mesh_obj, self._req, fcl.CollisionResult()) > 0:
                return True
        return False

    def _boxes_inside(self, boxes: list[tuple[fcl.Box, FloatArray]], T: FloatArray) -> bool:
        centres = np.array([(T @ T_gb)[:3, 3] for _, T_gb in boxes])
        return bool(self.query.inside(centres).any())

    def collides(
        self,
        T: FloatArray,
        width: float,
        approach_distance: float,
        steps: int,
        clearance: float,
        *,
        depth: float | None = None,
        line_radius: float | None = 0.001,
    ) -> bool:
        """True when the open hand hits the mesh on its way in along x or at the pose, or the
        closing jaws meet the mesh before the contacts (see _sweep_boxes; ``depth`` = grasp-frame
        x of the contacts, default the TCP)."""
        boxes = self._open_boxes()
        if self._boxes_inside(boxes, T):
            return True
        for s in np.linspace(approach_distance, 0.0, steps + 1):
            Ts = T.copy()
            Ts[:3, 3] -= s * T[:3, 0]
            if self._hits(boxes, Ts):
                return True
        d = self.hand.tcp_offset if depth is None else depth
        return self._hits(self._sweep_boxes(width, clearance, d, line_radius), T)


def select_balanced(
    levels: np.ndarray, n_levels: int, k: int, accept: Callable[[int], bool], rng: np.random.Generator
) -> list[int]:
    """Up to k accepted candidate indices, as evenly spread over the Q_fc levels as the
    candidates allow: the next candidate always comes from the level with the fewest accepted
    grasps that still has untried candidates (each level tried in random order)."""
    queues = [list(rng.permutation(np.flatnonzero(levels == lv))) for lv in range(n_levels)]
    counts = [0] * n_levels
    chosen: list[int] = []
    while len(chosen) < k:
        open_levels = [lv for lv in range(n_levels) if queues[lv]]
        if not open_levels:
            break
        lv = min(open_levels, key=lambda i: (counts[i], i))
        idx = int(queues[lv].pop())
        if accept(idx):
            chosen.append(idx)
            counts[lv] += 1
    return chosen
