"""Perception + GPG on frames rendered by the simulator's camera (PyBullet DIRECT)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cell.config import load_config
from cell.grasping.collision import HandCollisionChecker, closing_mask
from cell.grasping.hand import ROBOTIQ_2F85 as HAND
from cell.perception import frame_to_world_points
from cell.perception.detect import detect
from cell.perception.work_area import perception_config_for

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def pile():
    from cell.experiment.sim.scenes import build_scene, scene_rng
    from robots.sim.backend import make_backend

    cfg = load_config(overrides=['scene.protocol="pile"', "scene.objects=5", "scene.seed=7"])
    cell = make_backend(cfg)
    try:
        build_scene(cell.world, cfg.scene, scene_rng(7))
        frame, mask = cell.camera.capture_with_mask()
        ids = {o.body_id: o.name for o in cell.world.objects}
        table = cell.world.table_height
    finally:
        cell.close()
    det = detect([frame], perception_config_for(cfg, table), cfg, np.random.default_rng(7))
    return frame, mask, ids, table, det


def test_pile_gives_100_collision_free_candidates_on_every_visible_object(pile) -> None:
    frame, mask, ids, table, det = pile
    assert det.ok, det.perception.reason
    assert len(det.grasps) >= 100
    pts, idx = frame_to_world_points(frame)
    body = mask.reshape(-1)[idx]
    Ts = np.stack([g.T_world_grasp for g in det.grasps])
    covered = {}
    for bid, name in ids.items():
        obj = pts[body == bid]
        if len(obj) < 300:  # hidden or nearly so
            continue
        n = 0
        for T in Ts:
            pg = (obj - T[:3, 3]) @ T[:3, :3]
            n += int(np.count_nonzero(closing_mask(pg, HAND, HAND.max_width)) >= 20)
        covered[name] = n
    assert len(covered) >= 3
    print("candidates per visible object:", covered)
    assert all(n >= 1 for n in covered.values()), covered
    # collision-free against the perceived objects and the table the camera saw (as points)
    scene = det.perception.scene_cloud.points
    table_pts = scene[np.abs(scene[:, 2] - table) < 0.003]
    assert not HandCollisionChecker(det.perception.cloud.points, HAND, None).collisions(Ts).any()
    assert not HandCollisionChecker(table_pts, HAND, None).collisions(Ts).any()
    approaches = np.array([g.approach for g in det.grasps])
    np.testing.assert_allclose(np.linalg.norm(approaches, axis=1), 1.0, atol=1e-9)  # unit vectors
    assert approaches[:, 2].max() <= 1e-9  # none approaches from below the table (change 2)
    assert approaches[:, 2].min() < -0.5  # and the pile is approached from above, mostly


def test_plane_is_the_simulated_table(pile) -> None:
    _f, _m, _ids, table, det = pile
    plane = det.perception.plane
    assert plane.normal[2] > 0.999
    assert -plane.d == pytest.approx(table, abs=0.002)


def test_cell_detect_writes_candidates(tmp_path) -> None:
    from typer.testing import CliRunner

    from cell.cli import app

    out = tmp_path / "grasps.json"
    rrd = tmp_path / "out.rrd"
    r = CliRunner().invoke(
        app,
        [
            "detect",
            "--protocol",
            "pile",
            "--objects",
            "3",
            "--seed",
            "3",
            "--scorer",
            "none",
            "--json",
            str(out),
            "--rerun",
            str(rrd),
        ],
    )
    assert r.exit_code == 0, r.output
    data = json.loads(out.read_text())
    assert data["ok"] and len(data["grasps"]) > 0
    g = data["grasps"][0]
    assert len(g["position"]) == 3 and np.linalg.norm(g["quaternion_xyzw"]) == pytest.approx(1.0, abs=1e-6)
    assert g["points_in_closing_area"] >= 1 and len(g["points_in_hand"]) == 500
    assert set(data["timings_s"]) >= {"perception", "sampling", "collision", "crop"}
    assert rrd.stat().st_size > 1000
    from rerun.chunk import RrdReader

    paths = {c.entity_path for c in RrdReader(str(rrd)).stream().to_chunks()}
    assert {"/perception/cloud", "/grasps/candidates"} <= paths


def test_cell_detect_rejects_bad_input() -> None:
    from typer.testing import CliRunner

    from cell.cli import app

    r = CliRunner().invoke(app, ["detect", "--scorer", "bogus"])
    assert r.exit_code != 0 and "bogus" in str(r.exception or r.output)


@pytest.fixture(scope="module")
def box_and_cylinder():
    from robots.sim.camera import SimCamera
    from robots.sim.objects import list_objects
    from robots.sim.world import SimWorld

    cfg = load_config()
    world = SimWorld(cfg)
    try:
        specs = {s.name: s for s in list_objects("primitives")}
        th = world.table_height
        world.add_object(specs["box_30x50x80"], (0.45, -0.07, th + 0.04))
        world.add_object(specs["cylinder_60x80"], (0.55, 0.08, th + 0.04))
        world.step(60)
        frame = SimCamera(world, cfg.camera).capture()
    finally:
        world.close()
    det = detect([frame], perception_config_for(cfg, th), cfg, np.random.default_rng(0))
    return det, th, cfg


def test_sim_rendered_box_and_cylinder(box_and_cylinder) -> None:
    from cell.grasping.gpg import voxel_downsample

    det, th, cfg = box_and_cylinder
    assert det.ok, det.perception.reason
    P, N = det.perception.cloud.points, det.perception.cloud.normals
    coarse, coarse_n = voxel_downsample(P, N, cfg.sampling.search_voxel)
    on_cyl, on_box, cyl_side_tilt, box_aligned = 0, 0, [], 0
    for g in det.grasps:
        pg = (P - g.position) @ g.T_world_grasp[:3, :3]
        held = P[closing_mask(pg, HAND, g.width)]
        near_cyl = np.hypot(held[:, 0] - 0.55, held[:, 1] - 0.08) < 0.034
        if near_cyl.mean() > 0.9:
            on_cyl += 1
            sp, sn = coarse[g.info["sample"]], coarse_n[g.info["sample"]]
            if abs(sn[2]) < 0.3 and sp[2] < th + 0.07:  # sampled on the curved side
                cyl_side_tilt.append(np.degrees(np.arcsin(min(1.0, abs(g.closing[2])))))
        elif near_cyl.mean() < 0.1:
            on_box += 1
            c = np.abs(g.closing)
            box_aligned += int(max(c[0], c[1]) > np.cos(np.radians(5.0)))
    assert on_cyl >= 30 and on_box >= 30
    # on the cylinder's side the curvature axis is the cylinder's: the closing axis stays
    # horizontal, so it meets the side's (radial) normals at the contacts
    tilt = np.array(cyl_side_tilt)
    assert len(tilt) >= 20 and np.mean(tilt < 5.0) >= 0.75
    assert box_aligned >= 10  # across a pair of the box's side faces
    Ts = np.stack([g.T_world_grasp for g in det.grasps])
    g = np.arange(0.25, 0.75, 0.003)
    X, Y = np.meshgrid(g, g - 0.5)
    table = np.column_stack([X.ravel(), Y.ravel(), np.full(X.size, th)])
    assert not HandCollisionChecker(table, HAND, None).collisions(Ts).any()
    assert max(g.approach[2] for g in det.grasps) <= 1e-9
