"""Bad input to `cell detect --cloud/--depth` and `cell.detect_grasps` is a UserError naming the
file, field or argument, never a traceback from numpy, PIL or open3d, and never silently cast
(each case below was a traceback or was accepted before; found by a review of the inputs)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import cell
from cell.cli import app
from cell.detection.inputs import read_cloud, read_depth, read_extrinsics, read_intrinsics
from cell.errors import UserError

K = {"fx": 600.0, "fy": 600.0, "cx": 32.0, "cy": 24.0, "width": 64, "height": 48}


def _cloud(n: int = 500) -> np.ndarray:
    rng = np.random.default_rng(0)
    return np.column_stack([rng.uniform(0.3, 0.7, n), rng.uniform(-0.2, 0.2, n), rng.uniform(0.0, 0.1, n)])


def _write_ply(path: Path, pts: np.ndarray) -> None:
    props = "".join(f"property float {a}\n" for a in "xyz")
    head = f"ply\nformat ascii 1.0\nelement vertex {len(pts)}\n{props}end_header\n"
    path.write_text(head + "".join(f"{x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in pts))


def test_unreadable_or_odd_cloud_files_are_named(tmp_path: Path) -> None:
    good = tmp_path / "good.npz"
    np.savez(good, points=_cloud())
    cases = {
        "cut.npz": good.read_bytes()[: len(good.read_bytes()) // 2],
        "garbage.npz": b"\x00\x13not a zip at all" * 20,
        "empty.npz": b"",
    }
    for name, data in cases.items():
        (tmp_path / name).write_bytes(data)
        with pytest.raises(UserError, match=f"{name}: not a readable .npz cloud"):
            read_cloud(tmp_path / name)
    np.savez(tmp_path / "text.npz", points=np.array([["a", "b", "c"]]))
    np.savez(tmp_path / "complex.npz", points=_cloud(10) + 1j)
    np.savez(tmp_path / "objects.npz", points=np.array([[1, 2, 3]], dtype=object))
    for name in ("text.npz", "complex.npz", "objects.npz"):
        with pytest.raises(UserError, match=f"{name}"):
            read_cloud(tmp_path / name)
    pts = _cloud(400)
    _write_ply(tmp_path / "whole.ply", pts)
    assert len(read_cloud(tmp_path / "whole.ply")[0]) == 400
    text = (tmp_path / "whole.ply").read_text()
    (tmp_path / "cut.ply").write_text(text[: int(len(text) * 0.8)])
    with pytest.raises(UserError, match=r"cut.ply: its header declares 400 rows, the file has 32\d \(truncated"):
        read_cloud(tmp_path / "cut.ply")
    import open3d as o3d

    o3d.io.write_point_cloud(str(tmp_path / "bin.ply"), o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts)))
    assert len(read_cloud(tmp_path / "bin.ply")[0]) == 400
    data = (tmp_path / "bin.ply").read_bytes()
    (tmp_path / "bincut.ply").write_bytes(data[: int(len(data) * 0.8)])
    with pytest.raises(UserError, match=r"bincut.ply: its header declares \d+ bytes of data, the file has"):
        read_cloud(tmp_path / "bincut.ply")


def test_unreadable_depth_images_and_bad_camera_files_are_named(tmp_path: Path) -> None:
    from PIL import Image

    k = read_intrinsics(_json(tmp_path / "K.json", K))
    png = tmp_path / "d.png"
    Image.fromarray(np.full((48, 64), 700, dtype=np.uint16)).save(png)
    assert read_depth(png, k).shape == (48, 64)
    (tmp_path / "cut.png").write_bytes(png.read_bytes()[:60])
    (tmp_path / "json.png").write_text('{"not": "an image"}')
    np.save(tmp_path / "text.npy", np.array([["a"] * 64] * 48))
    for name in ("cut.png", "json.png", "text.npy"):
        with pytest.raises(UserError, match=f"depth image .*{name}"):
            read_depth(tmp_path / name, k)
    kbad = [({**K, "fx": "615"}, "fx must be a finite number"), ({**K, "width": 64.5}, "whole"),
            ({**K, "cx": float("inf")}, "cx must be a finite number"), ({**K, "fy": True}, "fy")]  # fmt: skip
    for bad, says in kbad:
        with pytest.raises(UserError, match=says):
            read_intrinsics(_json(tmp_path / "Kbad.json", bad))
    T = np.eye(4)
    T[:3, 3] = (0.5, 0.0, 0.9)
    assert np.allclose(read_extrinsics(_json(tmp_path / "T.json", T.tolist())), T)
    mm = T.copy()
    mm[:3, 3] *= 1000.0  # the translation in millimetres
    for bad, says in ((mm.tolist(), "looks like millimetres"), ([["a"] * 4] * 4, "matrix of numbers"),
                      ([[1, 0, 0], [0, 1]], "matrix of numbers"), ("eye", "matrix of numbers")):  # fmt: skip
        with pytest.raises(UserError, match=says):
            read_extrinsics(_json(tmp_path / "Tbad.json", bad))


def _json(path: Path, data: object) -> Path:
    path.write_text(json.dumps(data))
    return path


def test_the_python_api_names_a_bad_argument() -> None:
    pts = _cloud()
    bad = [
        (dict(points=[["a", "b", "c"]]), "points must be real numbers"),
        (dict(points=pts, frame="camera", T_world_camera="eye"), "matrix of numbers"),
        (dict(points=pts, colors=np.zeros((len(pts), 2))), r"colors must be N x 3"),
        (dict(points=pts, colors="red"), "colors must be"),
        (dict(points=pts, crop=([0, 0], [1, 1])), "crop must be"),
        (dict(points=pts, crop=([1, 1, 1], [0, 0, 0])), "lower corner must be below"),
        (dict(points=pts, crop=([0, 0, float("nan")], [1, 1, 1])), "crop must be"),
        (dict(points=pts, config={"scene": {}}), "config must be a cell.config.CellConfig"),
        (dict(points=pts, seed=-1), "seed must be an integer >= 0"),
        (dict(points=pts, seed=1.5), "seed must be an integer >= 0"),
        (dict(points=pts, table_height=float("nan")), "table_height must be finite"),
        (dict(points=pts, table_height="low"), "table_height must be a number"),
        (dict(points=pts, units="mm"), "looks like metres"),  # a scene in metres said to be mm: 0.5 mm across
    ]
    for kw, says in bad:
        with pytest.raises(UserError, match=says):
            cell.detect_grasps(**{"scorer": "none", **kw})  # type: ignore[arg-type]


def test_the_cli_refuses_a_non_finite_table_height_and_a_folder_as_output(tmp_path: Path) -> None:
    np.savez(tmp_path / "c.npz", points=_cloud())
    r = CliRunner().invoke(app, ["detect", "--cloud", str(tmp_path / "c.npz"), "--table-height", "nan"])
    assert isinstance(r.exception, UserError) and "table_height must be finite" in str(r.exception)
    r = CliRunner().invoke(app, ["detect", "--cloud", str(tmp_path / "c.npz"), "--json", str(tmp_path)])
    assert isinstance(r.exception, UserError) and "is a folder: give the file to write" in str(r.exception)


def test_points_left_out_and_a_table_not_found_are_said(tmp_path: Path) -> None:
    """Before: NaN rows were dropped without a word, and 'table found' was printed after 'no table seen'."""
    pts = _cloud()
    pts[:7, 1] = np.nan
    pts[7, 2] = np.inf
    found = cell.detect_grasps(pts, scorer="none")
    assert found.dropped_points == 8 and found.to_json()["dropped_points"] == 8
    np.savez(tmp_path / "c.npz", points=pts)
    r = CliRunner().invoke(app, ["detect", "--cloud", str(tmp_path / "c.npz")])
    assert "8 points with a NaN or inf coordinate left out" in r.output, r.output
    np.savez(tmp_path / "sky.npz", points=np.random.default_rng(1).uniform(-1, 1, (300, 3)))  # no plane in it
    r = CliRunner().invoke(app, ["detect", "--cloud", str(tmp_path / "sky.npz")])
    assert "table not found" in r.output and "table found" not in r.output, r.output


def test_a_depth_scale_that_is_off_points_at_k_json_not_at_units(tmp_path: Path) -> None:
    """Before: the advice was '--units mm', which --depth refuses."""
    from PIL import Image

    from cell.detection.inputs import load_input

    Image.fromarray(np.full((48, 64), 700, dtype=np.uint16)).save(tmp_path / "d.png")  # 700 mm
    k = _json(tmp_path / "K.json", {**K, "depth_scale": 1.0})  # said to be metres per unit
    with pytest.raises(UserError, match=r"depth_scale 1.0 .*K.json.*likely wrong"):
        load_input(None, tmp_path / "d.png", k, None, None, "m")
    ok = load_input(None, tmp_path / "d.png", _json(tmp_path / "K2.json", {**K, "depth_scale": 0.001}), None, None, "m")
    assert np.allclose(ok.points[:, 2], 0.7)
