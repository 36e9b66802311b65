"""`cell scene`: files written, and bad input answered with one line (exit 2), no traceback."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from cell.cli import app
from cell.cli.exits import run_cli


def _cell(monkeypatch: pytest.MonkeyPatch, *args: str) -> int:
    monkeypatch.setattr(sys, "argv", ["cell", *args])
    return run_cli(app)


def test_scene_writes_images_and_json(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    img, js = tmp_path / "scene.png", tmp_path / "out" / "scene.json"
    rc = _cell(
        monkeypatch,
        "scene",
        "--protocol",
        "packed",
        "--objects",
        "3",
        "--seed",
        "7",
        "--object-set",
        "primitives",
        "--image",
        str(img),
        "--json",
        str(js),
    )
    assert rc == 0
    rgb = np.asarray(Image.open(img))
    depth = np.asarray(Image.open(tmp_path / "scene_depth.png"))
    assert rgb.shape == (480, 640, 3) and depth.dtype == np.uint16
    assert 700 < np.median(depth[depth > 0]) < 1200  # mm: the table seen from ~0.9 m
    data = json.loads(js.read_text())
    assert data["protocol"] == "packed" and data["seed"] == 7 and len(data["objects"]) == 3
    area = data["work_area"]
    for o in data["objects"]:
        assert len(o["position"]) == 3 and len(o["quaternion_xyzw"]) == 4
        assert all(a <= b for a, b in zip(o["aabb_min"], o["aabb_max"], strict=True))
        # packed: upright on the table, inside the work area
        assert o["aabb_min"][2] > data["table_height"] - 0.005
        for i in (0, 1):
            assert abs(o["position"][i] - area["center"][i]) <= area["size"] / 2
    assert np.array(data["camera"]["K"]).shape == (3, 3)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--object-set", "lego"], "scene.object_set = 'lego'"),
        (["--object-set", "ycb", "--objects-dir", "/nonexistent/ycb"], "/nonexistent/ycb does not exist"),
        (["--objects", "0"], "scene.objects = 0"),
        (["--protocol", "packed", "--objects", "30", "--object-set", "primitives"], "packed: placed"),
        (["--set", "backend=nope", "--set", "scene.seed=x"], "scene.seed"),
    ],
)
def test_scene_bad_input_one_line(
    args: list[str], message: str, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    rc = _cell(monkeypatch, "scene", *args)
    err = capsys.readouterr().err
    assert rc == 2
    assert message in err and "Traceback" not in err


def test_empty_objects_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    rc = _cell(monkeypatch, "scene", "--object-set", "ycb", "--objects-dir", str(tmp_path))
    assert rc == 2 and "holds no *.urdf" in capsys.readouterr().err


def test_unknown_backend_is_a_clear_error() -> None:
    from cell.config import CellConfig
    from robots.errors import BackendNotFoundError
    from robots.registry import make_cell

    with pytest.raises(BackendNotFoundError, match="unknown backend 'nope'.*pybullet"):
        make_cell(CellConfig(backend="nope"))


def test_gui_without_display(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    rc = _cell(monkeypatch, "scene", "--gui")
    assert rc == 2 and "needs a display" in capsys.readouterr().err
