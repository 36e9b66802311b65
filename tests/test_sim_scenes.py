"""Scenes: seeded and bit-identical, inside the work area, capacity errors, snapshot/restore."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cell.config import CellConfig, SceneConfig
from cell.errors import UserError
from cell.experiment.sim.scenes import (
    STILL_SPEED,
    SceneCapacityError,
    WorkArea,
    build_scene,
    describe_scene,
    scene_rng,
)
from robots.sim.world import SimWorld


@pytest.fixture(scope="module")
def world() -> SimWorld:
    w = SimWorld(CellConfig())
    yield w
    w.close()


def _build(world: SimWorld, **scene: object) -> np.ndarray:
    world.clear_objects()
    cfg = SceneConfig.model_validate(scene)
    build_scene(world, cfg, scene_rng(cfg.seed))
    objs = describe_scene(world)["objects"]
    return np.array([o["position"] + o["quaternion_xyzw"] for o in objs])  # type: ignore[index]


def _in_area(world: SimWorld, margin: float) -> bool:
    cx, cy = world.config.world.work_area_center
    half = world.config.world.work_area_size / 2 + margin
    pos = np.array([T[:3, 3] for T in world.object_poses().values()])
    return bool(np.all(np.abs(pos[:, 0] - cx) < half) and np.all(np.abs(pos[:, 1] - cy) < half))


@pytest.mark.parametrize(
    "scene",
    [
        {"protocol": "pile", "object_set": "procedural", "objects": 5},
        {"protocol": "packed", "object_set": "primitives", "objects": 5},
        {"protocol": "single", "object_set": "primitives", "objects": 1},
    ],
    ids=["pile", "packed", "single"],
)
def test_same_seed_identical_other_seed_differs(world: SimWorld, scene: dict[str, object]) -> None:
    a = _build(world, seed=7, **scene)
    assert len(a) == scene["objects"]
    assert _in_area(world, margin=0.05)
    assert np.all(np.abs(a[:, 2]) < 0.2)  # settled on the table, not falling or flying
    b = _build(world, seed=7, **scene)
    np.testing.assert_array_equal(a, b)  # bit-identical
    c = _build(world, seed=8, **scene)
    assert a.shape != c.shape or not np.allclose(a, c)


def test_fresh_world_gives_identical_pile() -> None:
    poses = []
    for _ in range(2):
        with SimWorld(CellConfig()) as w:
            build_scene(w, SceneConfig(protocol="pile", objects=4, seed=11), scene_rng(11))
            poses.append(np.stack(list(w.object_poses().values())))
    np.testing.assert_array_equal(poses[0], poses[1])


def test_packed_upright_and_apart(world: SimWorld) -> None:
    _build(
        world,
        protocol="packed",
        object_set="primitives",
        object_names=["cube_50", "cylinder_60x80", "box_30x50x80"],
        objects=6,
        seed=3,
    )
    poses = world.object_poses()
    for name, T in poses.items():
        assert T[2, 2] > 0.99, f"{name} is not upright"
    import pybullet as p

    bodies = [o.body_id for o in world.objects]  # yawed objects' AABBs may overlap; their shapes must not
    for i, a in enumerate(bodies):
        for b in bodies[i + 1 :]:
            pts = p.getClosestPoints(a, b, 0.0, physicsClientId=world.client)
            assert all(pt[8] > -0.002 for pt in pts), "packed objects overlap"


def test_too_many_objects_is_a_clear_error(world: SimWorld) -> None:
    world.clear_objects()
    with pytest.raises(SceneCapacityError, match="packed: placed at most"):
        build_scene(world, SceneConfig(protocol="packed", object_set="primitives", objects=30), scene_rng(0))
    assert not world.objects  # nothing left behind
    small = SceneConfig(protocol="pile", object_set="primitives", objects=12)
    with pytest.raises(SceneCapacityError, match="exceed"):
        build_scene(world, small, scene_rng(0), WorkArea((0.5, 0.0), 0.1))
    assert isinstance(SceneCapacityError("x"), UserError)


def test_build_into_a_full_world_refused(world: SimWorld) -> None:
    _build(world, protocol="single", object_set="primitives", objects=1)
    with pytest.raises(UserError, match="clear_objects"):
        build_scene(world, SceneConfig(protocol="single"), scene_rng(0))


def test_snapshot_restore_scene(world: SimWorld) -> None:
    a = _build(world, protocol="pile", object_set="primitives", objects=4, seed=5)
    sid = world.snapshot()
    before = world.object_poses()
    victim = world.objects[0]
    import pybullet as p

    p.applyExternalForce(victim.body_id, -1, [30, 0, 30], [0, 0, 0], p.WORLD_FRAME, physicsClientId=world.client)
    world.step(60)
    assert not np.allclose(world.object_pose(victim.body_id), before[victim.name])
    world.restore(sid)
    for name, T in world.object_poses().items():
        np.testing.assert_array_equal(T, before[name])
    assert len(a) == 4


@pytest.mark.ycb
def test_ycb_pile(world: SimWorld, ycb_path: Path) -> None:
    a = _build(world, protocol="pile", object_set="ycb", objects_dir=str(ycb_path), objects=5, seed=7)
    assert len(a) == 5 and _in_area(world, margin=0.08)
    names = [o.spec.library for o in world.objects]
    assert names == ["ycb"] * 5


def _tilt_and_yaw(world: SimWorld, obj: object) -> tuple[float, float]:
    """Tilt (deg) of the object's standing axis from vertical, and its yaw (rad) about z."""
    import pybullet as p

    from cell.experiment.sim.scenes import _stance

    R0 = np.array(p.getMatrixFromQuaternion(_stance(world, obj).quat.tolist())).reshape(3, 3)  # type: ignore[arg-type]
    T = world.object_pose(obj.body_id)  # type: ignore[attr-defined]
    R = T[:3, :3] @ R0.T  # rotation since it stood: yaw only when upright
    return float(np.degrees(np.arccos(np.clip(R[2, 2], -1, 1)))), float(np.arctan2(R[1, 0], R[0, 0]))


@pytest.mark.slow
@pytest.mark.parametrize("object_set", ["procedural", "primitives"])
def test_packed_five_objects_fit_for_ten_seeds(world: SimWorld, object_set: str) -> None:
    """5 randomly drawn objects always pack into the 30 cm work area: standing (tilt < 20 deg after
    settling), random yaw, no two closer than -2 mm (penetration), inside the area."""
    import pybullet as p

    yaws = []
    for seed in range(3000, 3010):
        _build(world, protocol="packed", object_set=object_set, objects=5, seed=seed)
        assert len(world.objects) == 5
        assert _in_area(world, margin=0.0)
        for o in world.objects:
            tilt, yaw = _tilt_and_yaw(world, o)
            assert tilt < 20.0, f"seed {seed}: {o.name} tipped over ({tilt:.0f} deg)"
            yaws.append(yaw)
        bodies = [o.body_id for o in world.objects]
        for i, a in enumerate(bodies):
            for b in bodies[i + 1 :]:
                pts = p.getClosestPoints(a, b, 0.0, physicsClientId=world.client)
                assert all(pt[8] > -0.002 for pt in pts), f"seed {seed}: objects {a} and {b} overlap"
    assert np.std(np.cos(yaws)) > 0.4 and np.std(np.sin(yaws)) > 0.4  # yaws spread over the circle


@pytest.mark.slow
def test_packed_procedural_deterministic(world: SimWorld) -> None:
    a = _build(world, protocol="packed", object_set="procedural", objects=5, seed=3000)
    b = _build(world, protocol="packed", object_set="procedural", objects=5, seed=3000)
    assert len(a) == 5
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("seed", [3, 14])
def test_a_built_pile_is_still_when_the_first_frame_is_taken(seed: int) -> None:
    # with the fixed settle time alone, these procedural piles still move when the scene is handed
    # over (in the next 2 s an object goes on 20-40 mm); settled until still, nothing does
    moved = {}
    for settle_max in (0.0, None):
        cfg = CellConfig() if settle_max is None else CellConfig.model_validate({"sim": {"settle_max_time": 0}})
        w = SimWorld(cfg)
        try:
            build_scene(w, SceneConfig(protocol="pile", objects=5, seed=seed), scene_rng(seed))
            start = {o.name: w.object_pose(o.body_id)[:3, 3] for o in w.objects}
            w.wake_objects()
            w.step(round(2.0 / w.time_step))
            moved[settle_max] = max(
                float(np.linalg.norm(w.object_pose(o.body_id)[:3, 3] - start[o.name]))
                for o in w.objects
                if w.aabb(o.body_id)[1][2] > w.table_height
            )
        finally:
            w.close()
    assert moved[None] < 2.0 * STILL_SPEED, moved  # at most a creep below the threshold speed
    assert moved[0.0] > 0.015, moved
