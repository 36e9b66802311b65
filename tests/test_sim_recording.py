"""The simulated scene in the recording, under sim/: object meshes once per round, their poses at
every state change (and at every physics step in `cell replay --resim --rerun`), the bin and
table, and the ground-truth label next to VERIFY's; none of it on a cell without a simulator.
The run's layout (blueprint) is read back from the file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_rerun import _run
from typer.testing import CliRunner

from cell.cli import app
from cell.experiment.runfolder import read_jsonl
from cell.logging import entities as E
from cell.logging.rrdfile import entity, read_chunks, timeline_values
from cell.replay.rrd import read_blueprint, read_recording
from cell.supervisor.states import Outcome


def _rows(path: Path, ent: str, column: str) -> int:
    return sum(c.num_rows for c in read_chunks(path) if entity(c) == ent and column in c.to_record_batch().schema.names)


def _texts(path: Path, ent: str) -> list[str]:
    out = []
    for c in read_chunks(path):
        if entity(c) == ent:
            out += [t[0] for t in c.to_record_batch().column("TextLog:text").to_pylist() if t]
    return out


def test_a_cell_without_a_simulator_records_no_sim_entity_and_carries_its_layout(tmp_path: Path) -> None:
    _run(tmp_path, [Outcome.HOLDING, Outcome.MISSED])  # FixedScene: no ground truth, as on hardware
    c = read_recording(tmp_path / "run.rrd")
    assert not [e for e in c.entities if e == E.SIM or e.startswith(E.SIM + "/")]
    assert [ln.split(":")[0] for ln in _texts(tmp_path / "run.rrd", E.ATTEMPT_LOG)] == [
        "round 0 attempt 1",
        "round 0 attempt 2",
    ]
    bp = read_blueprint(tmp_path / "run.rrd")
    assert bp is not None and bp.auto_views is False and bp.auto_layout is False and bp.timeline == E.SIM_TIME
    kinds = {v.name: v.kind for v in bp.views}
    assert kinds["Scene"] == "3D" and kinds["Camera RGB"] == kinds["Camera depth"] == "2D"
    assert kinds["FSM"] == kinds["Attempts"] == "TextLog" and kinds["Attempt timeline"] == "StateTimeline"
    assert kinds["Attempts this round"] == "TextDocument" and kinds["Success and score"] == "TimeSeries"
    # the JSON rows that `cell replay` reads are in no view; their readable forms are
    shown = [q for v in bp.views for q in v.contents]
    assert not any(E.ATTEMPT_ENTITY in q or E.ROUND_ENTITY in q for q in shown)
    assert f"+ /{E.ATTEMPT_LOG}" in bp.view("Attempts").contents


def test_the_robot_is_drawn_by_its_visual_meshes_in_the_world_frame(tmp_path: Path) -> None:
    from cell.logging.rerun_log import RerunLog
    from robots import description as D

    T = np.eye(4)
    T[:3, 3] = (0.1, -0.2, 0.3)
    log = RerunLog(tmp_path / "r.rrd", urdf=D.ur5_2f85_urdf(), arm_joints=D.ARM_JOINTS, T_world_base=T)
    log.close()
    entities = read_recording(tmp_path / "r.rrd").entities
    scene = read_blueprint(tmp_path / "r.rrd").view("Scene")
    hidden = [q[2:].removesuffix("/**") for q in scene.contents if q.startswith("- ")]
    collision = [f"/{e}" for e in entities if f"/{E.COLLISION_GEOMETRIES}/" in e]
    visual = [f"/{e}" for e in entities if "/visual_geometries/" in e]
    assert collision and visual and hidden
    assert all(any(e.startswith(h + "/") for h in hidden) for e in collision)  # the collision meshes: hidden
    assert not any(e.startswith(h + "/") for h in hidden for e in visual)  # the visual ones: shown
    assert all(
        any(e.startswith(q[2:].removesuffix("/**")) for q in scene.contents if q.startswith("+ ")) for e in visual
    )
    # the URDF's named frames hang from the world (the root entity's frame) at the robot's base pose
    edge = [c for c in read_chunks(tmp_path / "r.rrd") if entity(c) == f"{E.ROBOT}/world_to_base"]
    batch = edge[0].to_record_batch()
    assert batch.column("Transform3D:parent_frame").to_pylist() == [["tf#/"]]
    assert batch.column("Transform3D:child_frame").to_pylist() == [["base_link"]]
    assert np.allclose(batch.column("Transform3D:translation").to_pylist()[0][0], (0.1, -0.2, 0.3))


@pytest.mark.slow
def test_a_simulated_run_records_the_scene_and_its_truth_and_resim_records_every_step(tmp_path: Path) -> None:
    run = tmp_path / "run"
    args = ["run", "--protocol", "single", "--objects", "1", "--rounds", "1", "--seed", "5", "--max-attempts", "2"]
    res = CliRunner().invoke(app, [*args, "--scorer", "antipodal", "--out", str(run)])
    assert res.exit_code == 0, res.output
    rrd = run / "run.rrd"
    rows, _ = read_jsonl(run / "attempts.jsonl")
    transitions, _ = read_jsonl(run / "transitions.jsonl")
    names = {str(o["name"]) for r in rows for o in r["extra"]["scene_start"]["objects"]}
    objects = [e for e in read_recording(rrd).entities if e.startswith(E.SIM_OBJECTS + "/")]
    assert {e.rsplit("/", 1)[1] for e in objects} == names
    obj = objects[0]
    assert _rows(rrd, obj, "Mesh3D:vertex_positions") == 1  # the mesh once (one round)
    assert _rows(rrd, obj, "Transform3D:translation") >= len(transitions)  # a pose at every state change
    assert _rows(rrd, E.SIM_BIN, "Mesh3D:vertex_positions") == 1
    labels = _texts(rrd, E.SIM_TRUTH_LOG)
    assert len(labels) == len(rows)
    for line, r in zip(labels, rows, strict=True):
        truth = "ground truth held" if r["ground_truth_success"] else "ground truth not held"
        assert line.startswith(f"attempt {r['attempt_index']}: {truth}") and f"VERIFY {r['verify_outcome']}" in line
    bp = read_blueprint(rrd)
    scene = bp.view("Scene")
    assert f"+ /{E.SIM_OBJECTS}/**" in scene.contents
    assert any(q.startswith("- /robot/") and q.endswith(f"/{E.COLLISION_GEOMETRIES}/**") for q in scene.contents)

    # the first attempt re-simulated and recorded: robot and objects at every physics step
    out = tmp_path / "resim.rrd"
    res = CliRunner().invoke(app, ["replay", str(run), "--attempt", "1", "--resim", "--rerun", str(out)])
    assert res.exit_code == 0, res.output
    steps = _rows(out, obj, "Transform3D:translation")
    sim_s = rows[0]["timings"]["attempt_sim_s"]
    assert steps > 0.5 * 240 * sim_s  # about one per 1/240 s step of the grasp stages
    t = np.concatenate(
        [v for c in read_chunks(out) if entity(c) == obj and (v := timeline_values(c, E.SIM_TIME)) is not None]
    )
    assert np.median(np.diff(np.unique(t))) == pytest.approx(1e9 / 240, rel=0.01)
    assert len(_texts(out, E.SIM_TRUTH_LOG)) == 1 and _rows(out, E.ROBOT_JOINTS, "Transform3D:child_frame") > 100


def test_the_scene_view_opens_on_the_cells_own_work_area_and_a_rewritten_layout_keeps_it(tmp_path: Path) -> None:
    from cell.config import load_config
    from cell.experiment.inprocess import make_run_logger
    from cell.logging.blueprint import EYE_POSITION, EYE_TARGET
    from cell.logging.rrdfile import layout_for, write_chunks

    cfg = load_config(overrides=["world.work_area_center=[0.0,0.55]", "world.table_extent=[-0.4,0.6,0.2,1.0]"])
    log = make_run_logger(cfg, tmp_path / "r.rrd")
    log.close()
    position, target = read_blueprint(tmp_path / "r.rrd").view("Scene").eye
    assert np.allclose(target[:2], (0.0, 0.55), atol=1e-6)
    # seen from beyond the area along the base -> area direction (+y here), above the table
    assert position[1] > target[1] + 0.5 and position[2] > target[2] + 0.5
    # a merged or cut recording's layout is built again from its chunks: the view goes with them
    chunks = read_chunks(tmp_path / "r.rrd")
    write_chunks(tmp_path / "m.rrd", chunks, layout_for(chunks), application_id="cell", recording_id="m")
    assert np.allclose(read_blueprint(tmp_path / "m.rrd").view("Scene").eye, (position, target), atol=1e-6)
    # the default cell: the default view
    log = make_run_logger(load_config(), tmp_path / "d.rrd")
    log.close()
    assert np.allclose(read_blueprint(tmp_path / "d.rrd").view("Scene").eye, (EYE_POSITION, EYE_TARGET), atol=1e-6)
