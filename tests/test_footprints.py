"""`cell report RUNS --footprints`: each attempt's target by the narrowest width of its footprint
seen from above (its shape's hull at the attempt's start pose) against the gripper's opening."""

from __future__ import annotations

import math

import numpy as np

from cell.config import CellConfig
from cell.experiment.footprints import footprint_counts, footprint_width, narrowest_width
from cell.experiment.report import report
from cell.experiment.runfolder import RunFolder
from cell.types import AttemptRecord
from robots.sim.objects import find_object, list_objects


def _rot(axis: str, deg: float) -> list[float]:
    """quaternion_xyzw of a turn about a world axis."""
    h = math.radians(deg) / 2
    v = {"x": (1, 0, 0), "y": (0, 1, 0), "z": (0, 0, 1)}[axis]
    return [v[0] * math.sin(h), v[1] * math.sin(h), v[2] * math.sin(h), math.cos(h)]


def test_the_narrowest_width_of_plane_shapes() -> None:
    t = math.radians(30)
    R = np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])
    rect = np.array([[x, y] for x in (-0.015, 0.015) for y in (-0.025, 0.025)]) @ R.T
    inner = np.random.default_rng(0).uniform(-0.01, 0.01, (50, 2))  # inside: no effect
    assert math.isclose(narrowest_width(np.vstack([rect, inner])), 0.03, abs_tol=1e-9)
    a = np.linspace(0, 2 * math.pi, 400, endpoint=False)
    assert math.isclose(narrowest_width(0.04 * np.column_stack([np.cos(a), np.sin(a)])), 0.08, rel_tol=1e-4)
    tri = np.array([[0.0, 0.0], [0.1, 0.0], [0.05, 0.05 * math.sqrt(3)]])
    assert math.isclose(narrowest_width(tri), 0.05 * math.sqrt(3), rel_tol=1e-9)


def test_a_primitive_box_and_a_scaled_mesh_as_they_lie(tmp_path) -> None:  # type: ignore[no-untyped-def]
    box = find_object(list_objects("primitives"), "box_30x50x80")  # x 30, y 50, z 80 mm
    row = {"urdf": str(box.urdf), "scale": 1.0}
    assert math.isclose(footprint_width({**row, "quaternion_xyzw": [0, 0, 0, 1]}), 0.03, abs_tol=1e-6)
    assert math.isclose(footprint_width({**row, "quaternion_xyzw": _rot("y", 90)}), 0.05, abs_tol=1e-6)  # 80 x 50
    assert math.isclose(footprint_width({**row, "scale": 2.0, "quaternion_xyzw": _rot("z", 40)}), 0.06, abs_tol=1e-6)
    # a mesh object: an OBJ box 100 x 200 x 50 at mesh scale 0.5, turned up on its short side
    v = [(x, y, z) for x in (0, 0.1) for y in (0, 0.2) for z in (0, 0.05)]
    faces = "f 1 2 3\nf 2 3 4\nf 5 6 7\nf 6 7 8\nf 1 2 5\nf 2 5 6\n"
    (tmp_path / "slab.obj").write_text("".join(f"v {x} {y} {z}\n" for x, y, z in v) + faces)
    (tmp_path / "slab.urdf").write_text(
        '<robot name="slab"><link name="l"><visual><origin rpy="0 0 0"/><geometry>'
        '<mesh filename="slab.obj" scale="0.5 0.5 0.5"/></geometry></visual></link></robot>'
    )
    mesh = {"urdf": str(tmp_path / "slab.urdf"), "scale": 1.0}
    assert math.isclose(footprint_width({**mesh, "quaternion_xyzw": [0, 0, 0, 1]}), 0.05, abs_tol=1e-9)
    assert math.isclose(footprint_width({**mesh, "quaternion_xyzw": _rot("x", 90)}), 0.025, abs_tol=1e-9)
    assert footprint_width({"urdf": str(tmp_path / "gone.urdf"), "quaternion_xyzw": [0, 0, 0, 1]}) is None
    assert footprint_width({**mesh, "quaternion_xyzw": [0, 0, 0, 0]}) is None
    assert footprint_width({**mesh, "quaternion_xyzw": [0, 0, float("nan"), 1]}) is None
    assert footprint_width(mesh) is None


def test_attempts_are_counted_by_how_their_target_lay(tmp_path) -> None:  # type: ignore[no-untyped-def]
    box = find_object(list_objects("primitives"), "box_30x50x80")
    lying = [  # (pose, held): 30 x 50 from above twice (within 85 mm), then scaled to 120 x 200
        ([0, 0, 0, 1], 1.0, True),
        ([0, 0, 0, 1], 1.0, False),
        ([0, 0, 0, 1], 4.0, False),
    ]
    with RunFolder(tmp_path / "cmp" / "a", CellConfig()) as rf:
        for i, (q, scale, ok) in enumerate(lying):
            rec = AttemptRecord(round_index=0, attempt_index=i + 1, scene_seed=0, ground_truth_success=ok)
            rec.extra["object"] = "box"
            obj = {"name": "box", "urdf": str(box.urdf), "scale": scale, "quaternion_xyzw": q}
            rec.extra["scene_start"] = {"gripper_width": 0.085, "objects": [obj]}
            rf.append_attempt(rec)
        rf.append_round({"round_index": 0, "scene_seed": 0, "objects_placed": 1, "objects_removed": 1})
    assert footprint_counts(tmp_path / "cmp" / "a") == {"box": {"within": [1, 2], "wider": [0, 1]}}
    text = report([tmp_path / "cmp"], footprints=True, markdown=True)
    assert "| box | 1/2, 0/1 |" in text and "| all objects, wider | 0/1 |" in text
    assert "footprint" not in report([tmp_path / "cmp"])  # only when asked
