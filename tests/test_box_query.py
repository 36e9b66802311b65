"""The compiled box query (``cell.grasping.box_query``): exactly the points within its margin of
each pose's boxes come back, and the hand checks and the sampler give the same results with it
as with the k-d tree ball query it replaces."""

from __future__ import annotations

import numpy as np
import pytest

import cell.grasping.box_query as bq
from cell.config.perception import SamplingConfig
from cell.grasping import gpg
from cell.grasping.collision import HandCollisionChecker, hand_boxes
from cell.grasping.frames import rotation_from_axes
from cell.grasping.hand import ROBOTIQ_2F85 as HAND
from cell.perception.synthetic import box_cloud, cylinder_cloud
from cell.types import PlaneModel, PointCloud

pytestmark = pytest.mark.skipif(not bq.compiled(), reason="numba is not installed: the ball query runs")


def _poses(rng: np.random.Generator, n: int, centre: np.ndarray, spread: float) -> np.ndarray:
    Ts = np.tile(np.eye(4), (n, 1, 1))
    for T in Ts:
        a = rng.normal(size=3)
        b = np.cross(a, rng.normal(size=3))
        T[:3, :3] = rotation_from_axes(a / np.linalg.norm(a), b / np.linalg.norm(b))
        T[:3, 3] = centre + rng.uniform(-spread, spread, 3)
    return Ts


def _inside(points: np.ndarray, Ts: np.ndarray, lo: np.ndarray, hi: np.ndarray, margin: float) -> set:
    out = set()
    for m, T in enumerate(Ts):
        local = (points - T[:3, 3]) @ T[:3, :3]
        for b in range(len(lo)):
            ok = np.all((local >= lo[b] - margin) & (local <= hi[b] + margin), axis=1)
            out |= {(m, int(i)) for i in np.flatnonzero(ok)}
    return out


@pytest.mark.parametrize("seed", range(4))
def test_the_grid_returns_exactly_the_points_in_the_boxes(seed: int, monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(seed)
    points = rng.uniform(-0.15, 0.15, (3000, 3)) * (1.0, 1.0, 0.5)
    points[:40] = np.nan  # a non-finite point is in no box
    Ts = _poses(rng, 60, np.zeros(3), 0.12)
    boxes = hand_boxes(HAND)
    lo, hi = np.stack([b.lo for b in boxes]), np.stack([b.hi for b in boxes])
    if seed == 3:
        monkeypatch.setattr(bq, "MAX_CELLS", 50)  # a coarse grid: fewer, bigger cells
    grid = bq.PointGrid(points, cell=0.01 if seed % 2 else 0.023)
    assert seed != 3 or grid.cell > 0.05
    pid, idx = grid.pairs(Ts, lo, hi)
    got = set(zip(pid.tolist(), idx.tolist(), strict=True))
    want = _inside(np.nan_to_num(points, nan=1e9), Ts, lo, hi, bq.MARGIN)
    assert len(want) > 500 and got == want
    assert np.all(np.diff(pid) >= 0)  # pose-major


def test_poses_off_the_grid_and_an_empty_cloud() -> None:
    rng = np.random.default_rng(9)
    points = rng.uniform(-0.1, 0.1, (500, 3))
    Ts = _poses(rng, 5, np.array([2.0, 0.0, 0.0]), 0.01)  # far outside the cloud's box
    box = hand_boxes(HAND)[2]
    pid, _ = bq.PointGrid(points).pairs(Ts, box.lo[None], box.hi[None])
    assert len(pid) == 0
    pid, _ = bq.PointGrid(np.zeros((0, 3))).pairs(Ts, box.lo[None], box.hi[None])
    assert len(pid) == 0


def _scene() -> tuple[PointCloud, PlaneModel]:
    eye = (0.95, 0.0, 0.75)
    pts_b, n_b = box_cloud((0.5, 0.0, 0.03), (0.05, 0.04, 0.06), viewpoint=eye)
    pts_c, n_c = cylinder_cloud((0.5, 0.12), 0.03, 0.08, viewpoint=eye)
    return PointCloud(np.vstack([pts_b, pts_c]), np.vstack([n_b, n_c])), PlaneModel(
        normal=np.array([0.0, 0.0, 1.0]), d=0.0
    )


def test_hand_checks_are_the_ball_querys(monkeypatch: pytest.MonkeyPatch) -> None:
    cloud, table = _scene()
    rng = np.random.default_rng(4)
    Ts = _poses(rng, 400, np.array([0.5, 0.06, 0.05]), 0.08)

    def checks() -> tuple:
        ch = HandCollisionChecker(cloud.points, HAND, table)
        hit, need = ch.collisions_and_shift(Ts)
        pid, idx = ch.closing_candidate_pairs(Ts, beyond=0.02)
        return hit, need, ch.closing_counts(Ts), pid, idx

    fast = checks()
    monkeypatch.setattr(bq, "compiled", lambda: False)
    slow = checks()
    assert 20 < fast[0].sum() < len(Ts) and fast[2].max() > 20  # some poses hit, some hold points
    for a, b in zip(fast[:3], slow[:3], strict=True):
        assert np.array_equal(a, b)
    # the closing pairs are supersets that callers filter: what lies in the box is the same
    for pid, idx in (fast[3:], slow[3:]):
        assert np.all(np.diff(pid * len(cloud.points) + idx) > 0)  # pose-major, sorted, no repeats
    box = HandCollisionChecker(cloud.points, HAND)._closing_box(HAND.max_width, 0.02)
    exact = _inside(cloud.points, Ts, box.lo[None], box.hi[None], 0)
    inside = [{(int(p), int(i)) for p, i in zip(pid, idx, strict=True)} & exact for pid, idx in (fast[3:], slow[3:])]
    assert len(inside[0]) > 1000 and inside[0] == inside[1]


def test_the_sampler_gives_the_same_grasps_with_the_grid(monkeypatch: pytest.MonkeyPatch) -> None:
    cloud, table = _scene()

    def run() -> list:
        return gpg.sample_grasps(cloud, table, HAND, SamplingConfig(), np.random.default_rng(3))

    fast = run()
    monkeypatch.setattr(bq, "compiled", lambda: False)
    slow = run()
    assert len(fast) == len(slow) > 10
    for a, b in zip(fast, slow, strict=True):
        assert np.array_equal(a.T_world_grasp, b.T_world_grasp) and np.array_equal(a.points_in_hand, b.points_in_hand)
        assert a.info == b.info


def test_a_non_finite_pose_is_never_free(monkeypatch: pytest.MonkeyPatch) -> None:
    """A pose with a NaN or an inf collides and holds nothing, on the grid and on the ball query
    (which raised on it), and the grid itself refuses one."""
    cloud, table = _scene()
    free = np.eye(4)
    free[:3, :3] = rotation_from_axes(np.array([0.0, 0.0, -1.0]), np.array([1.0, 0.0, 0.0]))
    free[:3, 3] = (0.5, -0.3, 0.3)  # high above, beside the objects: free
    broken = [free.copy(), free.copy()]
    broken[0][0, 0] = np.nan
    broken[1][2, 3] = np.inf
    Ts = np.stack([broken[0], free, broken[1]])
    for compiled in (True, False):
        if not compiled:
            monkeypatch.setattr(bq, "compiled", lambda: False)
        ch = HandCollisionChecker(cloud.points, HAND, table)
        hit, need = ch.collisions_and_shift(Ts)
        assert hit.tolist() == [True, False, True] and np.isinf(need[[0, 2]]).all()
        assert ch.closing_counts(Ts)[[0, 2]].tolist() == [0, 0]
        pid, _ = ch.closing_candidate_pairs(Ts)
        assert not np.isin(pid, [0, 2]).any()
    with pytest.raises(ValueError, match="finite poses"):
        bq.PointGrid(cloud.points).pairs(Ts, hand_boxes(HAND)[2].lo[None], hand_boxes(HAND)[2].hi[None])
