"""The bin is furniture, not an object: a lab's bin standing inside the camera's work-area crop
put its walls into the object cloud (a single object at seed 305 with a 30 cm bin: every candidate
refused, "attached_object vs bin_floor" in the lift; the round ended with the object on the table).
Perception takes the bin's box (grown by ``perception.fixture_margin``) out of the cloud."""

from __future__ import annotations

import tomllib
from typing import Any

import numpy as np
import pytest
import trimesh

from cell.config import CellConfig, config_to_toml, load_config
from cell.config.perception import PerceptionConfig
from cell.experiment.sim.scenes import build_scene, capture_scene, scene_rng
from cell.perception import process_frame
from cell.perception.fixtures import bin_box, cell_fixtures, outside
from cell.perception.synthetic import intrinsics, look_at, render, table_scene
from cell.planning.self_filter import RobotBody
from cell.supervisor.stages import RealStages

EYE, TARGET = (0.95, 0.0, 0.75), (0.5, 0.0, 0.0)


def _bin_meshes(cx: float, cy: float, s: float, h: float, w: float = 0.01) -> list[trimesh.Trimesh]:
    parts = [((s, s, w), (cx, cy, w / 2))]
    for dx, dy, ex in ((1, 0, (w, s, h)), (-1, 0, (w, s, h)), (0, 1, (s, w, h)), (0, -1, (s, w, h))):
        parts.append((ex, (cx + dx * (s - w) / 2, cy + dy * (s - w) / 2, h / 2)))
    out = []
    for extents, pos in parts:
        m = trimesh.creation.box(extents=extents)
        m.apply_translation(pos)
        out.append(m)
    return out


def _world(cx: float, cy: float, s: float, h: float) -> object:
    return CellConfig().world.model_copy(update={"bin_center": (cx, cy, 0.0), "bin_size": (s, s, h)})


def test_a_bin_inside_the_crop_is_taken_out_of_the_cloud() -> None:
    k = intrinsics(320, 240)
    cx, cy, s, h = 0.62, -0.16, 0.16, 0.08  # a bin beside the objects, inside the default crop
    tall = trimesh.creation.box(extents=[0.04, 0.04, 0.15])  # standing in the bin, above its rim
    tall.apply_translation([cx, cy, 0.085])
    frame = render(table_scene() + _bin_meshes(cx, cy, s, h) + [tall], k, look_at(EYE, TARGET))
    box = bin_box(_world(cx, cy, s, h), 0.01)
    cfg = PerceptionConfig()
    plain = process_frame(frame, cfg)
    assert plain.ok
    assert np.count_nonzero(~outside(plain.cloud.points, [box])) > 200  # its walls were "objects"
    assert np.count_nonzero(plain.cloud.points[:, 2] > h + 0.02) > 50  # and what stands in it
    cleaned = process_frame(frame, cfg, [box])
    assert cleaned.ok
    assert outside(cleaned.cloud.points, [box]).all()
    assert outside(cleaned.scene_cloud.points, [box]).all()
    # the objects stay: the box (0.45, -0.07) and the cylinder (0.55, 0.08)
    for x, y in ((0.45, -0.07), (0.55, 0.08)):
        near = np.linalg.norm(cleaned.cloud.points[:, :2] - (x, y), axis=1) < 0.035
        assert np.count_nonzero(near) > 50


def test_the_margin_and_none() -> None:
    world = _world(0.3, -0.4, 0.2, 0.1)
    box = bin_box(world, 0.01)
    lo, hi = box.lo, box.hi
    assert np.allclose(lo, (0.19, -0.51, -0.01)) and np.allclose(hi[:2], (0.41, -0.29)) and hi[2] == np.inf
    cfg = load_config(overrides=["perception.fixture_margin=0.02"])
    assert CellConfig().perception.fixture_margin == 0.005
    (got,) = cell_fixtures(cfg)
    assert np.allclose(got.lo, bin_box(cfg.world, 0.02).lo)
    assert cell_fixtures(load_config(overrides=["perception.remove_fixtures=false"])) == ()
    # in the bin, above its rim (a tall object standing in it), beside it
    pts = np.array([[0.3, -0.4, 0.05], [0.3, -0.4, 0.3], [0.5, 0.0, 0.05], [0.3, -0.52, 0.05]])
    assert outside(pts, [box]).tolist() == [False, False, True, True]


def test_the_supervisors_perception_leaves_out_a_bin_in_the_crop() -> None:
    """In the simulator: a 30 cm bin reaches y = -0.25, the crop's edge; its walls are seen."""
    cfg = load_config(
        overrides=[
            "world.bin_size=[0.34,0.34,0.1]",
            "world.bin_center=[0.32,-0.40,0.0]",
            "scene.protocol=single",
            "scene.objects=1",
            "scene.seed=5",
        ]
    )
    frame, _ = capture_scene(cfg)
    box = bin_box(cfg.world, 0.0)
    assert np.count_nonzero(~outside(process_frame(frame, cfg.perception).cloud.points, [box])) > 50
    stages = RealStages(cfg, hw=None, scorer=object())  # type: ignore[arg-type]
    got = stages.perceive(frame)
    assert got.ok and len(got.cloud) > 100
    assert outside(got.cloud.points, [bin_box(cfg.world, cfg.perception.fixture_margin)]).all()


def _hand_in_view(cfg: CellConfig) -> tuple[Any, RealStages]:
    """A one-object scene and the hand moved above the work area, in the camera's view (a lab's
    home there): (the simulated cell, its stages)."""
    from robots.sim.backend import make_backend

    cell = make_backend(cfg)
    build_scene(cell.world, cfg.scene, scene_rng(cfg.scene.seed))
    stages = RealStages(cfg, hw=cell, scorer=object())  # type: ignore[arg-type]
    T = stages.kin.fk(np.asarray(cfg.robot.home, float))
    T[:3, 3] = (0.45, 0.12, 0.22)
    q = stages.kin.ik_nearest(T, np.asarray(cfg.robot.home, float))
    assert q is not None
    cell.controls.move_to(q)
    return cell, stages


def test_the_robot_in_view_is_taken_out_of_the_cloud() -> None:
    """A pose over the work area (a lab's home there): the gripper and wrist were object points."""
    cfg = load_config(overrides=["scene.protocol=single", "scene.objects=1", "scene.seed=5"])
    cell, stages = _hand_in_view(cfg)
    try:
        frame = cell.camera.capture()
        body = RobotBody(stages.kin, cell.arm.joint_positions(), 0.0)
        plain = process_frame(frame, cfg.perception)
        assert np.count_nonzero(body.contains(plain.cloud.points)) > 100  # the hand was "an object"
        got = stages.perceive(frame)
        assert got.ok and len(got.cloud) > 100  # the object stays
        assert not body.contains(got.cloud.points).any()
        assert not body.contains(got.scene_cloud.points).any()
        off = load_config(overrides=["scene.protocol=single", "perception.remove_robot=false"])
        kept = RealStages(off, hw=cell, scorer=object()).perceive(frame)  # type: ignore[arg-type]
        assert np.count_nonzero(body.contains(kept.cloud.points)) > 100
    finally:
        cell.close()


def test_closed_jaws_in_view_are_taken_out_too() -> None:
    """The planner models the fingers open; closed, they lie between the open fingers' boxes (about
    160 hand points stayed "an object"). The jaws' envelope covers them."""
    cfg = load_config(overrides=["scene.protocol=single", "scene.objects=1", "scene.seed=5"])
    cell, stages = _hand_in_view(cfg)
    try:
        cell.gripper.close()
        assert cell.gripper.width() < 0.01
        frame = cell.camera.capture()
        tcp = stages.kin.fk(cell.arm.joint_positions())[:3, 3]
        near = lambda pts: int(np.count_nonzero(np.linalg.norm(pts - tcp, axis=1) < 0.06))  # noqa: E731
        assert near(process_frame(frame, cfg.perception).cloud.points) > 50  # the closed fingers
        got = stages.perceive(frame)
        assert got.ok and len(got.cloud) > 100  # the object stays
        assert near(got.cloud.points) == 0
        assert near(got.scene_cloud.points) == 0
    finally:
        cell.close()


def test_a_joint_reading_that_is_not_finite_filters_nothing_of_the_robot() -> None:
    stages = RealStages(CellConfig(), hw=None, scorer=object())  # type: ignore[arg-type]
    try:
        RobotBody(stages.kin, np.array([0.0, np.nan, 0, 0, 0, 0]), 0.02)
    except ValueError as exc:
        assert "finite" in str(exc)
    else:
        raise AssertionError("a NaN joint made a robot body")


def test_the_cells_crop_follows_the_work_area_and_the_table() -> None:
    """The crop was a fixed box, the default cell's work area: with the work area moved 30 cm the
    cloud held none of the objects and rounds ended "area clear" with them on the table. Unset,
    it follows [world]; set by hand, a hardware run refuses one that misses the work area."""
    from cell.experiment.hardware.checks import crop_problems
    from cell.perception.work_area import perception_config_for
    from robots.sim.backend import make_backend

    default = CellConfig()
    assert default.perception.crop_min == PerceptionConfig().crop_min  # the default cell's box, as before
    assert default.perception.crop_max == PerceptionConfig().crop_max
    cfg = load_config(overrides=["scene.protocol=single", "scene.seed=5", "world.work_area_center=[0.5,0.3]"])
    assert cfg.perception.crop_min[:2] == pytest.approx((0.25, 0.05)) and cfg.perception.crop_source == "world"
    # a run folder's config and a parallel worker's copy hold every field: the crop still follows [world]
    # there, and one set by hand stays set (a field-set test saw every field set and took the default box)
    moved = load_config(overrides=["world.work_area_center=[0.5,-0.2]"])
    for again in (
        load_config(overrides=["world.work_area_center=[0.5,-0.2]"]).model_validate_json(cfg.model_dump_json()),
        CellConfig.model_validate(tomllib.loads(config_to_toml(cfg))),
    ):
        assert again.perception.crop_min == cfg.perception.crop_min and again.perception.crop_source == "world"
        dragged = CellConfig.model_validate(
            {**tomllib.loads(config_to_toml(again)), "world": moved.world.model_dump(mode="json")}
        )
        assert dragged.perception.crop_min == moved.perception.crop_min  # it follows a world changed on resume
    own = load_config(overrides=["perception.crop_min=[0.2,-0.3,-0.05]"])
    assert own.perception.crop_source == "set"
    back = CellConfig.model_validate(tomllib.loads(config_to_toml(own)))
    assert back.perception.crop_source == "set" and back.perception.crop_min == (0.2, -0.3, -0.05)
    cell = make_backend(cfg)
    try:
        build_scene(cell.world, cfg.scene, scene_rng(cfg.scene.seed))
        stages = RealStages(cfg, hw=cell, scorer=object())  # type: ignore[arg-type]
        got = stages.perceive(cell.camera.capture())
        assert got.ok and len(got.cloud) > 100, got.reason
        assert np.all(np.abs(got.cloud.points[:, 1] - 0.3) < 0.25)
    finally:
        cell.close()
    raised = perception_config_for(load_config(overrides=["world.table_top_z=0.5", "world.bin_center=[0.32,-0.4,0.5]"]))
    assert raised.crop_min[2] == pytest.approx(0.45) and raised.crop_max[2] == pytest.approx(0.9)
    assert crop_problems(cfg) == []
    beside = load_config(overrides=["world.work_area_center=[0.5,0.3]", "perception.crop_min=[0.25,-0.25,-0.05]"])
    assert any(
        "work area (0.350..0.650, 0.150..0.450) m is not inside perception.crop_min/max" in m
        for m in crop_problems(beside)
    )
    low = load_config(overrides=["perception.crop_max=[0.75,0.25,0.05]"])
    assert any("at least 10 cm above it" in m for m in crop_problems(low))
