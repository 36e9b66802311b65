"""Object libraries: listing, generated primitives, typed errors for bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from robots.errors import SetupError
from robots.sim.objects import ObjectLibraryError, find_object, list_objects

BOX = "<collision><geometry><box size='0.05 0.05 0.05'/></geometry></collision>"


def test_procedural_and_primitives_list() -> None:
    proc = list_objects("procedural")
    assert len(proc) == 1000 and all(s.urdf.is_file() and s.collision_mesh for s in proc[:5])
    prim = list_objects("primitives")
    names = {s.name for s in prim}
    assert {"cube_50", "cylinder_60x80", "sphere_50"} <= names
    assert all(s.urdf.is_file() and s.library == "primitives" for s in prim)


def test_overrides_apply() -> None:
    s = list_objects("primitives", mass=0.3, friction=0.8, scale=1.2)[0]
    assert (s.mass, s.friction, s.scale) == (0.3, 0.8, 1.2)


@pytest.mark.ycb
def test_ycb_lists_mug(ycb_path: Path) -> None:
    mug = find_object(list_objects("ycb", ycb_path), "mug")
    assert mug.collision_mesh is not None and mug.collision_mesh.is_file()


def test_unknown_set() -> None:
    with pytest.raises(ObjectLibraryError, match="unknown object set 'lego'"):
        list_objects("lego")


def test_missing_and_empty_dir(tmp_path: Path) -> None:
    with pytest.raises(ObjectLibraryError, match="does not exist"):
        list_objects("ycb", tmp_path / "nope")
    with pytest.raises(ObjectLibraryError, match="no \\*.urdf"):
        list_objects("ycb", tmp_path)
    with pytest.raises(ObjectLibraryError, match="needs an objects dir"):
        list_objects("ycb")


@pytest.mark.parametrize(
    "text, match",
    [
        ("<robot><link name='a'>", "malformed object URDF"),
        ("<robot name='x'></robot>", "at least one <link>"),
        (
            "<robot><link name='a'><collision><geometry><mesh filename='gone.obj'/></geometry>"
            "</collision></link></robot>",
            "gone.obj does not exist",
        ),
        ("<robot><link name='a'/></robot>", "no <collision>"),
        # a massless body is held static by PyBullet (it hung in mid-air, "wider than the opening")
        *[
            (
                f"<robot><link name='a'><inertial><mass value='{v}'/></inertial>{BOX}</link></robot>",
                why,
            )
            for v, why in (("0", "mass is 0.0 kg"), ("-1", "not a finite mass"), ("nan", "not a finite mass"))
        ],
        *[
            (
                f"<robot><link name='a'><contact><lateral_friction value='{v}'/></contact>{BOX}</link></robot>",
                "not a finite",
            )
            for v in ("-1", "nan", "inf")
        ],
        (
            f"<robot><link name='a'><inertial><mass value='0.1'/></inertial></link><link name='b'>{BOX}</link>"
            "<joint name='j' type='fixed'><parent link='a'/><child link='b'/></joint></robot>",
            "link 'b' has no <inertial>",
        ),
        (
            "<robot><link name='a'><inertial><mass value='0.1'/></inertial></link><link name='b'>"
            f"<inertial><mass value='0.1'/></inertial>{BOX}</link>"
            "<joint name='lid' type='revolute'><parent link='a'/><child link='b'/></joint></robot>",
            "joint 'lid' is 'revolute': an object must be one rigid body",
        ),
    ],
)
def test_malformed_urdf(tmp_path: Path, text: str, match: str) -> None:
    (tmp_path / "bad.urdf").write_text(text)
    with pytest.raises(ObjectLibraryError, match=match) as info:
        list_objects("ycb", tmp_path)
    assert isinstance(info.value, SetupError) and "bad.urdf" in str(info.value)


def test_find_object_unknown() -> None:
    with pytest.raises(ObjectLibraryError, match="no object named 'nope'"):
        find_object(list_objects("primitives"), "nope")


def _two_link_cube(folder: Path, offset: float) -> Path:
    """An empty root frame and the cube on a child link (a layout many exporters write)."""
    (folder / "two_link.urdf").write_text(
        "<robot name='two_link'><link name='base_link'><inertial><mass value='0.01'/>"
        "<inertia ixx='1e-6' iyy='1e-6' izz='1e-6' ixy='0' ixz='0' iyz='0'/></inertial></link>"
        f"<joint name='fix' type='fixed'><parent link='base_link'/><child link='body'/><origin xyz='0 0 {offset}'/>"
        "</joint><link name='body'><inertial><mass value='0.1'/>"
        "<inertia ixx='1e-4' iyy='1e-4' izz='1e-4' ixy='0' ixz='0' iyz='0'/></inertial>"
        f"<visual><geometry><box size='0.05 0.05 0.05'/></geometry></visual>{BOX}</link></robot>"
    )
    return folder


def test_an_object_of_links_joined_by_fixed_joints_is_one_body(tmp_path: Path) -> None:
    """Before, only the root link was the object: the ground truth judged a 2 mm empty frame (a held
    and delivered cube labelled a failure, a delivered one 'fell off the table')."""
    from robots.settings import CellSettings
    from robots.sim.world import SimWorld

    spec = list_objects("ycb", _two_link_cube(tmp_path, 0.1))[0]
    assert spec.merge_links
    with SimWorld(CellSettings()) as world:
        obj = world.add_object(spec, (0.5, 0.0, 0.2))
        lo, hi = world.aabb(obj.body_id)
        assert np.allclose(hi - lo, 0.05, atol=0.005), (lo, hi)  # the cube, not the empty frame
        assert abs((lo + hi)[2] / 2 - 0.3) < 0.01  # the geometry 10 cm above the root frame
        assert abs(obj.mass - 0.11) < 1e-6  # both links' masses


def test_a_mesh_in_millimetres_is_refused_when_loaded_naming_the_file(tmp_path: Path) -> None:
    from robots.settings import CellSettings
    from robots.sim.world import SimWorld

    (tmp_path / "big.urdf").write_text(
        "<robot name='big'><link name='a'><inertial><mass value='0.1'/>"
        "<inertia ixx='1e-4' iyy='1e-4' izz='1e-4' ixy='0' ixz='0' iyz='0'/></inertial>"
        "<collision><geometry><box size='50 50 50'/></geometry></collision></link></robot>"
    )
    spec = list_objects("ycb", tmp_path)[0]
    with SimWorld(CellSettings()) as world, pytest.raises(ObjectLibraryError, match="big.urdf.*millimetres"):
        world.add_object(spec, (0.5, 0.0, 30.0))


def test_a_mesh_format_pybullet_does_not_read_is_refused_naming_the_file(tmp_path: Path) -> None:
    (tmp_path / "m.ply").write_text("ply\nformat ascii 1.0\nend_header\n")
    (tmp_path / "p.urdf").write_text(
        "<robot><link name='a'><collision><geometry><mesh filename='m.ply'/></geometry></collision></link></robot>"
    )
    with pytest.raises(ObjectLibraryError, match=r"m.ply: .ply is not a mesh PyBullet reads"):
        list_objects("ycb", tmp_path)


@pytest.mark.parametrize("face", ["f 2 3 99", "f 1 2", "f 2 3 -9", "f 1/1 2/2 x/3"])
def test_an_obj_face_that_names_no_vertex_is_refused_naming_the_file(tmp_path: Path, face: str) -> None:
    """PyBullet's reader crashed on a face index past the vertices, or hung in V-HACD (once for 13
    minutes, deaf to SIGINT and SIGTERM); the listing's check only counted the v and f lines."""
    (tmp_path / "m.obj").write_text(
        "v 0 0 0\nv 0.04 0 0\nv 0 0.04 0\nv 0 0 0.04\nf 1 2 3\nf 1 2 4\nf 1//1 3 -1\n" + face + "\n"
    )
    (tmp_path / "m.urdf").write_text(
        "<robot><link name='a'><collision><geometry><mesh filename='m.obj'/></geometry></collision></link></robot>"
    )
    with pytest.raises(ObjectLibraryError, match=r"m.obj: face 'f .*' names no vertex of its 4"):
        list_objects("ycb", tmp_path)
