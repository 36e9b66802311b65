"""The hand search's compiled inner loop (``cell.grasping.push_kernel``) computes bit for bit what
the numpy expression computes, boundaries included, and the sampler gives the same grasps."""

from __future__ import annotations

import numpy as np
import pytest

import cell.grasping.gpg as gpg
from cell.config.perception import SamplingConfig
from cell.grasping.hand import ROBOTIQ_2F85 as HAND
from cell.perception.synthetic import box_cloud, cylinder_cloud
from cell.types import PlaneModel, PointCloud

pytestmark = pytest.mark.skipif(gpg.push_grid is None, reason="numba is not installed: the numpy path runs")


def _grid_inputs(seed: int) -> tuple[np.ndarray, ...]:
    """Points around one sample, with many of them exactly on a box's edge or the push start."""
    cfg = SamplingConfig()
    search = gpg._Search.of(HAND, cfg)
    rng = np.random.default_rng(seed)
    O, M = 6, 60
    X = rng.uniform(-0.07, 0.12, (O, M)).astype(np.float32)
    Y = rng.uniform(-0.12, 0.12, (O, M)).astype(np.float32)
    az = np.abs(rng.uniform(-0.04, 0.04, M))
    w, t, pad, PW = HAND.max_width, HAND.finger_thickness, search.pad, HAND.palm_width
    edges = np.array([w / 2, w / 2 - pad, w / 2 + t + pad, PW / 2 + pad], dtype=np.float32)
    s = search.slides.astype(np.float32)
    on_edge = rng.choice(M, 24, replace=False)
    Y[:, on_edge] = s[rng.integers(0, len(s), 24)] + rng.choice([-1, 1], 24) * edges[rng.integers(0, 4, 24)]
    # exactly on an edge: the middle slide is 0, so |Y - s| is the edge itself, in float32
    assert s[len(s) // 2] == 0.0
    Y[:, on_edge[12:]] = rng.choice([-1, 1], 12) * edges[np.arange(12) % 4]
    X[:, on_edge[:6]] = np.float32(search.b0)
    az[on_edge[6:12]] = HAND.finger_width / 2
    return X, Y, az, az <= HAND.finger_width / 2, search, cfg


@pytest.mark.parametrize("seed", range(5))
def test_kernel_equals_the_numpy_expression_bit_for_bit(seed: int) -> None:
    X, Y, az, zf, search, cfg = _grid_inputs(seed)
    ref_bottom, ref_n = gpg._push_numpy(X, Y, az, zf, search, cfg)
    pad, b0 = search.pad, search.b0
    w, L, t, fw, PW = HAND.max_width, HAND.finger_length, HAND.finger_thickness, HAND.finger_width, HAND.palm_width
    box = [b0, w / 2, w / 2 - pad, w / 2 + t + pad, PW / 2 + pad]
    consts = np.array(box + [L + pad + 1e-6, cfg.palm_clearance + pad, pad + 1e-6, L], dtype=np.float32)
    bottom, n_in = gpg.push_grid(X, Y, zf, az <= fw / 2 + pad, search.slides.astype(np.float32), consts)
    assert len(np.unique(ref_bottom)) > 3 and (ref_n > 0).any()  # the grid's cells differ
    assert bottom.dtype == ref_bottom.dtype and np.array_equal(bottom, ref_bottom)
    assert np.array_equal(n_in, ref_n)


def test_sampler_gives_the_same_grasps_with_and_without_the_kernel(monkeypatch: pytest.MonkeyPatch) -> None:
    eye = (0.95, 0.0, 0.75)
    pts_b, n_b = box_cloud((0.5, 0.0, 0.03), (0.05, 0.04, 0.06), viewpoint=eye)
    pts_c, n_c = cylinder_cloud((0.5, 0.12), 0.03, 0.08, viewpoint=eye)
    cloud = PointCloud(np.vstack([pts_b, pts_c]), np.vstack([n_b, n_c]))
    table = PlaneModel(normal=np.array([0.0, 0.0, 1.0]), d=0.0)

    def run() -> list:
        return gpg.sample_grasps(cloud, table, HAND, SamplingConfig(), np.random.default_rng(3))

    fast = run()
    monkeypatch.setattr(gpg, "push_grid", None)
    slow = run()
    assert len(fast) == len(slow) > 10
    for a, b in zip(fast, slow, strict=True):
        assert np.array_equal(a.T_world_grasp, b.T_world_grasp) and np.array_equal(a.points_in_hand, b.points_in_hand)


def test_the_hand_search_in_threads_gives_the_same_grasps() -> None:
    """The compiled push on several threads (each a part of the samples) is the one-thread result."""
    eye = (0.95, 0.0, 0.75)
    pts_b, n_b = box_cloud((0.5, 0.0, 0.03), (0.05, 0.04, 0.06), viewpoint=eye)
    pts_c, n_c = cylinder_cloud((0.5, 0.12), 0.03, 0.08, viewpoint=eye)
    cloud = PointCloud(np.vstack([pts_b, pts_c]), np.vstack([n_b, n_c]))
    table = PlaneModel(normal=np.array([0.0, 0.0, 1.0]), d=0.0)
    runs = [
        gpg.sample_grasps(cloud, table, HAND, SamplingConfig(threads=n), np.random.default_rng(3)) for n in (1, 2, 3)
    ]
    assert len(runs[0]) > 10
    for other in runs[1:]:
        assert len(other) == len(runs[0])
        for a, b in zip(runs[0], other, strict=True):
            assert np.array_equal(a.T_world_grasp, b.T_world_grasp) and a.info == b.info


def test_the_hand_search_threads_survive_a_fork() -> None:
    """A forked child (a worker pool started by fork) has none of the parent's threads: its hand
    search must start its own, not wait on the parent's pool for ever."""
    import os
    import time

    eye = (0.95, 0.0, 0.75)
    pts, normals = box_cloud((0.5, 0.0, 0.03), (0.05, 0.04, 0.06), viewpoint=eye)
    cloud = PointCloud(pts, normals)
    table = PlaneModel(normal=np.array([0.0, 0.0, 1.0]), d=0.0)
    want = len(gpg.sample_grasps(cloud, table, HAND, SamplingConfig(threads=2), np.random.default_rng(3)))
    pid = os.fork()
    if pid == 0:  # the child: the same search, then exit at once (no pytest teardown)
        got = len(gpg.sample_grasps(cloud, table, HAND, SamplingConfig(threads=2), np.random.default_rng(3)))
        os._exit(0 if got == want else 3)
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            assert os.waitstatus_to_exitcode(status) == 0
            return
        time.sleep(0.05)
    os.kill(pid, 9)
    os.waitpid(pid, 0)
    raise AssertionError("the forked child's hand search hung")
