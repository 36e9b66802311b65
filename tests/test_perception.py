"""Perception: back-projection, work-area crop, support plane, normals, fusion, typed failures."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from cell.config.perception import PerceptionConfig
from cell.perception import depth_to_camera_points, frame_to_world_points, fuse, process_frame
from cell.perception.synthetic import intrinsics, look_at, render, table_scene
from robots.types import CameraFrame

EYE = (0.95, 0.0, 0.75)
EYE2 = (0.15, 0.35, 0.65)
TARGET = (0.5, 0.0, 0.0)


@pytest.fixture(scope="module")
def k():
    return intrinsics(320, 240)


@pytest.fixture(scope="module")
def frame(k) -> CameraFrame:
    return render(table_scene(), k, look_at(EYE, TARGET))


def test_back_projection_inverts_the_pinhole_model(k) -> None:
    T = look_at(EYE, TARGET)
    rng = np.random.default_rng(3)
    world = np.column_stack([rng.uniform(0.3, 0.7, 20), rng.uniform(-0.2, 0.2, 20), rng.uniform(0.0, 0.1, 20)])
    cam = (world - T[:3, 3]) @ T[:3, :3]
    u = np.round(k.fx * cam[:, 0] / cam[:, 2] + k.cx).astype(int)
    v = np.round(k.fy * cam[:, 1] / cam[:, 2] + k.cy).astype(int)
    depth = np.zeros((k.height, k.width), np.float32)
    depth[v, u] = cam[:, 2]
    depth[0, 0] = np.nan  # invalid readings are dropped, not returned as points
    depth[0, 1] = -1.0
    f = CameraFrame(
        rgb=np.zeros((k.height, k.width, 3), np.uint8), depth=depth, intrinsics=k, T_world_camera=T, timestamp=0.0
    )
    pts, idx = frame_to_world_points(f)
    assert len(pts) == len(np.unique(v * k.width + u))
    # the pixel centre differs from the exact projection by < half a pixel
    pix = (idx // k.width, idx % k.width)
    for p, r, c in zip(pts, *pix, strict=True):
        j = np.flatnonzero((v == r) & (u == c))[0]
        assert np.linalg.norm(p - world[j]) < 0.5 * cam[j, 2] / k.fx * 2.0 + 1e-9


def test_depth_to_camera_points_known_pixel() -> None:
    d = np.zeros((4, 5), np.float32)
    d[1, 3] = 2.0
    pts, idx = depth_to_camera_points(d, fx=100.0, fy=200.0, cx=2.0, cy=1.5)
    assert idx.tolist() == [1 * 5 + 3]
    assert np.allclose(pts[0], [(3 - 2.0) * 2.0 / 100.0, (1 - 1.5) * 2.0 / 200.0, 2.0])


def test_process_frame_finds_table_and_objects(frame: CameraFrame) -> None:
    r = process_frame(frame, PerceptionConfig())
    assert r.ok, r.reason
    assert r.plane is not None
    assert r.plane.normal[2] > 0.999  # normal up
    assert abs(r.plane.d) < 0.002  # table top at z = 0
    h = r.plane.signed_distance(r.cloud.points)
    assert h.min() > PerceptionConfig().remove_margin - 1e-9
    assert h.max() == pytest.approx(0.08, abs=0.004)  # the cylinder's top
    # every object point lies on one of the two objects
    p = r.cloud.points
    on_box = (np.abs(p[:, 0] - 0.45) <= 0.026) & (np.abs(p[:, 1] + 0.07) <= 0.021)
    on_cyl = np.hypot(p[:, 0] - 0.55, p[:, 1] - 0.08) <= 0.031
    assert np.all(on_box | on_cyl)
    assert on_box.sum() > 50 and on_cyl.sum() > 50
    # normals are unit and face the camera
    n = r.cloud.normals
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-6)
    assert np.all(np.sum(n * (np.asarray(EYE) - p), axis=1) > 0)
    assert len(r.scene_cloud) > len(r.cloud)


def test_process_frame_is_deterministic(frame: CameraFrame) -> None:
    a = process_frame(frame, PerceptionConfig())
    b = process_frame(frame, PerceptionConfig())
    assert np.array_equal(a.cloud.points, b.cloud.points)
    assert np.allclose(a.plane.normal, b.plane.normal) and a.plane.d == b.plane.d


def test_all_invalid_depth_gives_a_reason(frame: CameraFrame) -> None:
    bad = CameraFrame(
        rgb=frame.rgb,
        depth=np.full_like(frame.depth, np.nan),
        intrinsics=frame.intrinsics,
        T_world_camera=frame.T_world_camera,
        timestamp=0.0,
    )
    r = process_frame(bad, PerceptionConfig())
    assert not r.ok and "invalid" in r.reason
    zero = CameraFrame(
        rgb=frame.rgb,
        depth=np.zeros_like(frame.depth),
        intrinsics=frame.intrinsics,
        T_world_camera=frame.T_world_camera,
        timestamp=0.0,
    )
    assert not process_frame(zero, PerceptionConfig()).ok


def test_empty_work_area_gives_a_reason(frame: CameraFrame) -> None:
    cfg = PerceptionConfig(crop_min=(2.0, 2.0, 2.0), crop_max=(2.5, 2.5, 2.5))
    r = process_frame(frame, cfg)
    assert not r.ok and "empty" in r.reason


def test_empty_table_gives_a_reason(k) -> None:
    r = process_frame(render(table_scene(()), k, look_at(EYE, TARGET)), PerceptionConfig())
    assert not r.ok and "empty" in r.reason and r.plane is not None


def test_no_table_gives_a_reason(k) -> None:
    wall = trimesh.creation.box(extents=[0.02, 0.6, 0.5])  # a vertical wall in the work area
    wall.apply_translation([0.5, 0.0, 0.2])
    r = process_frame(render([wall], k, look_at(EYE, TARGET)), PerceptionConfig())
    assert not r.ok and "no table" in r.reason


def test_malformed_frame_gives_a_reason(frame: CameraFrame) -> None:
    bad = CameraFrame(
        rgb=frame.rgb,
        depth=frame.depth[:10],
        intrinsics=frame.intrinsics,
        T_world_camera=frame.T_world_camera,
        timestamp=0.0,
    )
    r = process_frame(bad, PerceptionConfig())
    assert not r.ok and "bad frame" in r.reason


def test_fusion_sees_more_and_keeps_normals_outward(k, frame: CameraFrame) -> None:
    second = render(table_scene(), k, look_at(EYE2, TARGET))
    one = process_frame(frame, PerceptionConfig())
    both = fuse([frame, second], PerceptionConfig())
    assert both.ok, both.reason
    assert len(both.cloud) > 1.3 * len(one.cloud)
    assert both.cloud.viewpoints.shape == (2, 3)
    # on the cylinder (centre 0.55, 0.08) side, fused normals point away from the axis
    p, n = both.cloud.points, both.cloud.normals
    radial = p[:, :2] - np.array([0.55, 0.08])
    side = (np.hypot(*radial.T) > 0.028) & (np.hypot(*radial.T) < 0.032) & (p[:, 2] < 0.07) & (p[:, 2] > 0.01)
    assert side.sum() > 50
    assert np.mean(np.sum(n[side, :2] * radial[side], axis=1) > 0) > 0.97


def test_cropping_while_back_projecting_equals_cropping_after(frame: CameraFrame) -> None:
    from cell.perception import crop_box

    lo, hi = np.array([0.3, -0.2, -0.01]), np.array([0.7, 0.2, 0.3])
    all_pts, all_idx = frame_to_world_points(frame)
    keep = crop_box(all_pts, lo, hi)
    pts, idx = frame_to_world_points(frame, box=(lo, hi))
    assert np.array_equal(idx, all_idx[keep])
    assert np.allclose(pts, all_pts[keep], atol=1e-12)
