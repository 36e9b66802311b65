"""The lift goes higher where the perceived object could hang from the grip to the table (a plate
held by its rim), from the observed points connected to the target; and the ground truth's "clear
of the table" reads a turned object's geometry, not only its bounding box."""

from __future__ import annotations

import numpy as np
import pybullet as p
import pytest

from cell.config import CellConfig
from cell.planning.grasp_motion import connected_to, hang_lift_height
from cell.planning.kinematics import kinematics_from_config
from cell.planning.scene import scene_from_config


def _disc(radius: float, centre: tuple[float, float], z: float, step: float = 0.005) -> np.ndarray:
    g = np.arange(-radius, radius + 1e-9, step)
    xx, yy = np.meshgrid(g, g)
    keep = xx**2 + yy**2 <= radius**2
    return np.column_stack([xx[keep] + centre[0], yy[keep] + centre[1], np.full(keep.sum(), z)])


@pytest.fixture(scope="module")
def setup():  # type: ignore[no-untyped-def]
    cfg = CellConfig()
    return cfg, kinematics_from_config(cfg)


def _tcp(x: float, y: float, z: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def test_connected_to_grows_through_neighbours_only() -> None:
    pts = np.array([[0, 0, 0], [0.01, 0, 0], [0.02, 0, 0], [0.1, 0, 0]], float)
    assert connected_to(pts, pts[:1], 0.015).tolist() == [True, True, True, False]
    assert connected_to(pts, np.array([[0.5, 0, 0]]), 0.015).tolist() == [False] * 4


def _bfs_reference(pts: np.ndarray, seeds: np.ndarray, r: float, r0: float) -> np.ndarray:
    """The definition, step by step on the full distance matrix."""
    d = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    seen = np.linalg.norm(pts[:, None] - seeds[None], axis=2).min(axis=1) <= r0
    while True:
        grown = seen | (d[seen] <= r).any(axis=0)
        if (grown == seen).all():
            return seen
        seen = grown


def test_connected_to_is_the_step_by_step_growth_and_the_scene_reuses_its_labels(setup) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(3)
    for k in range(20):
        pts = rng.uniform(0, 0.2, (300, 3)) * (1, 1, 0.2)
        seeds = pts[rng.choice(300, 3)] + rng.normal(0, 0.01, (3, 3))
        r, r0 = 0.012 + 0.001 * (k % 5), (None, 0.03)[k % 2]
        want = _bfs_reference(pts, seeds, r, r if r0 is None else max(r, r0))
        assert connected_to(pts, seeds, r, seed_radius=r0).tolist() == want.tolist()
    cfg, kin = setup
    scene = scene_from_config(kin, cfg, pts + (0.4, 0, cfg.world.table_top_z + 0.05))
    first = scene.observed_components(0.015)
    assert scene.observed_components(0.015) is first  # same points, same labels
    assert scene.observed_components(0.02) is not first
    with scene.without_observed(np.arange(len(scene.observed_points)) < 10):
        assert len(scene.observed_components(0.015)) == len(scene.observed_points)
    assert scene.observed_components(0.015).tolist() == first.tolist()


def _same_partition(a: np.ndarray, b: np.ndarray) -> bool:
    return len(set(zip(a.tolist(), b.tolist(), strict=True))) == len(set(a.tolist())) == len(set(b.tolist()))


def test_compiled_components_are_the_graph_labellings_partition() -> None:
    from cell.planning import components

    rng = np.random.default_rng(8)
    for _ in range(12):
        # near the percolation threshold (about 1.5 neighbours a point): a missed neighbour cell
        # splits or merges components
        n = int(rng.integers(300, 1500))
        pts = rng.uniform(0.0, 1.0, (n, 3)) * (0.4, 0.3, 0.1) - (0.1, 0.2, 0.0)
        pts[: n // 20] = pts[0]  # repeated points
        r = (1.5 * 0.012 / n / (4 / 3 * np.pi)) ** (1 / 3)
        fast = components.point_components(pts, r)
        ref = components.point_components(pts, r, compiled=False)
        assert _same_partition(fast, ref)
        assert n / 20 < len(set(ref.tolist())) < n / 1.5  # neither all one nor all apart
    assert len(components.point_components(np.zeros((0, 3)), 0.01)) == 0
    if components.njit is not None:
        assert components._join_cells_compiled is not None  # the compiled path is what ran


def test_a_plate_held_by_its_rim_is_lifted_clear_and_a_cube_as_before(setup) -> None:  # type: ignore[no-untyped-def]
    cfg, kin = setup
    top = cfg.world.table_top_z
    pcfg = cfg.planning
    # a 26 cm plate, 1.5 cm high, gripped at its rim; a 5 cm cube beside it (not connected)
    plate = _disc(0.13, (0.5, -0.05), top + 0.015)
    cube = _disc(0.025, (0.5, 0.2), top + 0.05)
    scene = scene_from_config(kin, cfg, np.vstack([plate, cube]))
    rim = plate[np.linalg.norm(plate[:, :2] - (0.5 + 0.125, -0.05), axis=1) < 0.01]
    h = hang_lift_height(scene, rim, _tcp(0.625, -0.05, top + 0.02), cfg)
    reach = 0.255  # the far rim from the grip
    assert h == pytest.approx(reach + pcfg.hang_clearance - 0.02, abs=0.01)
    assert pcfg.lift_height < h <= pcfg.max_lift_height
    # the cube: it cannot hang below the usual lift, which stays
    on_cube = cube[np.linalg.norm(cube[:, :2] - (0.5, 0.2), axis=1) < 0.01]
    assert hang_lift_height(scene, on_cube, _tcp(0.5, 0.2, top + 0.04), cfg) == pcfg.lift_height
    # nothing perceived between the jaws: the usual lift
    assert hang_lift_height(scene, np.zeros((0, 3)), _tcp(0.5, 0.2, top + 0.04), cfg) == pcfg.lift_height
    # never above max_lift_height
    low = cfg.model_copy(update={"planning": pcfg.model_copy(update={"max_lift_height": 0.2})})
    assert hang_lift_height(scene, rim, _tcp(0.625, -0.05, top + 0.02), low) == pytest.approx(0.2)


def test_clear_of_the_table_reads_a_turned_objects_geometry() -> None:
    from cell.experiment.sim.oracle import SimGroundTruth
    from robots.sim.backend import make_backend
    from robots.sim.objects import find_object, list_objects

    cfg = CellConfig()
    cell = make_backend(cfg)
    try:
        w = cell.world
        gt = SimGroundTruth(cell, cfg, probe=False)
        o = w.add_object(find_object(list_objects("procedural"), "000"), (0.5, -0.05, 0.3))
        quat = p.getQuaternionFromEuler([np.pi / 4, 0.3, 0])
        # a mesh turned 45 degrees, its lowest point 30 mm above the table: its box reaches lower
        p.resetBasePositionAndOrientation(o.body_id, [0.5, -0.05, 0.3], quat, physicsClientId=w.client)
        lo = w.aabb(o.body_id)[0]
        closest = p.getClosestPoints(o.body_id, w.table_id, 1.0, physicsClientId=w.client)
        lowest = min(c[8] for c in closest)
        dz = 0.03 - lowest
        p.resetBasePositionAndOrientation(o.body_id, [0.5, -0.05, 0.3 + dz], quat, physicsClientId=w.client)
        lo = w.aabb(o.body_id)[0]
        table = float(w.table_height)
        assert lo[2] < table + gt.table_clearance, "the box would call it clear already: no test of the geometry"
        assert gt._clear_of_table(o.body_id, lo, table)
        p.resetBasePositionAndOrientation(o.body_id, [0.5, -0.05, 0.3 + dz - 0.02], quat, physicsClientId=w.client)
        assert not gt._clear_of_table(o.body_id, w.aabb(o.body_id)[0], table)  # 10 mm above: not clear
    finally:
        cell.close()
