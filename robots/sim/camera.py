"""Simulated RGB-D camera: pinhole intrinsics from the config's vertical field of view and size,
metric depth from the OpenGL depth buffer, optional noise (Gaussian growing with z^2, then
quantisation) from a seeded stream. TinyRenderer by default; the EGL plugin when selected."""

from __future__ import annotations

import math

import numpy as np
import pybullet as p
from numpy.typing import NDArray

from robots.errors import HardwareError
from robots.hal import DepthCamera
from robots.settings import CameraConfig
from robots.sim.world import SimWorld
from robots.types import CameraFrame, CameraIntrinsics, CameraSpecs, FloatArray

BACKGROUND_FRACTION = 0.999  # depth at or beyond this fraction of `far` counts as no return


def intrinsics_from_config(cfg: CameraConfig) -> CameraIntrinsics:
    fy = (cfg.height / 2.0) / math.tan(math.radians(cfg.fov_y_deg) / 2.0)
    # OpenGL pixel centres sit at half-integers of the NDC grid: cx = W/2 - 0.5 in index coordinates
    return CameraIntrinsics(
        width=cfg.width, height=cfg.height, fx=fy, fy=fy, cx=cfg.width / 2.0 - 0.5, cy=cfg.height / 2.0 - 0.5
    )


def look_at(eye: FloatArray, target: FloatArray) -> FloatArray:
    """T_world_camera of the optical frame (z forward, x right, y down) looking from eye to target."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = target - eye
    if np.linalg.norm(z) < 1e-9:
        raise ValueError(f"camera eye {eye.tolist()} and target coincide")
    z /= np.linalg.norm(z)
    up = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.999 else np.array([1.0, 0.0, 0.0])
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


class SimCamera(DepthCamera):
    """Usable on its own (e.g. rendering single objects for the dataset) or inside a SimCell."""

    def __init__(self, world: SimWorld, cfg: CameraConfig, *, renderer: str | None = None) -> None:
        self.world = world
        self.cfg = cfg
        self.renderer_name = renderer or world.config.sim.renderer
        self.intrinsics = intrinsics_from_config(cfg)
        self.specs = CameraSpecs(
            name=cfg.name,
            intrinsics=self.intrinsics,
            min_depth=cfg.near,
            max_depth=cfg.far,
            depth_noise_std=cfg.depth_noise_std if cfg.depth_noise else 0.0,
        )
        self._rng = np.random.default_rng(cfg.noise_seed)
        self.set_pose(look_at(np.array(cfg.eye), np.array(cfg.target)))
        a = cfg.width / cfg.height
        self._proj = p.computeProjectionMatrixFOV(cfg.fov_y_deg, a, cfg.near, cfg.far)
        self._renderer = self._select_renderer()

    def _select_renderer(self) -> int:
        name = self.renderer_name
        if name not in ("tiny", "egl", "auto"):
            raise HardwareError(f"unknown renderer {name!r} (tiny, egl, auto)")
        if self.world.egl_active:
            # once the EGL plugin is loaded it serves every getCameraImage call of that client
            return p.ER_BULLET_HARDWARE_OPENGL
        if name == "egl":
            raise HardwareError(
                "renderer 'egl' needs the EGL plugin loaded when the world is built: set sim.renderer = 'egl'"
            )
        return p.ER_TINY_RENDERER

    @property
    def uses_egl(self) -> bool:
        return self._renderer == p.ER_BULLET_HARDWARE_OPENGL

    def set_pose(self, T_world_camera: FloatArray) -> None:
        """Move the camera (optical frame pose); the next capture renders from there."""
        self.T_world_camera = np.asarray(T_world_camera, float).copy()
        T_gl = self.T_world_camera.copy()
        T_gl[:3, 1:3] *= -1.0  # OpenGL camera: y up, looking down -z
        self._view = np.linalg.inv(T_gl).T.reshape(-1).tolist()  # column-major for PyBullet

    def _render(self, segmentation: bool) -> tuple[NDArray[np.uint8], NDArray[np.float32], NDArray[np.int32] | None]:
        cfg = self.cfg
        flags = 0 if segmentation else p.ER_NO_SEGMENTATION_MASK
        _, _, rgba, zbuf, seg = p.getCameraImage(
            cfg.width,
            cfg.height,
            viewMatrix=self._view,
            projectionMatrix=self._proj,
            renderer=self._renderer,
            flags=flags,
            physicsClientId=self.world.client,
        )
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(cfg.height, cfg.width, 4)[:, :, :3].copy()
        zb = np.asarray(zbuf, dtype=np.float64).reshape(cfg.height, cfg.width)
        n, f = cfg.near, cfg.far
        depth = f * n / (f - (f - n) * zb)
        # background (no return): TinyRenderer clears to 0.9999999 (float32), not 1.0
        depth[(zb >= 1.0 - 1e-6) | (depth >= BACKGROUND_FRACTION * f)] = 0.0
        if cfg.depth_noise:
            depth = self._noisy(depth)
        mask = np.asarray(seg, dtype=np.int32).reshape(cfg.height, cfg.width) if segmentation else None
        return rgb, depth.astype(np.float32), mask

    def _noisy(self, depth: FloatArray) -> FloatArray:
        cfg = self.cfg
        valid = depth > 0
        out = depth + self._rng.standard_normal(depth.shape) * cfg.depth_noise_std * depth**2
        if cfg.depth_quantisation > 0:
            out = np.round(out / cfg.depth_quantisation) * cfg.depth_quantisation
        out[~valid] = 0.0
        out[(out < cfg.near) | (out > cfg.far)] = 0.0
        return out

    def capture(self) -> CameraFrame:
        rgb, depth, _ = self._render(segmentation=False)
        return self._frame(rgb, depth)

    def capture_with_mask(self) -> tuple[CameraFrame, NDArray[np.int32]]:
        """Frame plus PyBullet's segmentation mask (body id per pixel, -1 background): ground
        truth, for dataset generation and scoring only."""
        rgb, depth, mask = self._render(segmentation=True)
        assert mask is not None
        return self._frame(rgb, depth), mask & ((1 << 24) - 1) if mask.max() >= (1 << 24) else mask

    def _frame(self, rgb: NDArray[np.uint8], depth: NDArray[np.float32]) -> CameraFrame:
        return CameraFrame(
            rgb=rgb,
            depth=depth,
            intrinsics=self.intrinsics,
            T_world_camera=self.T_world_camera.copy(),
            timestamp=self.world.time,
            camera_name=self.cfg.name,
        )
