"""Bad input gets an error naming the file, field or value, never a traceback, never silent
acceptance (issue #19, the list of inputs found by a hostile user)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch

from cell.cli import app
from cell.cli.exits import run_cli
from cell.config import ConfigError, load_config
from cell.scoring.pointnet import PointNetGPD
from cell.scoring.weights import WeightsError, load_weights, save_weights
from robots.errors import SetupError
from robots.sim.objects import list_objects


def _cli(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture, *args: str) -> tuple[int, str]:
    monkeypatch.setattr(sys, "argv", ["cell", *args])
    rc = run_cli(app)
    out = capsys.readouterr()
    return rc, out.out + out.err


def test_a_non_utf8_config_file_is_named(tmp_path: Path) -> None:
    f = tmp_path / "bad.toml"
    f.write_bytes(b"[scene]\nobjects = 3 # \xff\xfe\n")
    with pytest.raises(ConfigError, match=r"bad\.toml.*UTF-8"):
        load_config(f)


def test_an_out_path_that_is_a_file_is_named(monkeypatch, capsys, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    f = tmp_path / "a_file"
    f.write_text("x")
    for out in (f, f / "under"):
        rc, text = _cli(monkeypatch, capsys, "run", "--scorer", "random", "--no-rerun", "--out", str(out))
        assert rc == 2 and "is a file, not a folder" in text and "Traceback" not in text


def test_an_out_folder_that_holds_other_things_is_refused(monkeypatch, capsys, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """Before: a run into a folder holding a summary.json of something else overwrote it, and a
    single-scorer run into a comparison folder hid its sub-runs from `cell report`."""
    out = tmp_path / "stuff"
    out.mkdir()
    (out / "summary.json").write_text("{}")
    (out / "pointnetgpd").mkdir()
    rc, text = _cli(monkeypatch, capsys, "run", "--scorer", "random", "--rounds", "1", "--no-rerun", "--out", str(out))
    assert rc == 2 and "is not empty (pointnetgpd, summary.json) and holds no run" in text, text
    assert (out / "summary.json").read_text() == "{}" and "Traceback" not in text
    from cell.config import CellConfig
    from cell.experiment.runfolder import RunFolder

    began = tmp_path / "began"  # what a resumed comparison leaves for a scorer that never began
    began.mkdir()
    (began / "config.toml").write_text("")
    (began / "resumes.jsonl").write_text('{"rounds_to_run": [0]}\n')
    RunFolder(began, CellConfig()).close()


def test_an_empty_scorer_list_is_refused(monkeypatch, capsys, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    rc, text = _cli(monkeypatch, capsys, "run", "--scorer", ",", "--out", str(tmp_path / "r"))
    assert rc == 2 and "--scorer" in text
    assert not (tmp_path / "r").exists()


# --- weights -------------------------------------------------------------------------------------
def _weights(tmp_path: Path, meta: dict, nan: bool = False) -> Path:
    net = PointNetGPD(int(meta.get("classes", 2)) if isinstance(meta.get("classes"), int) else 2)
    if nan:
        with torch.no_grad():
            next(net.parameters()).fill_(float("nan"))
    f = tmp_path / "w.pt"
    state = {k: v.detach().clone() for k, v in net.state_dict().items()}
    torch.save({"format": "cell.scoring.weights/1", "meta": meta, "state_dict": state}, f)
    return f


@pytest.mark.parametrize(
    "meta,match",
    [
        ({"model": "pointnetgpd", "classes": 2, "points": "many"}, "points = 'many'"),
        ({"model": "pointnetgpd", "points": 256}, "classes = None"),
        ({"model": "pointnetgpd", "classes": 2, "points": -5}, "points = -5"),
    ],
)
def test_bad_weights_metadata_is_named(tmp_path: Path, meta: dict, match: str) -> None:
    with pytest.raises(WeightsError, match=match):
        load_weights(_weights(tmp_path, meta))


def test_nan_weights_are_refused(tmp_path: Path) -> None:
    with pytest.raises(WeightsError, match="NaN or inf"):
        load_weights(_weights(tmp_path, {"model": "pointnetgpd", "classes": 2, "points": 256}, nan=True))


def test_a_3_class_file_under_a_2_class_config_is_refused(monkeypatch, capsys, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    f = tmp_path / "p3.pt"
    save_weights(f, PointNetGPD(3), {"model": "pointnetgpd", "classes": 3, "points": 256})
    rc, text = _cli(monkeypatch, capsys, "run", "--scorer", "pointnetgpd-2", "--no-rerun", "--out",
                    str(tmp_path / "r"), "--set", f'scoring.weights="{f}"')  # fmt: skip
    assert rc == 2 and "3-class model, 2 classes were asked for" in text
    assert not (tmp_path / "r").exists()  # a failed start leaves no half-made run folder


# --- object models -----------------------------------------------------------------------------
def _urdf(folder: Path, name: str, mesh: str) -> None:
    (folder / f"{name}.urdf").write_text(
        f'<robot name="{name}"><link name="l"><collision><geometry><mesh filename="{mesh}"/></geometry>'
        f'</collision><visual><geometry><mesh filename="{mesh}"/></geometry></visual></link></robot>'
    )


@pytest.mark.parametrize("content", [b"", b"this is not a mesh\x00\x01", b"v 0 0 0\nv 1 0 0\n"])
def test_garbage_or_empty_meshes_are_named(tmp_path: Path, content: bytes) -> None:
    (tmp_path / "junk.obj").write_bytes(content)
    _urdf(tmp_path, "junk", "junk.obj")
    with pytest.raises(SetupError, match=r"junk\.obj"):
        list_objects("ycb", tmp_path)


def test_a_mesh_path_escaping_the_objects_folder_is_refused(tmp_path: Path) -> None:
    objs = tmp_path / "objs"
    objs.mkdir()
    (tmp_path / "outside.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n")
    _urdf(objs, "sneaky", "../outside.obj")
    with pytest.raises(SetupError, match="outside the objects folder"):
        list_objects("ycb", objs)


def test_a_camera_depth_range_that_keeps_nothing_is_refused() -> None:
    """Before: min_depth 5 m above max_depth 3 m ran, every pixel refused, DR 0% 'max_perception_failures'."""
    with pytest.raises(ConfigError, match=r"min_depth \(5.0\) must be below max_depth \(3.0\)"):
        load_config(overrides=["hardware.realsense.min_depth=5"])
    load_config(overrides=["hardware.realsense.min_depth=0.2", "hardware.realsense.max_depth=1.5"])


def test_a_table_top_moved_alone_is_refused_where_the_bin_would_sink_into_it() -> None:
    """Before: `world.table_top_z = 0.3` alone left the bin's floor 30 cm inside the table; its drop
    pose was 5 cm above the table top and what was let go there landed on the table."""
    with pytest.raises(ConfigError, match=r"bin_center \(0.32, -0.42, 0.0\) .* floor 0.300 m below table_top_z = 0.3"):
        load_config(overrides=["world.table_top_z=0.3"])
    load_config(overrides=["world.table_top_z=0.3", "world.bin_center=[0.32,-0.4,0.3]"])  # on the table
    load_config(overrides=["world.table_top_z=0.3", "world.bin_center=[0.32,-0.9,0.0]"])  # on the floor beside it


def test_a_work_area_off_the_table_and_an_empty_name_list_are_refused(monkeypatch, capsys, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """Before: a work area off the table built scenes with objects 23 m under it (`cell scene`), and
    `--object-names ,` drew random objects."""
    with pytest.raises(ConfigError, match=r"work_area_center \(5.0, 5.0\) .* reaches off the table_extent"):
        load_config(overrides=["world.work_area_center=[5,5]"])
    rc, text = _cli(monkeypatch, capsys, "run", "--object-names", ",", "--no-rerun", "--out", str(tmp_path / "r"))
    assert rc == 2 and "--object-names ',' names no object" in text and not (tmp_path / "r").exists()
    from cell.detection.inputs import read_cloud
    from cell.errors import UserError

    with pytest.raises(UserError, match="is a folder, not a file"):
        read_cloud(tmp_path)
