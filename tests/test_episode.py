"""End to end: a 3-object pile with the antipodal scorer, through `cell run` and `cell replay`."""

from __future__ import annotations

import csv
import json

import pytest
from typer.testing import CliRunner

from cell.cli import app
from cell.experiment.failure_classes import CLASSES
from cell.experiment.metrics import summarize_run
from cell.experiment.runfolder import read_jsonl
from cell.replay.rrd import format_attempt_table, read_recording


@pytest.mark.slow
def test_pile_of_three_with_antipodal_runs_to_completion(tmp_path):
    out = tmp_path / "run"
    runner = CliRunner()
    res = runner.invoke(
        app,
        [
            "run",
            "--protocol",
            "pile",
            "--objects",
            "3",
            "--rounds",
            "1",
            "--seed",
            "0",
            "--scorer",
            "antipodal",
            "--max-attempts",
            "3",
            "--out",
            str(out),
        ],
    )
    assert res.exit_code == 0, res.output
    assert "antipodal" in res.output and "GSR" in res.output
    for name in ("config.toml", "attempts.jsonl", "transitions.jsonl", "rounds.csv", "summary.json", "run.rrd"):
        assert (out / name).is_file(), name
    rows, warnings = read_jsonl(out / "attempts.jsonl")
    assert not warnings and 1 <= len(rows) <= 3
    for r in rows:
        assert r["scene_seed"] == 0 and r["grasp"]["score"] is not None
        assert isinstance(r["ground_truth_success"], bool)
        assert not r["ground_truth_success"] or r["extra"]["object"]  # a labelled success names what it held
        assert r["transitions"][0]["source"] == "PERCEIVE" and all(t["reason"] for t in r["transitions"])
        assert "decision_wall_s" in r["timings"] and "attempt_sim_s" in r["timings"]
        # the failure taxonomy (docs/failures.md): a class on every attempt that failed or was not
        # delivered, none on a delivered success
        delivered_here = r["ground_truth_success"] and r["extra"]["object"] in r["extra"].get("delivered_to_bin", [])
        failure = r["extra"].get("failure")
        assert (failure is None) == bool(delivered_here), r["extra"]
        assert failure is None or (failure["class"] in CLASSES and failure["target"])
        if r["planning_outcome"].startswith("ok"):  # where the plan let go: the TCP inside the bin's square
            drop = r["extra"]["drop"]
            assert len(drop["offset"]) == 2 and max(abs(v) for v in drop["offset"]) <= 0.07 + 1e-9
            assert drop["overhang"] is None or drop["overhang"] >= 0.0
    with open(out / "rounds.csv") as f:
        rounds = list(csv.DictReader(f))
    assert len(rounds) == 1 and rounds[0]["end_state"] in ("DONE", "FAULT") and rounds[0]["objects_placed"] == "3"
    # removed = delivered to the bin, each object once (a verify false negative must not count twice)
    delivered = [n for r in rows for n in r["extra"].get("delivered_to_bin", [])]
    assert len(set(delivered)) == len(delivered) == int(rounds[0]["objects_removed"]) <= 3
    summary = json.loads((out / "summary.json").read_text())
    recomputed = summarize_run(out)
    for key in ("attempts", "successes", "gsr", "dr", "objects_placed", "objects_removed"):
        assert summary[key] == recomputed[key], key
    assert summary["rrd_bytes_per_attempt"] > 0

    # the recording holds the same attempts, and `cell replay --summary` prints them
    rec = read_recording(out / "run.rrd")
    assert "robot/joint_transforms" in rec.entities and "perception/cloud" in rec.entities
    assert format_attempt_table(rec.attempts) == format_attempt_table(rows)
    res = runner.invoke(app, ["replay", str(out / "run.rrd"), "--summary"])
    assert res.exit_code == 0, res.output
    assert format_attempt_table(rows) in res.output

    # the first attempt can be re-simulated from the run folder
    res = runner.invoke(app, ["replay", str(out), "--attempt", str(rows[0]["attempt_index"]), "--resim"])
    assert res.exit_code == 0, res.output
    assert "outcome reproduces:" in res.output and "recorded:" in res.output


def test_ground_truth_label_needs_the_object_lifted_into_the_hand():
    import numpy as np
    import pybullet as p

    from cell.config import CellConfig
    from cell.experiment.sim.oracle import SimGroundTruth
    from robots.sim.backend import make_backend
    from robots.sim.objects import list_objects

    cfg = CellConfig()
    cell = make_backend(cfg)
    try:
        world = cell.world
        spec = list_objects("primitives")[0]
        obj = world.add_object(spec, (0.5, 0.0, 0.05))
        world.step(240)
        gt = SimGroundTruth(cell, cfg)
        gt.mark()
        assert gt.label_held(None) == (False, None)  # still on the table
        assert gt.objects_in_area() == 1
        # put it where the TCP is, 20 cm up: lifted and in the hand
        tcp = np.asarray(cell.arm.tcp_pose())[:3, 3]
        p.resetBasePositionAndOrientation(obj.body_id, tcp.tolist(), (0, 0, 0, 1), physicsClientId=world.client)
        held, name = gt.label_held(None)
        assert held and name == obj.name
        # lifted but far from the hand: not a grasp
        p.resetBasePositionAndOrientation(obj.body_id, (0.5, 0.2, 0.3), (0, 0, 0, 1), physicsClientId=world.client)
        assert gt.label_held(None)[0] is False
        # dropped in the bin: removed between attempts
        p.resetBasePositionAndOrientation(
            obj.body_id, (world.bin_pose[0, 3], world.bin_pose[1, 3], 0.05), (0, 0, 0, 1), physicsClientId=world.client
        )
        tidied = gt.after_attempt()
        assert tidied.in_bin == (obj.name,) and tidied.off_table == () and world.objects == []
    finally:
        cell.close()


def test_an_object_in_a_bin_on_a_stand_is_delivered() -> None:
    """The ground truth counted an object in the bin only below the table + 0.3 m: in a bin standing
    30 cm up, every delivery was "missed_the_bin" and missing from DR."""
    from cell.config import load_config
    from cell.experiment.sim.oracle import SimGroundTruth
    from robots.sim.backend import make_backend
    from robots.sim.objects import find_object, list_objects

    for bz in (0.0, 0.3):
        cfg = load_config(None, [f"world.bin_center=[0.32,-0.4,{bz}]"])
        cell = make_backend(cfg)
        try:
            w = cell.world
            w.add_object(find_object(list_objects("primitives"), "cube_50"), (0.32, -0.40, bz + 0.05))
            w.step(480)
            tidied = SimGroundTruth(cell, cfg, probe=False).after_attempt()
            assert len(tidied.in_bin) == 1 and w.objects == [], (bz, tidied)
            # on the table under the raised bin's footprint is not in it
            if bz > 0:
                w.add_object(find_object(list_objects("primitives"), "cube_50"), (0.32, -0.40, 0.03))
                assert SimGroundTruth(cell, cfg, probe=False).after_attempt().in_bin == ()
        finally:
            cell.close()


def test_a_tilted_body_resting_in_the_bin_is_delivered() -> None:
    """PyBullet's AABB of a turned mesh bounds its rotated local box: a body resting tilted in the
    bin reaches 4 cm "below" the floor by it. A test on the AABB's lower corner left it out of the
    bin (and changed the default cell's rows); the body's centre is what rests above the floor."""
    import pybullet as p

    from cell.config import CellConfig
    from cell.experiment.sim.oracle import SimGroundTruth
    from robots.sim.backend import make_backend
    from robots.sim.objects import find_object, list_objects

    cfg = CellConfig()
    cell = make_backend(cfg)
    try:
        w = cell.world
        bx, by, bz = cfg.world.bin_center
        o = w.add_object(find_object(list_objects("procedural"), "008"), (bx, by, 0.3))
        quat = p.getQuaternionFromEuler([0.9, 0.5, 0.3])
        p.resetBasePositionAndOrientation(o.body_id, [bx, by, 0.3], quat, physicsClientId=w.client)
        w.step(600)
        lo, hi = w.aabb(o.body_id)
        assert lo[2] < bz - 0.02 < bz < (lo[2] + hi[2]) / 2  # the case: a loose AABB, a centre above the floor
        assert SimGroundTruth(cell, cfg, probe=False).after_attempt().in_bin == (o.name,)
    finally:
        cell.close()


@pytest.mark.slow
def test_floating_hand_round(tmp_path):
    out = tmp_path / "float"
    res = CliRunner().invoke(
        app,
        [
            "run",
            "--hand",
            "floating",
            "--objects",
            "2",
            "--rounds",
            "1",
            "--seed",
            "0",
            "--scorer",
            "antipodal",
            "--max-attempts",
            "2",
            "--out",
            str(out),
        ],
    )
    assert res.exit_code == 0, res.output
    rows, _ = read_jsonl(out / "attempts.jsonl")
    assert rows and all(r["extra"]["planner"] == "floating" for r in rows)
    # the hand never hits a protective stop (the parked arm is not moved): no attempt ends in FAULT
    assert all(t["target"] != "FAULT" for r in rows for t in r["transitions"])
    assert "FAULT" not in (out / "rounds.csv").read_text()
    res = CliRunner().invoke(app, ["replay", str(out), "--attempt", "1", "--resim"])
    assert res.exit_code != 0 and "floating" in str(res.exception)


def test_an_object_at_rest_outside_the_work_area_is_not_part_of_the_round() -> None:
    # a scene that settles with a cup rolled out of the work area hands the cell an object it is
    # not asked to clear (its camera crop may not hold it): the round starts without it
    from cell.config import CellConfig
    from cell.experiment.sim.oracle import SimGroundTruth
    from robots.sim.backend import make_backend
    from robots.sim.objects import find_object, list_objects

    cfg = CellConfig()
    cell = make_backend(cfg)
    try:
        w = cell.world
        cx, cy = cfg.world.work_area_center
        half = cfg.world.work_area_size / 2
        cube = find_object(list_objects("primitives"), "cube_40")
        inside = w.add_object(cube, (cx + half - 0.03, cy, 0.03))
        outside = w.add_object(cube, (cx, cy - half - 0.04, 0.03))
        w.step(120)
        gt = SimGroundTruth(cell, cfg, probe=False)
        assert gt.drop_outside_area() == (outside.name,)
        assert [o.name for o in w.objects] == [inside.name] and gt.objects_in_area() == 1
        assert gt.drop_outside_area() == ()
    finally:
        cell.close()


def test_a_failed_attempt_is_put_on_the_object_its_grasp_was_planned_on() -> None:
    """A grasp that pushes its target away leaves a neighbour nearest the grasp: the row names the
    object nearest it when PLAN passed it (per-object tables count the failure there)."""
    from types import SimpleNamespace

    import numpy as np
    import pybullet as p

    from cell.config import CellConfig
    from cell.experiment.sim.oracle import SimGroundTruth
    from cell.supervisor.runner import Transition
    from robots.sim.backend import make_backend
    from robots.sim.objects import find_object, list_objects

    cfg = CellConfig()
    cell = make_backend(cfg)
    try:
        w = cell.world
        cx, cy = cfg.world.work_area_center
        cube = find_object(list_objects("primitives"), "cube_40")
        target = w.add_object(cube, (cx, cy, 0.03))
        neighbour = w.add_object(cube, (cx + 0.08, cy, 0.03))
        w.step(120)
        gt = SimGroundTruth(cell, cfg, probe=False)
        T = np.eye(4)
        T[:3, 3] = w.object_pose(target.body_id)[:3, 3] + [0.03, 0.0, 0.0]  # beside it, towards the neighbour
        ctx = SimpleNamespace(chosen=SimpleNamespace(T_world_grasp=T), record=None)
        gt.mark(None)
        assert gt.attempt_target(ctx) == target.name  # no plan yet: the nearest now
        gt.observe(ctx, Transition(0, 1, 3, "PLAN", "ok", "GRASP", "planned", 0.0, 0.0, 0.0))
        # the grasp knocked it off the table's middle: the neighbour is now the nearest
        p.resetBasePositionAndOrientation(target.body_id, [cx - 0.2, cy, 0.03], [0, 0, 0, 1], physicsClientId=w.client)
        assert gt.target_object(ctx) == neighbour.name
        assert gt.attempt_target(ctx) == target.name
        gt.mark(None)  # the next attempt
        assert gt.attempt_target(ctx) == neighbour.name
    finally:
        cell.close()
