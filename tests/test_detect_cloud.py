"""Grasp detection on your own cloud (`cell detect --cloud/--depth`, `cell.detect_grasps`): a cloud
sampled from open3d meshes gives the same grasps in the world frame in metres as in a camera
frame in millimetres after the documented conversion; clouds and depth images saved from the
simulated camera give the same grasps through every file format; millimetres said to be metres
are refused."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import cell
from cell.cli import app
from cell.errors import UserError
from cell.replay.rrd import read_blueprint

TABLE_Z = 0.02  # the table top of the mesh scene, world frame (m)


def _look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """T_world_camera of an optical frame (x right, y down, z forward) at ``eye`` facing ``target``."""
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, y, z])
    T[:3, 3] = eye
    return T


def _mesh_scene() -> np.ndarray:
    """Points on a table top with a box, a cylinder and a sphere on it (open3d meshes, world, m)."""
    import open3d as o3d

    table = o3d.geometry.TriangleMesh.create_box(0.5, 0.5, 0.02).translate((0.2, -0.25, TABLE_Z - 0.02))
    box = o3d.geometry.TriangleMesh.create_box(0.05, 0.04, 0.09).translate((0.42, -0.05, TABLE_Z))
    cyl = o3d.geometry.TriangleMesh.create_cylinder(radius=0.03, height=0.08).translate((0.55, 0.08, TABLE_Z + 0.04))
    ball = o3d.geometry.TriangleMesh.create_sphere(radius=0.035).translate((0.35, 0.1, TABLE_Z + 0.035))
    rng = np.random.default_rng(3)
    parts = []
    for mesh, n in ((table, 40000), (box, 6000), (cyl, 6000), (ball, 5000)):
        v, f = np.asarray(mesh.vertices), np.asarray(mesh.triangles)
        tri = v[f]
        area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        pick = rng.choice(len(f), n, p=area / area.sum())
        a, b = rng.random((2, n, 1))
        flip = (a + b) > 1
        a, b = np.where(flip, 1 - a, a), np.where(flip, 1 - b, b)
        t = tri[pick]
        parts.append(t[:, 0] + a * (t[:, 1] - t[:, 0]) + b * (t[:, 2] - t[:, 0]))
    return np.vstack(parts)


def _same(a, b) -> None:
    assert len(a.grasps) == len(b.grasps) > 10
    pa = np.array([g.T_world_grasp for g in a.grasps])
    pb = np.array([g.T_world_grasp for g in b.grasps])
    assert np.allclose(pa, pb, atol=1e-6)
    assert np.allclose([g.width for g in a.grasps], [g.width for g in b.grasps], atol=1e-7)
    assert np.allclose([g.score for g in a.grasps], [g.score for g in b.grasps], atol=1e-6)


def test_a_mesh_cloud_gives_the_same_grasps_in_world_metres_and_camera_millimetres() -> None:
    world = _mesh_scene()
    T = _look_at(np.array([0.75, -0.45, 0.65]), np.array([0.45, 0.0, TABLE_Z]))
    in_world = cell.detect_grasps(world, viewpoint=T[:3, 3], scorer="antipodal")
    assert in_world.ok and in_world.table_found
    assert abs(in_world.to_json()["table"]["height"] - TABLE_Z) < 0.002  # the table found where it is
    # the documented conversion: p_camera = R^T (p_world - t), then metres -> millimetres
    cam_mm = 1000.0 * ((world - T[:3, 3]) @ T[:3, :3])
    in_camera = cell.detect_grasps(cam_mm, frame="camera", units="mm", T_world_camera=T, scorer="antipodal")
    _same(in_world, in_camera)
    # every grasp on an object, not on the table: its centre above the table top
    z = np.array([g.position[2] for g in in_world.grasps])
    assert (z > TABLE_Z).all()
    # millimetres read as metres: refused, with the fix in the message
    with pytest.raises(UserError, match="millimetres.*--units mm"):
        cell.detect_grasps(cam_mm, frame="camera", T_world_camera=T)
    # the table given instead of found
    given = cell.detect_grasps(world, viewpoint=T[:3, 3], table_height=TABLE_Z, scorer="none")
    assert given.ok and not given.table_found and given.to_json()["table"]["height"] == pytest.approx(TABLE_Z)
    with pytest.raises(UserError, match="T_world_camera|extrinsics"):
        cell.detect_grasps(cam_mm, frame="camera", units="mm")


def _sim_frame():
    from cell.config import CellConfig
    from cell.experiment.sim.scenes import build_scene, scene_rng
    from robots.sim.backend import make_backend

    cfg = CellConfig().model_copy(deep=True)
    cfg = cfg.model_copy(update={"scene": cfg.scene.model_copy(update={"protocol": "pile", "objects": 3, "seed": 4})})
    sim = make_backend(cfg)
    try:
        build_scene(sim.world, cfg.scene, scene_rng(4))
        return sim.camera.capture(), float(sim.world.table_height), cfg
    finally:
        sim.close()


@pytest.mark.slow
def test_clouds_saved_from_the_simulated_camera_give_the_same_grasps_in_every_format(tmp_path: Path) -> None:
    from PIL import Image

    from cell.perception.backproject import depth_to_camera_points

    frame, table_z, cfg = _sim_frame()
    k = frame.intrinsics
    depth_mm = np.round(np.nan_to_num(frame.depth, nan=0.0) * 1000.0).astype(np.uint16)  # as a driver writes it
    Image.fromarray(depth_mm).save(tmp_path / "depth.png")
    K = {"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy, "width": k.width, "height": k.height, "depth_scale": 0.001}
    (tmp_path / "K.json").write_text(json.dumps(K))
    T = np.asarray(frame.T_world_camera)
    (tmp_path / "T.json").write_text(json.dumps({"T_world_camera": T.tolist()}))
    cx, cy = cfg.world.work_area_center
    h = cfg.world.work_area_size / 2 + 0.05
    crop = f"{cx - h},{cy - h},{table_z - 0.05},{cx + h},{cy + h},{table_z + 0.3}"
    common = ["--crop", crop, "--scorer", "antipodal"]

    def detect(*args: str) -> dict:
        out = tmp_path / f"g{len(list(tmp_path.glob('g*.json')))}.json"
        res = CliRunner().invoke(app, ["detect", *args, *common, "--json", str(out)])
        assert res.exit_code == 0, res.output
        return json.loads(out.read_text())

    rrd = tmp_path / "d.rrd"
    a = detect("--depth", str(tmp_path / "depth.png"), "--intrinsics", str(tmp_path / "K.json"),
               "--extrinsics", str(tmp_path / "T.json"), "--rerun", str(rrd))  # fmt: skip
    assert a["ok"] and len(a["grasps"]) > 10 and abs(a["table"]["height"] - table_z) < 0.005
    for g in a["grasps"]:
        x, y, z = g["position"]
        assert abs(x - cx) < h and abs(y - cy) < h and z > table_z  # on the pile, above the table
        assert np.allclose(np.asarray(g["pose"])[:3, 3], g["position"], atol=1e-6)
    # the same depth as a camera-frame cloud in millimetres (.ply) and a world-frame cloud (.npz)
    cam, _ = depth_to_camera_points(depth_mm * 0.001, k.fx, k.fy, k.cx, k.cy)
    import open3d as o3d

    o3d.io.write_point_cloud(
        str(tmp_path / "scan.ply"), o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cam * 1000))
    )
    b = detect("--cloud", str(tmp_path / "scan.ply"), "--units", "mm", "--extrinsics", str(tmp_path / "T.json"))
    np.savez(tmp_path / "scan.npz", points=cam @ T[:3, :3].T + T[:3, 3])
    # world points: the extrinsic only says where they were seen from (normals face the camera)
    c = detect("--cloud", str(tmp_path / "scan.npz"), "--frame", "world", "--extrinsics", str(tmp_path / "T.json"))
    for other in (b, c):
        assert len(other["grasps"]) == len(a["grasps"])
        for ga, gb in zip(a["grasps"], other["grasps"], strict=True):
            assert np.allclose(ga["position"], gb["position"], atol=2e-6)  # .ply stores float64: exact
            assert ga["score"] == pytest.approx(gb["score"], abs=1e-6)
    # the .npz read as the camera frame without an extrinsic, and a millimetre cloud as metres: refused
    res = CliRunner().invoke(
        app, ["detect", "--cloud", str(tmp_path / "scan.ply"), "--extrinsics", str(tmp_path / "T.json")]
    )
    assert res.exit_code != 0 and "millimetres" in str(res.exception)
    bp = read_blueprint(rrd)  # the detection's own layout
    assert bp is not None and {v.name for v in bp.views} == {"Detection", "Summary"}
