"""Object libraries: listing, generated primitives, typed errors for bad input."""

from __future__ import annotations

from pathlib import Path

import pytest

from robots.errors import SetupError
from robots.sim.objects import ObjectLibraryError, find_object, list_objects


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
