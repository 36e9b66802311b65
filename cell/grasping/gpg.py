"""GPG grasp candidates (ten Pas & Platt) with the PointNetGPD paper's support-surface changes.

For each sample point: a local frame from its neighbourhood (normal = dominant eigenvector of the
normals' covariance, curvature axis = the least one), hands rotated over a grid of angles about
the curvature axis and slid along the closing axis; each hand is pushed forward along the approach
until it touches the cloud; placements that start free and hold enough points between the fingers
are kept (the middle one of the longest free run per angle, as GPG does).

The paper's changes (each a switch in ``SamplingConfig``):
1. sample points within ``support_distance`` of the support plane are discarded;
2. grasps approaching from below the support surface (approach . n > ``max_approach_up``) are removed;
   (the cell's own rule, not the paper's: so are those more than ``max_approach_tilt_deg`` off
   straight down onto it)
3. a grasp that collides (with the support plane) is pulled back along -approach until it is free,
   and kept only if the closing area still holds points.
Every kept grasp passes the exact ``HandCollisionChecker`` and carries the scoring crop. Given the
depth views, a grasp whose finger would go where no view looked through is dropped too.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from cell.config.perception import SamplingConfig
from cell.executor.threads import capped, pool
from cell.grasping.collision import HandCollisionChecker
from cell.grasping.crop import closing_area_mask, resample_many, to_grasp_frame
from cell.grasping.frames import rotation_from_axes
from cell.grasping.hand import HandGeometry
from cell.grasping.push_kernel import push_all, push_grid
from cell.grasping.visibility import closing_gap_fractions, seen_finger_fractions
from cell.types import DepthView, Grasp, PlaneModel, PointCloud
from robots.types import FloatArray


def local_frames(
    points: FloatArray,
    normals: FloatArray,
    sample_idx: np.ndarray,
    radius: float,
    max_nn: int,
    tree: cKDTree | None = None,
) -> tuple[FloatArray, FloatArray]:
    """(normal, curvature axis) per sample from the eigen-decomposition of the neighbourhood's
    normal covariance. The normal keeps the sign of the point's own (camera-facing) normal."""
    tree = cKDTree(points) if tree is None else tree
    k = min(max_nn, len(points))
    dist, nn = tree.query(points[sample_idx], k=k, distance_upper_bound=radius)
    nn = np.asarray(nn).reshape(len(sample_idx), -1)  # k = 1 gives flat arrays
    dist = np.asarray(dist).reshape(len(sample_idx), -1)
    padded = np.vstack([normals, np.zeros((1, 3))])  # missing neighbours index len(points)
    nbr = padded[np.where(np.isfinite(dist), nn, len(points))]  # S x k x 3
    cov = np.einsum("ski,skj->sij", nbr, nbr)
    _, vecs = np.linalg.eigh(cov)  # ascending eigenvalues
    normal = vecs[:, :, 2]
    axis = vecs[:, :, 0]
    flip = np.sum(normal * normals[sample_idx], axis=1) < 0.0
    normal[flip] *= -1.0
    return normal, axis


def voxel_downsample(points: FloatArray, normals: FloatArray, voxel: float) -> tuple[FloatArray, FloatArray]:
    """Centroid (and renormalised mean normal) per occupied voxel, in a deterministic order."""
    if voxel <= 0.0 or len(points) == 0:
        return points, normals
    keys = np.floor(points / voxel).astype(np.int64)
    keys -= keys.min(axis=0)
    span = keys.max(axis=0) + 1
    flat = (keys[:, 0] * span[1] + keys[:, 1]) * span[2] + keys[:, 2]  # one int per voxel: a 1-D sort
    _, inv, counts = np.unique(flat, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    m = len(counts)
    p = np.stack([np.bincount(inv, weights=points[:, i], minlength=m) for i in range(3)], axis=1)
    n = np.stack([np.bincount(inv, weights=normals[:, i], minlength=m) for i in range(3)], axis=1)
    p /= counts[:, None]
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    return p, n


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """Row-wise cross product (np.cross is slow on small inputs)."""
    return np.stack(
        [
            a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
            a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
        ],
        axis=-1,
    )


def _longest_run_middle(valid: np.ndarray) -> np.ndarray:
    """Per row of a boolean (R x K) array: index of the middle of the (first) longest True run,
    -1 if none. Vectorised over rows; K is small."""
    R, K = valid.shape
    run = np.zeros((R, K), dtype=np.int64)
    prev = np.zeros(R, dtype=np.int64)
    for k in range(K):
        prev = (prev + 1) * valid[:, k]
        run[:, k] = prev
    end = np.argmax(run, axis=1)  # the first run of the greatest length ends here
    length = run[np.arange(R), end]
    return np.where(length > 0, end - length + 1 + (length - 1) // 2, -1)


@dataclass(frozen=True)
class _Search:
    """The hand search's fixed geometry: the hand, the push's start, the grid of rotations and
    slides, and the region around a sample point that can touch the hand."""

    hand: HandGeometry
    b0: float  # hand bottom at the start of the push
    angles: np.ndarray
    slides: np.ndarray
    pad: float
    r_xy2: float
    half_z: float

    @classmethod
    def of(cls, hand: HandGeometry, cfg: SamplingConfig) -> _Search:
        w, L, t, fw = hand.max_width, hand.finger_length, hand.finger_thickness, hand.finger_width
        PW, PH = hand.palm_width, hand.palm_height
        b0 = -(L + cfg.start_back)
        angles = (
            np.linspace(-np.pi / 2, np.pi / 2, cfg.num_orientations, endpoint=False)
            if cfg.num_orientations > 1
            else np.zeros(1)
        )
        half_slide = max(w / 2 - 0.25 * w / 2, 0.0)
        slides = np.linspace(-half_slide, half_slide, cfg.num_slides) if cfg.num_slides > 1 else np.zeros(1)
        # the search looks at the region the fingers sweep, [b0, L] along the approach; the palm
        # (behind the hand bottom) is checked at the final pose by the exact checker
        pad = 0.5 * cfg.search_voxel
        r_xy2 = max(abs(b0), L + pad) ** 2 + (half_slide + max(PW / 2, w / 2 + t) + pad) ** 2
        half_z = max(PH, fw) / 2 + pad
        return cls(hand, b0, angles, slides, pad, r_xy2, half_z)


def sample_grasps(
    cloud: PointCloud,
    plane: PlaneModel | None,
    hand: HandGeometry,
    cfg: SamplingConfig,
    rng: np.random.Generator,
    *,
    crop_cloud: PointCloud | None = None,
    timings: dict[str, float] | None = None,
    stats: dict[str, int] | None = None,
    views: Sequence[DepthView] = (),
) -> list[Grasp]:
    """Collision-free grasp candidates on ``cloud`` (objects only, normals toward the camera).

    ``plane`` is the support surface (None: no support changes, no plane collision).
    ``crop_cloud`` supplies the scoring crop (default: ``cloud``). ``timings`` / ``stats``
    (optional dicts) receive seconds per stage and counts. With the depth ``views`` the cloud
    came from, a candidate whose finger would go where no view looked through is dropped
    (``min_seen_finger_face``; ``cell.grasping.visibility``): without them, no such check."""
    t_start = time.perf_counter()
    timings = {} if timings is None else timings
    stats = {} if stats is None else stats
    pts = np.asarray(cloud.points, dtype=float)
    if len(pts) == 0:
        return []
    if cloud.normals is None:
        raise ValueError("sample_grasps needs a cloud with normals (cell.perception gives them)")
    normals = np.asarray(cloud.normals, dtype=float)
    fine_pts = pts
    pts, normals = voxel_downsample(pts, normals, cfg.search_voxel)
    tree = cKDTree(pts)
    sample_idx = _sample_points(pts, plane, cfg, rng, stats)  # change 1
    if sample_idx is None:
        return []
    normal, axis = local_frames(pts, normals, sample_idx, cfg.frame_radius, cfg.frame_max_nn, tree)
    hyps = _hand_search(pts, sample_idx, normal, axis, plane, _Search.of(hand, cfg), cfg, stats)  # change 2
    timings["sampling"] = time.perf_counter() - t_start

    t_col = time.perf_counter()
    # the exact check (and the closing-area count after a pull-back) uses the cloud as given
    checker = HandCollisionChecker(fine_pts, hand, plane, plane_margin=cfg.plane_margin)
    search = _Search.of(hand, cfg)
    kept = _exact_check(hyps, pts, sample_idx, normal, axis, plane, checker, search.b0, cfg, stats)  # change 3
    kept = _seen_free_fingers(kept, views, hand, cfg, stats)
    timings["collision"] = time.perf_counter() - t_col

    t_crop = time.perf_counter()
    grasps = _with_crops(kept, fine_pts, crop_cloud, checker, hand, cfg, rng, stats, views)
    timings["crop"] = time.perf_counter() - t_crop
    return grasps


def _sample_points(
    pts: FloatArray, plane: PlaneModel | None, cfg: SamplingConfig, rng: np.random.Generator, stats: dict[str, int]
) -> np.ndarray | None:
    """Indices of the sample points, sorted; points near the support are not eligible (change 1)."""
    eligible = np.arange(len(pts))
    if plane is not None and cfg.discard_near_support:
        eligible = eligible[plane.signed_distance(pts) >= cfg.support_distance]
    stats["eligible_points"] = len(eligible)
    if len(eligible) == 0:
        return None
    n_s = min(cfg.num_samples, len(eligible))
    return np.sort(rng.choice(eligible, size=n_s, replace=False))


def _hand_search(
    pts: FloatArray,
    sample_idx: np.ndarray,
    normal: FloatArray,
    axis: FloatArray,
    plane: PlaneModel | None,
    search: _Search,
    cfg: SamplingConfig,
    stats: dict[str, int],
) -> list[tuple[int, float, float, float, int]]:
    """Per sample: hands rotated about the curvature axis and slid along the closing axis, each
    pushed along the approach until it touches the cloud; the middle of the longest free run per
    angle is kept as (sample, angle, slide, bottom, points between the fingers). Approaches from
    below the support are dropped before any work (change 2)."""
    angles = search.angles
    ca, sa = np.cos(angles), np.sin(angles)
    jobs: list[tuple[int, np.ndarray, FloatArray, FloatArray, FloatArray]] = []
    n_below = n_steep = 0
    below = cfg.max_approach_up if cfg.reject_from_below else np.inf
    steep = -np.cos(np.deg2rad(cfg.max_approach_tilt_deg)) if cfg.max_approach_tilt_deg < 180.0 else np.inf
    for si in range(len(sample_idx)):
        x0 = -normal[si]
        z0 = axis[si]
        y0 = _cross(z0, x0)  # = n x a: closing axis of the unrotated hand
        if plane is not None and (np.isfinite(below) or np.isfinite(steep)):
            # approach of each rotated hand: c x0 + s y0
            up = ca * (x0 @ plane.normal) + sa * (y0 @ plane.normal)
            ok_below = up <= below
            ok_angle = ok_below & (up <= steep)
            n_below += int(np.count_nonzero(~ok_below))
            n_steep += int(np.count_nonzero(ok_below & ~ok_angle))
        else:
            ok_angle = np.ones(len(angles), dtype=bool)
        if ok_angle.any():
            jobs.append((si, np.flatnonzero(ok_angle), x0, y0, z0))

    if push_grid is not None and push_all is not None and jobs:  # compiled: all samples in one call
        pushed = _push_batched(pts, sample_idx, jobs, ca, sa, search, cfg)
    else:
        pushed = [
            (si, a_ok, *_push(pts - pts[sample_idx[si]], x0, y0, z0, ca[a_ok], sa[a_ok], search, cfg))
            for si, a_ok, x0, y0, z0 in jobs
        ]
    n_tried = sum(p[-1].size for p in pushed)
    hyps = _picked(pushed, angles, search.slides)
    stats["hypotheses"] = n_tried
    stats["from_below_removed"] = n_below
    stats["too_steep_removed"] = n_steep
    stats["pushed"] = len(hyps)
    return hyps


def _picked(
    pushed: list[tuple[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]], angles: np.ndarray, slides: np.ndarray
) -> list[tuple[int, float, float, float, int]]:
    """The middle of the longest free run per (sample, angle) row as a hypothesis; the runs of all
    samples' rows are found at once."""
    hyps: list[tuple[int, float, float, float, int]] = []
    if not pushed:
        return hyps
    picks = _longest_run_middle(np.vstack([v for *_, v in pushed]))
    row = 0
    for si, a_ok, bottom, n_in, _valid in pushed:
        for j, k in enumerate(picks[row : row + len(a_ok)].tolist()):
            if k >= 0:
                hyps.append((si, float(angles[a_ok[j]]), float(slides[k]), float(bottom[j, k]), int(n_in[j, k])))
        row += len(a_ok)
    return hyps


def _push(
    d: FloatArray,
    x0: FloatArray,
    y0: FloatArray,
    z0: FloatArray,
    ca: np.ndarray,
    sa: np.ndarray,
    search: _Search,
    cfg: SamplingConfig,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For the points ``d`` around one sample (relative to it) and the hand rotations (ca, sa) x
    slides: how far each hand bottom may advance (O x K), the points then between the fingers,
    and which placements start free and hold enough points."""
    b0, fw = search.b0, search.hand.finger_width
    wz, u, v = _dot3(d, z0), _dot3(d, x0), _dot3(d, y0)
    near = (np.abs(wz) <= search.half_z) & (u * u + v * v <= search.r_xy2)
    u, v, wz = u[near], v[near], wz[near]
    # float32 from here on: the (angle x slide x point) arrays are the sampler's main cost
    ca32, sa32 = ca.astype(np.float32), sa.astype(np.float32)
    u32, v32 = u.astype(np.float32), v.astype(np.float32)
    X = ca32[:, None] * u32 + sa32[:, None] * v32  # O x M
    Y = -sa32[:, None] * u32 + ca32[:, None] * v32
    az = np.abs(wz)
    zf = az <= fw / 2  # in the fingers' slab (else only the palm's)
    bottom, n_in = _push_numpy(X, Y, az, zf, search, cfg)  # the numpy path: compiled, all go through _push_batched
    valid = (bottom >= b0) & (n_in >= cfg.min_points_in_hand)
    return bottom, n_in, valid


def _dot3(d: FloatArray, a: FloatArray) -> FloatArray:
    """``d @ a`` as three products and two sums in this order: the compiled batch does the same,
    so both paths pick the same points bit for bit (BLAS may order or fuse them otherwise)."""
    return d[:, 0] * a[0] + d[:, 1] * a[1] + d[:, 2] * a[2]


def _push_consts(search: _Search, cfg: SamplingConfig) -> np.ndarray:
    """The push's box edges and offsets as float32, rounded as numpy rounds a Python float next to
    a float32 array."""
    hand, pad = search.hand, search.pad
    w, L, t, PW = hand.max_width, hand.finger_length, hand.finger_thickness, hand.palm_width
    box = [search.b0, w / 2, w / 2 - pad, w / 2 + t + pad, PW / 2 + pad]
    offsets = [L + pad + 1e-6, cfg.palm_clearance + pad, pad + 1e-6, L]
    return np.array(box + offsets, dtype=np.float32)


def _push_batched(
    pts: FloatArray,
    sample_idx: np.ndarray,
    jobs: list[tuple[int, np.ndarray, FloatArray, FloatArray, FloatArray]],
    ca: np.ndarray,
    sa: np.ndarray,
    search: _Search,
    cfg: SamplingConfig,
) -> list[tuple[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """``_push`` of every sample in one compiled call (the per-sample numpy calls cost as much as
    the grid itself): the same values bit for bit."""
    assert push_all is not None
    si = np.array([j[0] for j in jobs])
    frames = np.stack([np.stack([j[2], j[3], j[4]]) for j in jobs])  # S x (x0, y0, z0) x 3
    ok = np.zeros((len(jobs), len(ca)), dtype=np.bool_)
    for k, j in enumerate(jobs):
        ok[k, j[1]] = True
    fw, pad = search.hand.finger_width, search.pad
    slabs = np.array([search.half_z, search.r_xy2, fw / 2, fw / 2 + pad])
    cloud, samples = np.ascontiguousarray(pts), np.ascontiguousarray(pts[sample_idx[si]])
    rest = (
        ca.astype(np.float32),
        sa.astype(np.float32),
        search.slides.astype(np.float32),
        _push_consts(search, cfg),
        slabs,
    )

    def part(rows: slice) -> tuple[np.ndarray, np.ndarray]:
        return push_all(cloud, samples[rows], frames[rows], ok[rows], *rest)

    # the kernel releases Python's lock: the samples in ``threads`` parts, each on its own thread
    n_parts = max(1, min(capped(cfg.threads), len(jobs) // 16))
    cuts = np.linspace(0, len(jobs), n_parts + 1).astype(int)
    parts = [slice(a, b) for a, b in zip(cuts[:-1], cuts[1:], strict=True)]
    done = list(pool(n_parts, "hand-search").map(part, parts)) if n_parts > 1 else [part(parts[0])]
    bottom, n_in = np.concatenate([b for b, _ in done]), np.concatenate([n for _, n in done])
    out = []
    for k, (s, a_ok, *_) in enumerate(jobs):
        b, n = bottom[k, a_ok], n_in[k, a_ok]
        out.append((s, a_ok, b, n, (b >= search.b0) & (n >= cfg.min_points_in_hand)))
    return out


def _push_numpy(
    X: np.ndarray, Y: np.ndarray, az: np.ndarray, zf: np.ndarray, search: _Search, cfg: SamplingConfig
) -> tuple[np.ndarray, np.ndarray]:
    """``_push``'s grid as numpy arrays (the reference ``cell.grasping.push_kernel`` matches)."""
    hand, pad, b0 = search.hand, search.pad, search.b0
    w, L, t, fw, PW = hand.max_width, hand.finger_length, hand.finger_thickness, hand.finger_width, hand.palm_width
    slides32, inf32 = search.slides.astype(np.float32), np.float32(np.inf)
    Xa = np.where(b0 <= X, X, inf32)[:, None, :]  # points behind the start never stop the push
    Yr = np.abs(Y[:, None, :] - slides32[None, :, None])  # O x K x M
    # the boxes grow by ``pad`` (half a search voxel): the coarse points stand for finer ones
    # up to that far away, so the exact check on the given cloud rejects few candidates
    closing = (Yr <= w / 2) & zf
    finger = (Yr >= w / 2 - pad) & (Yr <= w / 2 + t + pad) & (az <= fw / 2 + pad)
    palm = Yr <= PW / 2 + pad
    # how far the hand bottom may advance before touching each point: a fingertip may reach a
    # finger point, the palm a closing-area point (less the clearance) or an outside point.
    # A finger point already inside the fingers at the start gives bottom < b0 (invalid).
    off_finger = np.float32(L + pad + 1e-6)
    off_closing = np.float32(cfg.palm_clearance + pad)
    off_palm = np.float32(pad + 1e-6)
    limit = np.where(finger, Xa - off_finger, np.where(closing, Xa - off_closing, np.where(palm, Xa - off_palm, inf32)))
    bottom = limit.min(axis=2)
    n_in = np.count_nonzero(closing & (Xa <= bottom[:, :, None] + np.float32(L)), axis=2)
    return bottom, n_in


def _exact_check(
    hyps: list[tuple[int, float, float, float, int]],
    pts: FloatArray,
    sample_idx: np.ndarray,
    normal: FloatArray,
    axis: FloatArray,
    plane: PlaneModel | None,
    checker: HandCollisionChecker,
    b0: float,
    cfg: SamplingConfig,
    stats: dict[str, int],
) -> list[tuple[FloatArray, dict[str, Any]]]:
    """Hand poses of the hypotheses, the support-plane check with pull-back (change 3), then the
    exact check on the full cloud (pulling back what it finds too, if close enough)."""
    counts = {"plane": 0, "rescued": 0, "exact_hit": 0, "rescued_exact": 0}
    kept: list[tuple[FloatArray, dict[str, Any]]] = []
    if hyps:
        H = np.array(hyps, dtype=float)
        si = H[:, 0].astype(np.int64)
        ang, slide, bottom, n_in_all = H[:, 1], H[:, 2], H[:, 3], H[:, 4].astype(np.int64)
        x0 = -normal[si]
        y0 = _cross(axis[si], x0)
        c, s = np.cos(ang)[:, None], np.sin(ang)[:, None]
        R = rotation_from_axes(c * x0 + s * y0, -s * x0 + c * y0)
        Ts = np.zeros((len(H), 4, 4))
        Ts[:, :3, :3] = R
        Ts[:, :3, 3] = pts[sample_idx[si]] + np.einsum("mij,mj->mi", R, np.stack([bottom, slide, 0 * slide], 1))
        Ts[:, 3, 3] = 1.0
        pulled = np.zeros(len(H))
        keep = _plane_check(Ts, R, bottom, b0, n_in_all, pulled, plane, checker, cfg, counts)
        idx = np.flatnonzero(keep)
        free = _exact_pull_back(Ts, idx, pulled, n_in_all, checker, cfg, counts)
        for i in idx[free]:
            kept.append(
                (
                    Ts[i],
                    {
                        "sample": int(sample_idx[si[i]]),
                        "angle": float(ang[i]),
                        "slide": float(slide[i]),
                        "pulled_back": float(pulled[i]),
                        "points_in_closing_area": int(n_in_all[i]),
                    },
                )
            )
    stats["plane_collisions"] = counts["plane"]
    stats["rescued_by_pull_back"] = counts["rescued"]
    stats["exact_check_rejected"] = counts["exact_hit"] - counts["rescued_exact"]
    stats["exact_check_rescued_by_pull_back"] = counts["rescued_exact"]
    return kept


def _plane_check(
    Ts: FloatArray,
    R: FloatArray,
    bottom: FloatArray,
    b0: float,
    n_in_all: np.ndarray,
    pulled: FloatArray,
    plane: PlaneModel | None,
    checker: HandCollisionChecker,
    cfg: SamplingConfig,
    counts: dict[str, int],
) -> np.ndarray:
    """Which poses clear the support plane; with ``pull_back`` those that hit it are pulled back
    along -approach (``Ts``, ``pulled``, ``n_in_all`` updated in place) and kept if points remain."""
    keep = np.ones(len(Ts), dtype=bool)
    if plane is None:
        return keep
    clearance = checker.plane_clearances(Ts)
    hit = clearance < cfg.plane_margin
    counts["plane"] = int(np.count_nonzero(hit))
    if not cfg.pull_back:
        return ~hit
    rate = -(R[:, :, 0] @ plane.normal)  # height gained per metre of pull-back
    with np.errstate(divide="ignore", invalid="ignore"):
        need = np.where(rate > 1e-9, (cfg.plane_margin - clearance) / rate + 1e-6, np.inf)
    # the cloud was checked free for bottoms down to b0: no deeper pull-back than that
    can = hit & (need <= cfg.max_pull_back) & (bottom - need >= b0)
    pulled[can] = need[can]
    Ts[can, :3, 3] -= need[can, None] * R[can, :, 0]
    if np.any(can):
        n_in_all[can] = checker.closing_counts(Ts[can])
    keep = ~hit | (can & (n_in_all >= cfg.min_points_in_hand))
    counts["rescued"] = int(np.count_nonzero(keep & hit))
    return keep


def _exact_pull_back(
    Ts: FloatArray,
    idx: np.ndarray,
    pulled: FloatArray,
    n_in_all: np.ndarray,
    checker: HandCollisionChecker,
    cfg: SamplingConfig,
    counts: dict[str, int],
) -> np.ndarray:
    """The exact check of poses ``Ts[idx]`` on the full cloud; with ``pull_back``, change 3 for what
    it finds (the palm behind the push start, the cloud at full resolution): pull back along
    -approach to the nearest free pose, if close enough. Returns which of ``idx`` are free."""
    hit, need = checker.collisions_and_shift(Ts[idx])
    free = ~hit
    counts["exact_hit"] = int(np.count_nonzero(~free))
    if not cfg.pull_back:
        return free
    for j in np.flatnonzero(~free & (need <= cfg.max_pull_back - pulled[idx])):
        i = idx[j]
        d = checker.pull_back(Ts[i], cfg.max_pull_back - pulled[i])
        if d is None:
            continue
        T = Ts[i].copy()
        T[:3, 3] -= d * T[:3, 0]
        n = checker.points_in_closing_area(T)
        if n >= cfg.min_points_in_hand:
            Ts[i], pulled[i], n_in_all[i], free[j] = T, pulled[i] + d, n, True
            counts["rescued_exact"] += 1
    return free


def _seen_free_fingers(
    kept: list[tuple[FloatArray, dict[str, Any]]],
    views: Sequence[DepthView],
    hand: HandGeometry,
    cfg: SamplingConfig,
    stats: dict[str, int],
) -> list[tuple[FloatArray, dict[str, Any]]]:
    """The poses whose two finger faces the views saw free over ``min_seen_finger_face`` each
    (all of them when there are no views or no threshold); the fractions go into the info."""
    if not views or cfg.min_seen_finger_face <= 0 or not kept:
        stats["unseen_finger_rejected"] = 0
        return kept
    frac = seen_finger_fractions(np.stack([T for T, _ in kept]), views, hand, cfg.seen_free_tolerance)
    worse = frac.min(axis=1).tolist()  # the less seen face of each pose, as Python floats at once
    out = []
    for (T, info), f in zip(kept, worse, strict=True):
        if f >= cfg.min_seen_finger_face:
            out.append((T, {**info, "seen_finger_face": round(f, 3)}))
    stats["unseen_finger_rejected"] = len(kept) - len(out)
    return out


def _closing_spans(local: FloatArray, pid: np.ndarray, n: int, hand: HandGeometry) -> FloatArray:
    """How much of the opening the cloud fills where the pads sweep as they close, per grasp (``n``
    of them; ``local`` holds grasp ``pid``'s points in its frame): the extent along the closing
    axis of the points between the fingers, from the hand bottom to ``closing_rise`` past the
    fingertips (the pads move that far along the approach); 0 with none there."""
    return _span(*_closing_extents(local, pid, n, hand))


def _span(lo: FloatArray, hi: FloatArray) -> FloatArray:
    return np.where(hi >= lo, hi - lo, 0.0)


def _closing_extents(local: FloatArray, pid: np.ndarray, n: int, hand: HandGeometry) -> tuple[FloatArray, FloatArray]:
    """(lowest, highest) y of each grasp's points where the pads sweep (``_closing_spans``; inf and
    -inf with none there)."""
    x, y, z = local[:, 0], local[:, 1], local[:, 2]
    m = (x >= 0.0) & (x <= hand.finger_length + hand.closing_rise)
    m &= (np.abs(y) <= hand.max_width / 2) & (np.abs(z) <= hand.finger_width / 2)
    hi, lo = np.full(n, -np.inf), np.full(n, np.inf)
    np.maximum.at(hi, pid[m], y[m])
    np.minimum.at(lo, pid[m], y[m])
    return lo, hi


PAD_PATCH_TRAVEL = 0.003  # m a pad closes past its first touch: what it meets over it is its contact


def _pad_tip_reach(local: FloatArray, pid: np.ndarray, n: int, hand: HandGeometry) -> FloatArray:
    """Per grasp, how far up from its tip the less covered pad meets the cloud (m; inf where a pad
    meets nothing). Closing, each pad goes down the linkage's arc (``pad_descent``): at its way in d
    it spans x from descent(d) to finger_length + descent(d). Its first touch is the nearest point
    it meets, its contact what it meets over ``PAD_PATCH_TRAVEL`` more; the reach is the highest
    point of that contact above the pad's lower edge. A pad whose contact lies all at its tip presses
    its edge on a face turned toward the palm (the slope of a low object or of the one beside it) and
    holds nothing in the lift."""
    x, y, z = local[:, 0], local[:, 1], local[:, 2]
    half, length = hand.max_width / 2, hand.finger_length
    reach = np.full(n, np.inf)
    # only points between the open pads and at most closing_rise past the tips: what every
    # candidate query returns (a superset of it differs between the grid and the plain query)
    between = (np.abs(z) <= hand.finger_width / 2) & (np.abs(y) <= half)
    for d in (y + half, half - y):  # the left pad's way in to each point, then the right's
        drop = np.minimum(hand.pad_descent(d), hand.closing_rise)
        met = between & (x >= drop) & (x <= length + drop)
        first = np.full(n, np.inf)
        np.minimum.at(first, pid[met], d[met])
        contact = met & (d <= first[pid] + PAD_PATCH_TRAVEL)
        up = np.full(n, np.inf)
        up[np.unique(pid[contact])] = 0.0
        np.maximum.at(up, pid[contact], (length + drop - x)[contact])
        reach = np.minimum(reach, up)
    return reach


PAST_TIPS = 0.01  # m past where the closed pads end that the depth check looks for more of the object


def _grasp_depth(local: FloatArray, hand: HandGeometry, min_points: int) -> float | None:
    """How far in from the fingertips the cloud between the fingers reaches (m): ``finger_length``
    less the smallest approach coordinate of the closing-area points. None when the object does not
    go on past the pads (fewer than ``min_points`` within ``PAST_TIPS`` beyond where the closed pads
    end): a low object the pads cover down to the table is held over all it has. Where it goes on,
    a pad holds over the depth at most: a shallow grasp takes an edge with the pads' tips."""
    x, m = local[:, 0], (np.abs(local[:, 1]) <= hand.max_width / 2) & (np.abs(local[:, 2]) <= hand.finger_width / 2)
    tips = hand.finger_length + hand.closing_rise
    if np.count_nonzero(m & (x > tips) & (x <= tips + PAST_TIPS)) < min_points:
        return None
    m &= (x >= 0.0) & (x <= hand.finger_length)
    return float(hand.finger_length - x[m].min()) if m.any() else 0.0


def _grasp_depths(local: FloatArray, pid: np.ndarray, n: int, hand: HandGeometry, min_points: int) -> FloatArray:
    """``_grasp_depth`` of each of ``n`` grasps at once (``local`` holds grasp ``pid``'s points in
    its frame), NaN where that gives None: the same comparisons and the same minimum."""
    x = local[:, 0]
    m = (np.abs(local[:, 1]) <= hand.max_width / 2) & (np.abs(local[:, 2]) <= hand.finger_width / 2)
    tips = hand.finger_length + hand.closing_rise
    past = np.bincount(pid[m & (x > tips) & (x <= tips + PAST_TIPS)], minlength=n)
    m &= (x >= 0.0) & (x <= hand.finger_length)
    low = np.full(n, np.inf)
    np.minimum.at(low, pid[m], x[m])
    depth = np.where(np.isfinite(low), hand.finger_length - low, 0.0)
    return np.where(past < min_points, np.nan, depth)


def _unseen_gaps(
    Ts: FloatArray, lo: FloatArray, hi: FloatArray, views: Sequence[DepthView], hand: HandGeometry, cfg: SamplingConfig
) -> FloatArray | None:
    """The less seen pad's way in per grasp (``closing_gap_fractions``), or None without the check.
    With no observed points where the pads sweep, the way in ends at the middle."""
    if not views or cfg.min_seen_closing_gap <= 0 or len(Ts) == 0:
        return None
    near = np.stack([np.where(np.isfinite(lo), lo, 0.0), np.where(np.isfinite(hi), hi, 0.0)], axis=1)
    return closing_gap_fractions(Ts, near, views, hand, cfg.seen_free_tolerance).min(axis=1)


def _with_crops(
    kept: list[tuple[FloatArray, dict[str, Any]]],
    fine_pts: FloatArray,
    crop_cloud: PointCloud | None,
    checker: HandCollisionChecker,
    hand: HandGeometry,
    cfg: SamplingConfig,
    rng: np.random.Generator,
    stats: dict[str, int],
    views: Sequence[DepthView] = (),
) -> list[Grasp]:
    """The scoring crop of every kept pose (poses without enough points, spanning more than the
    opening less ``width_margin``, reaching less than ``min_grasp_depth`` in between the fingers or
    with a pad's way in seen free over less than ``min_seen_closing_gap``, dropped), then at most
    ``max_candidates`` of them at random."""
    crop_pts = fine_pts if crop_cloud is None else np.asarray(crop_cloud.points, dtype=float)
    crop_checker = checker if crop_cloud is None else HandCollisionChecker(crop_pts, hand, None)
    grasps: list[Grasp] = []
    too_wide = shallow = unseen_gap = tip_only = 0
    if kept:
        # candidate points of all grasps in one batched query (per grasp in index order, so a crop
        # is exactly grasp_crop's on the whole cloud), as far past the fingertips as the pads travel
        # closing (the width check looks there) and PAST_TIPS more when the depth check is on; the
        # masks and spans of all at once, then each kept grasp's crop in order (one rng stream)
        Ts = np.stack([T for T, _ in kept])
        check_depth = cfg.min_grasp_depth > 0
        beyond = hand.closing_rise + (PAST_TIPS if check_depth else 0.0)
        pid, idx = crop_checker.closing_candidate_pairs(Ts, beyond=beyond)
        cuts = np.searchsorted(pid, np.arange(len(kept) + 1)).tolist()
        local = crop_pts[idx]
        for i, T in enumerate(Ts):  # a small product per grasp beats one gathered einsum over all
            local[cuts[i] : cuts[i + 1]] = to_grasp_frame(local[cuts[i] : cuts[i + 1]], T)
        inside = closing_area_mask(local, hand)
        n_inside = np.bincount(pid[inside], minlength=len(kept))
        lo, hi = _closing_extents(local, pid, len(kept), hand)
        spans = _span(lo, hi)
        gaps = _unseen_gaps(np.stack([T for T, _ in kept]), lo, hi, views, hand, cfg)
        depths = _grasp_depths(local, pid, len(kept), hand, cfg.min_points_in_hand) if check_depth else None
        reach = _pad_tip_reach(local, pid, len(kept), hand) if cfg.min_pad_contact > 0 else None
        taken: list[tuple[int, float | None]] = []
        for i in range(len(kept)):
            if n_inside[i] < cfg.crop_min_points:
                continue
            if spans[i] > hand.max_width - cfg.width_margin:
                too_wide += 1  # the jaws would stop at the end of their stroke
                continue
            depth = None if depths is None or np.isnan(depths[i]) else float(depths[i])
            if depth is not None and depth < cfg.min_grasp_depth:
                shallow += 1  # the pads' tips on an edge of something larger: it slips in the lift
                continue
            if reach is not None and reach[i] < cfg.min_pad_contact:
                tip_only += 1  # a pad would press its tip edge on a slope: it holds nothing in the lift
                continue
            if gaps is not None and gaps[i] < cfg.min_seen_closing_gap:
                unseen_gap += 1  # more of the object may wait where no view looked
                continue
            taken.append((i, depth))
        # each taken grasp's crop in order from one rng stream (resample's draws, batched)
        segs = [local[cuts[i] : cuts[i + 1]][inside[cuts[i] : cuts[i + 1]]] for i, _ in taken]
        crops = resample_many(segs, cfg.crop_points, rng).astype(np.float32) if taken else []
        for (i, depth), crop in zip(taken, crops, strict=True):
            T, info = kept[i]
            info = {**info, "span": round(float(spans[i]), 5)}
            if reach is not None and np.isfinite(reach[i]):
                info["pad_contact"] = round(float(reach[i]), 5)
            if depth is not None:
                info["depth"] = round(depth, 5)
            grasps.append(Grasp(T_world_grasp=T, width=hand.max_width, points_in_hand=crop, info=info))
    stats["too_wide_rejected"] = too_wide
    stats["shallow_rejected"] = shallow
    stats["unseen_gap_rejected"] = unseen_gap
    stats["tip_contact_rejected"] = tip_only
    stats["too_few_crop_points"] = len(kept) - len(grasps) - too_wide - shallow - unseen_gap - tip_only
    if cfg.max_candidates and len(grasps) > cfg.max_candidates:
        keep = np.sort(rng.choice(len(grasps), size=cfg.max_candidates, replace=False))
        grasps = [grasps[i] for i in keep]
    stats["candidates"] = len(grasps)
    return grasps
