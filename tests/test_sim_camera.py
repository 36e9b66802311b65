"""Simulated depth camera: intrinsics, metric depth against the known table height, noise."""

from __future__ import annotations

import numpy as np
import pytest

from cell.config import CellConfig
from robots.errors import HardwareError
from robots.settings import CameraConfig
from robots.sim.camera import SimCamera, intrinsics_from_config, look_at
from robots.sim.objects import find_object, list_objects
from robots.sim.world import SimWorld


@pytest.fixture(scope="module")
def world() -> SimWorld:
    w = SimWorld(CellConfig())
    yield w
    w.close()


def _cloud(frame) -> np.ndarray:  # type: ignore[no-untyped-def]
    K = frame.intrinsics
    v, u = np.nonzero(frame.depth > 0)
    z = frame.depth[v, u].astype(float)
    pts = np.stack([(u - K.cx) / K.fx * z, (v - K.cy) / K.fy * z, z, np.ones_like(z)], axis=1)
    return (frame.T_world_camera @ pts.T).T[:, :3]


def test_intrinsics_realsense_like() -> None:
    K = intrinsics_from_config(CameraConfig())
    assert (K.width, K.height) == (640, 480)
    assert 550 < K.fx < 650 and K.fx == K.fy  # D435 colour stream at 640x480: fx ~ 615
    assert K.cx == pytest.approx(319.5) and K.cy == pytest.approx(239.5)


def test_depth_matches_table_height(world: SimWorld) -> None:
    cam = SimCamera(world, world.config.camera)
    frame = cam.capture()
    assert frame.depth.dtype == np.float32 and frame.rgb.dtype == np.uint8
    assert frame.depth.shape == (480, 640) and frame.rgb.shape == (480, 640, 3)
    pts = _cloud(frame)
    cx, cy = world.config.world.work_area_center
    half = world.config.world.work_area_size / 2 - 0.02  # inside the marked outline
    inside = (np.abs(pts[:, 0] - cx) < half) & (np.abs(pts[:, 1] - cy) < half)
    assert inside.sum() > 10000
    z = pts[inside, 2]
    assert np.abs(z - world.table_height).max() < 0.003
    # the central pixel sees the target point (0.5, 0, 0) at the eye-target distance
    eye, target = np.array(world.config.camera.eye), np.array(world.config.camera.target)
    ray = (target - eye) / np.linalg.norm(target - eye)
    assert np.allclose(frame.T_world_camera[:3, 2], ray)


def test_object_projects_where_the_mask_is(world: SimWorld) -> None:
    """A cube's pixels (segmentation mask) back-project onto the cube's known top and sides."""
    cube = world.add_object(find_object(list_objects("primitives"), "cube_50"), (0.5, 0.0, 0.025))
    try:
        cam = SimCamera(world, world.config.camera)
        frame, mask = cam.capture_with_mask()
        sel = mask == cube.body_id
        assert sel.sum() > 500
        K = frame.intrinsics
        v, u = np.nonzero(sel)
        z = frame.depth[v, u].astype(float)
        pts = np.stack([(u - K.cx) / K.fx * z, (v - K.cy) / K.fy * z, z, np.ones_like(z)], axis=1)
        w_pts = (frame.T_world_camera @ pts.T).T[:, :3]
        lo, hi = np.array([0.475, -0.025, 0.0]), np.array([0.525, 0.025, 0.05])
        assert np.all(w_pts > lo - 0.004) and np.all(w_pts < hi + 0.004)
        assert np.percentile(w_pts[:, 2], 99) == pytest.approx(0.05, abs=0.002)
    finally:
        world.remove_object(cube.body_id)


def test_depth_noise_seeded_and_growing(world: SimWorld) -> None:
    base = CameraConfig(depth_noise=True, depth_noise_std=0.002, depth_quantisation=0.001, noise_seed=3)
    clean = SimCamera(world, CameraConfig()).capture().depth
    a = SimCamera(world, base).capture().depth
    b = SimCamera(world, base).capture().depth
    c = SimCamera(world, base.model_copy(update={"noise_seed": 4})).capture().depth
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    valid = (clean > 0) & (a > 0)
    err = (a - clean)[valid]
    assert 0.0005 < err.std() < 0.01
    q = a[valid] / 0.001
    assert np.allclose(q, np.round(q), atol=1e-3)  # quantised to 1 mm
    near, far = valid & (clean < 0.85), valid & (clean > 1.1)
    assert np.std((a - clean)[far]) > np.std((a - clean)[near])


def test_sky_is_no_return(world: SimWorld) -> None:
    up = SimCamera(world, CameraConfig(name="sky", eye=(0.5, 0.0, 0.5), target=(0.5, 0.0, 2.0))).capture()
    assert np.all(up.depth == 0.0)


def test_extra_cameras_and_pose(world: SimWorld) -> None:
    top = CameraConfig(name="top", eye=(0.5, 0.0, 0.9), target=(0.5, 0.0, 0.0))
    frame = SimCamera(world, top).capture()
    assert frame.camera_name == "top"
    # straight down: the centre pixel is 0.9 m from the table
    assert frame.depth[240, 320] == pytest.approx(0.9, abs=0.002)
    T = look_at(np.array([0.5, 0.0, 0.9]), np.array([0.5, 0.0, 0.0]))
    assert np.allclose(T[:3, 2], [0, 0, -1])
    assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3))


def test_egl_renderer_when_available(world: SimWorld) -> None:
    try:
        egl_world = SimWorld(CellConfig.model_validate({"sim": {"renderer": "egl"}}))
    except HardwareError as exc:
        pytest.skip(f"EGL not available here: {exc}")
    try:
        cam = SimCamera(egl_world, egl_world.config.camera)
        assert cam.uses_egl
        d_egl = cam.capture().depth
    finally:
        egl_world.close()
    tiny = SimCamera(world, world.config.camera)
    assert not tiny.uses_egl
    d_tiny = tiny.capture().depth
    both = (d_egl > 0) & (d_tiny > 0)
    assert both.mean() > 0.9
    assert np.median(np.abs(d_egl - d_tiny)[both]) < 0.002  # the two renderers agree closely


def test_egl_requested_on_a_tiny_world_is_an_error(world: SimWorld) -> None:
    with pytest.raises(HardwareError, match="sim.renderer"):
        SimCamera(world, world.config.camera, renderer="egl")


def test_kinect_preset() -> None:
    cfg = CameraConfig(model="kinect_v2")
    assert (cfg.width, cfg.height, cfg.near) == (512, 424, 0.5)
    K = intrinsics_from_config(cfg)
    assert K.fy == pytest.approx(212 / np.tan(np.radians(30)))  # Kinect v2 depth: 60 deg vertical
    assert CameraConfig(model="kinect_v2", width=256).width == 256  # explicit fields win
