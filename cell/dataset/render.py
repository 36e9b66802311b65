"""Point clouds of one object alone, rendered in PyBullet with the cell's camera model
(pinhole from CameraConfig, depth noise growing with z^2, depth quantisation: the same model and
intrinsics as robots.sim.camera.SimCamera) from several viewpoints around it; single views and
a fused full cloud (poses known, no ICP). SimCamera needs a whole SimWorld (robot, table) in
view; here the object must be alone, so a small renderer of its own is used.

The renderer owns its own DIRECT client. The object is drawn from the very mesh the grasps were
sampled on (uploaded as vertices), placed at the identity, so cloud and grasps share one frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from robots.settings.devices import CameraConfig
from robots.types import FloatArray


@dataclass(frozen=True)
class View:
    eye: FloatArray
    target: FloatArray
    points: FloatArray  # (K, 3) in the object frame


def view_poses(
    centre: FloatArray,
    n: int,
    rng: np.random.Generator,
    distance: tuple[float, float],
    elevation_deg: tuple[float, float],
) -> list[tuple[FloatArray, FloatArray]]:
    """n (eye, target) pairs spread in azimuth around ``centre`` (jittered), above it."""
    az0 = rng.uniform(0, 2 * np.pi)
    out = []
    for i in range(n):
        az = az0 + 2 * np.pi * i / n + rng.uniform(-0.3, 0.3) * np.pi / n
        el = np.deg2rad(rng.uniform(*elevation_deg))
        d = rng.uniform(*distance)
        eye = centre + d * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        out.append((eye, np.asarray(centre, float).copy()))
    return out


def apply_depth_noise(depth: FloatArray, cam: CameraConfig, rng: np.random.Generator) -> FloatArray:
    """The cell camera's depth noise: Gaussian with std depth_noise_std * z^2 (std given at
    1 m), then quantised to depth_quantisation. Invalid pixels (0) stay 0."""
    z = np.asarray(depth, float).copy()
    valid = z > 0
    if cam.depth_noise and cam.depth_noise_std > 0:
        z[valid] += rng.normal(size=int(valid.sum())) * cam.depth_noise_std * z[valid] ** 2
    if cam.depth_noise and cam.depth_quantisation > 0:
        z[valid] = np.round(z[valid] / cam.depth_quantisation) * cam.depth_quantisation
    z[~valid] = 0.0
    z[(z < cam.near) | (z > cam.far)] = 0.0  # as robots.sim.camera: out of range = no return
    return z


class ObjectRenderer:
    """Renders single objects; one per worker process (it owns a pybullet DIRECT client)."""

    def __init__(self, cam: CameraConfig) -> None:
        import pybullet as pb

        self.pb = pb
        self.cam = cam
        self.client = pb.connect(pb.DIRECT)
        self._body: int | None = None

    def close(self) -> None:
        if self.client >= 0:
            self.pb.disconnect(physicsClientId=self.client)
            self.client = -1

    def __enter__(self) -> ObjectRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def set_mesh(self, mesh: trimesh.Trimesh) -> None:
        pb = self.pb
        if self._body is not None:
            pb.removeBody(self._body, physicsClientId=self.client)
        vis = pb.createVisualShape(
            pb.GEOM_MESH,
            vertices=np.asarray(mesh.vertices, float).tolist(),
            indices=np.asarray(mesh.faces, int).reshape(-1).tolist(),
            physicsClientId=self.client,
        )
        if vis < 0:
            raise RuntimeError("pybullet could not create the object's visual shape")
        self._body = pb.createMultiBody(baseMass=0, baseVisualShapeIndex=vis, physicsClientId=self.client)

    def depth_image(self, eye: FloatArray, target: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Metric depth (H x W, 0 = no return) and the camera's optical-frame pose T_world_cam."""
        pb, cam = self.pb, self.cam
        fwd = np.asarray(target, float) - np.asarray(eye, float)
        fwd /= np.linalg.norm(fwd)
        up = np.array([0.0, 0.0, 1.0]) if abs(fwd[2]) < 0.99 else np.array([1.0, 0.0, 0.0])
        view = pb.computeViewMatrix(list(eye), list(target), list(up), physicsClientId=self.client)
        proj = pb.computeProjectionMatrixFOV(
            cam.fov_y_deg, cam.width / cam.height, cam.near, cam.far, physicsClientId=self.client
        )
        _, _, _, dbuf, _ = pb.getCameraImage(
            cam.width,
            cam.height,
            view,
            proj,
            renderer=pb.ER_TINY_RENDERER,
            flags=pb.ER_NO_SEGMENTATION_MASK,
            physicsClientId=self.client,
        )
        d = np.asarray(dbuf, float).reshape(cam.height, cam.width)
        z = cam.far * cam.near / (cam.far - (cam.far - cam.near) * d)
        z[z >= 0.999 * cam.far] = 0.0  # background (the buffer reads just below 1)
        # optical frame: z forward, x right, y down
        right = np.cross(fwd, up)
        right /= np.linalg.norm(right)
        down = np.cross(fwd, right)
        T = np.eye(4)
        T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = right, down, fwd, eye
        return z, T

    def cloud(self, eye: FloatArray, target: FloatArray, rng: np.random.Generator) -> FloatArray:
        """One noisy view as points in the object (= world) frame."""
        cam = self.cam
        z, T = self.depth_image(eye, target)
        z = apply_depth_noise(z, cam, rng)
        fy = 0.5 * cam.height / np.tan(np.deg2rad(cam.fov_y_deg) / 2)
        fx = fy  # square pixels (pybullet's projection uses the aspect ratio)
        v, u = np.nonzero(z > 0)
        zz = z[v, u]
        pc = np.stack([(u + 0.5 - 0.5 * cam.width) / fx * zz, (v + 0.5 - 0.5 * cam.height) / fy * zz, zz], axis=1)
        return pc @ T[:3, :3].T + T[:3, 3]

    def views(
        self,
        mesh: trimesh.Trimesh,
        n: int,
        rng: np.random.Generator,
        distance: tuple[float, float],
        elevation_deg: tuple[float, float],
    ) -> list[View]:
        self.set_mesh(mesh)
        centre = np.asarray(mesh.bounding_box.centroid, float)
        return [View(e, t, self.cloud(e, t, rng)) for e, t in view_poses(centre, n, rng, distance, elevation_deg)]


def voxel_downsample(points: FloatArray, voxel: float) -> FloatArray:
    """One point per voxel, the centroid of its points (open3d's voxel_down_sample, the same
    call as cell.perception uses)."""
    if voxel <= 0 or len(points) == 0:
        return np.asarray(points, float)
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, float)))
    return np.asarray(pcd.voxel_down_sample(voxel).points)


def fuse(views: list[View], voxel: float) -> FloatArray:
    """The full cloud: all views together (same frame), voxel-downsampled."""
    pts = np.concatenate([v.points for v in views]) if views else np.zeros((0, 3))
    return voxel_downsample(pts, voxel)
