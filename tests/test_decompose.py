"""``sim.object_collision = "vhacd"``: objects collide with V-HACD pieces of their visual mesh, so a
cup's cavity is empty in the physics as it is in the camera's view. Real PyBullet, a cup made here
(a tube on a disc) whose URDF, like the YCB models, collides with one solid piece."""

from __future__ import annotations

from pathlib import Path

import pybullet as p
import pytest
import trimesh

from robots.settings import CellSettings
from robots.sim import objects
from robots.sim.decompose import decomposed_urdf
from robots.sim.world import SimWorld

URDF = """<robot name="cup"><link name="base_link">
  <visual><origin xyz="0 0 0.04" rpy="0 0 0"/><geometry><mesh filename="cup/cup.obj"/></geometry></visual>
  <collision><origin xyz="0 0 0.04" rpy="0 0 0"/><geometry><mesh filename="cup/cup.obj"/></geometry></collision>
  <inertial><mass value="0.05"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
</link></robot>"""


@pytest.fixture
def cup(tmp_path: Path) -> objects.ObjectSpec:
    """A 70 mm cup, 80 mm tall, 5 mm wall and bottom; one piece in its URDF (solid, as PyBullet
    builds one convex hull from a mesh piece)."""
    (tmp_path / "cup").mkdir()
    tube = trimesh.creation.annulus(r_min=0.030, r_max=0.035, height=0.075)
    tube.apply_translation((0, 0, 0.0025))
    disc = trimesh.creation.cylinder(radius=0.035, height=0.005)
    disc.apply_translation((0, 0, -0.0375))
    trimesh.util.concatenate([tube, disc]).export(tmp_path / "cup" / "cup.obj")
    (tmp_path / "cup.urdf").write_text(URDF)
    return objects.find_object(objects.list_objects("ycb", tmp_path), "cup")


def _depth_in_the_middle(mode: str, spec: objects.ObjectSpec, cache: Path) -> float:
    cfg = CellSettings()
    cfg.sim.object_collision = mode  # type: ignore[assignment]
    cfg.sim.collision_cache = str(cache)
    with SimWorld(cfg) as world:
        obj = world.add_object(spec, (0.5, 0.3, 0.2))  # above the table, held still (not stepped)
        hit = p.rayTest((0.5, 0.3, 0.5), (0.5, 0.3, 0.0), physicsClientId=world.client)[0]
        assert hit[0] == obj.body_id
        return float(hit[3][2]) - 0.2  # height of what the ray hit above the cup's origin


def test_the_cavity_is_empty_with_vhacd_and_filled_with_the_urdf_piece(cup: objects.ObjectSpec, tmp_path: Path) -> None:
    filled = _depth_in_the_middle("urdf", cup, tmp_path / "c")
    hollow = _depth_in_the_middle("vhacd", cup, tmp_path / "c")
    assert filled > 0.075  # the hull of the one piece: the rim's height (80 mm)
    assert 0.0 < hollow < 0.02  # the bottom (5 mm) at the visual's origin, or near it


def test_the_pieces_are_reused_and_the_copy_names_them(cup: objects.ObjectSpec, tmp_path: Path) -> None:
    c = p.connect(p.DIRECT)
    try:
        first = decomposed_urdf(cup, tmp_path / "c", 20_000, c)
        pieces = [f for f in (tmp_path / "c").iterdir() if f.suffix == ".obj"]
        assert len(pieces) == 1 and str(pieces[0]) in first.read_text()
        assert first.read_text().count("<collision") == 1
        mtime = pieces[0].stat().st_mtime_ns
        assert decomposed_urdf(cup, tmp_path / "c", 20_000, c) == first and pieces[0].stat().st_mtime_ns == mtime
        assert decomposed_urdf(cup, tmp_path / "c", 40_000, c) != first  # other parameters, other pieces
        assert not [f for f in (tmp_path / "c").iterdir() if f.name.startswith(".")]  # no temporary left
        n = sum(1 for line in pieces[0].read_text().splitlines() if line.startswith("o "))
        assert n >= 4  # a tube is no single convex piece
    finally:
        p.disconnect(c)


def test_a_mesh_vhacd_cannot_read_is_refused_by_name(tmp_path: Path) -> None:
    (tmp_path / "box").mkdir()
    trimesh.creation.box((0.05, 0.05, 0.05)).export(tmp_path / "box" / "box.stl")
    (tmp_path / "box.urdf").write_text(URDF.replace("cup/cup.obj", "box/box.stl").replace('"cup"', '"box"'))
    spec = objects.find_object(objects.list_objects("ycb", tmp_path), "box")
    c = p.connect(p.DIRECT)
    try:
        with pytest.raises(objects.ObjectLibraryError, match="box.stl"):
            decomposed_urdf(spec, tmp_path / "c", 20_000, c)
    finally:
        p.disconnect(c)


def test_a_primitive_keeps_its_urdf_and_worlds_share_the_pieces(cup: objects.ObjectSpec) -> None:
    """Without sim.collision_cache the pieces go to one temporary folder per process: a round builds
    a new world, and must not decompose its objects again."""
    prim = objects.find_object(objects.list_objects("primitives"), "cube_50")
    cfg = CellSettings()
    cfg.sim.object_collision = "vhacd"
    with SimWorld(cfg) as w1:
        w1.add_object(prim, (0.5, 0.0, 0.1))
        w1.add_object(cup, (0.5, 0.2, 0.1))
        assert w1._decomposed[(prim.urdf, cfg.sim.vhacd_resolution)] == prim.urdf  # nothing to decompose
        first = w1._decomposed[(cup.urdf, cfg.sim.vhacd_resolution)]
        pieces = [f for f in first.parent.iterdir() if f.suffix == ".obj" and f.name.startswith("cup_")]
        mtimes = [f.stat().st_mtime_ns for f in pieces]
    with SimWorld(cfg) as w2:
        w2.add_object(cup, (0.5, 0.2, 0.1))
        assert w2._decomposed[(cup.urdf, cfg.sim.vhacd_resolution)] == first
    assert [f.stat().st_mtime_ns for f in pieces] == mtimes and first.is_file()  # reused, and kept


def test_auto_keeps_the_urdf_shapes_of_a_model_vhacd_cannot_take(tmp_path: Path, caplog) -> None:
    (tmp_path / "box").mkdir()
    trimesh.creation.box((0.05, 0.05, 0.05)).export(tmp_path / "box" / "box.stl")
    (tmp_path / "box.urdf").write_text(URDF.replace("cup/cup.obj", "box/box.stl").replace('"cup"', '"box"'))
    spec = objects.find_object(objects.list_objects("ycb", tmp_path), "box")
    cfg = CellSettings()
    with SimWorld(cfg) as world:  # auto: a warning, and the URDF's own box
        world.add_object(spec, (0.5, 0.0, 0.1))
        assert world._decomposed[(spec.urdf, cfg.sim.vhacd_resolution)] == spec.urdf
    assert "keeps its URDF's collision shapes" in caplog.text and "box.stl" in caplog.text
    cfg.sim.object_collision = "vhacd"
    with SimWorld(cfg) as world, pytest.raises(objects.ObjectLibraryError, match="box.stl"):
        world.add_object(spec, (0.5, 0.0, 0.1))  # asked for: an error naming the file


def test_each_visual_keeps_its_own_origin(cup: objects.ObjectSpec, tmp_path: Path) -> None:
    two = URDF.replace(
        '<visual><origin xyz="0 0 0.04" rpy="0 0 0"/><geometry><mesh filename="cup/cup.obj"/></geometry></visual>',
        '<visual><geometry><mesh filename="cup/cup.obj"/></geometry></visual>'
        '<visual><origin xyz="0 0 0.3" rpy="0 0 0"/><geometry><box size="0.01 0.01 0.01"/></geometry></visual>',
    )
    folder = tmp_path / "b"  # a folder of its own (a folder's listing is read once)
    (folder / "cup").mkdir(parents=True)
    (folder / "cup" / "cup.obj").write_bytes((tmp_path / "cup" / "cup.obj").read_bytes())
    (folder / "two.urdf").write_text(two)
    spec = objects.find_object(objects.list_objects("ycb", folder), "two")
    c = p.connect(p.DIRECT)
    try:
        text = decomposed_urdf(spec, tmp_path / "c", 20_000, c).read_text()
    finally:
        p.disconnect(c)
    col = text[text.index("<collision") :]
    assert col.count("<collision") == 1 and "0.3" not in col  # not the box visual's origin


def test_old_run_folders_resimulate_with_the_shapes_they_ran_with(tmp_path: Path) -> None:
    from cell.experiment.sim.resim import _collision_as_run

    (tmp_path / "old.toml").write_text("[sim]\nmin_object_mass = 0.005\n")
    (tmp_path / "new.toml").write_text('[sim]\nobject_collision = "auto"\n')
    assert _collision_as_run(tmp_path / "old.toml") == ['sim.object_collision="urdf"']
    assert _collision_as_run(tmp_path / "new.toml") == []
