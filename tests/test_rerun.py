"""A real .rrd written by the supervisor's Rerun log, read back without a viewer."""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_fsm import BlankCamera, StillArm, StillGripper

from cell.config import CellConfig
from cell.experiment.episode import FixedScene, run_rounds, same_parts
from cell.experiment.runfolder import RunFolder, read_jsonl
from cell.logging.rerun_log import RerunLog, gripper_outline, score_colors
from cell.replay.rrd import RecordingError, complete_prefix, format_attempt_table, read_recording
from cell.supervisor.states import Outcome, State
from cell.types import Grasp, PointCloud
from robots.clocks import ManualClock
from robots.hal import CellHardware
from robots.types import JointTrajectory

O = Outcome


def _behaviours(verify_outcomes: list[Outcome]):
    """Behaviours that produce loggable data as the real ones do, with scripted results."""
    outcomes = list(verify_outcomes)

    def perceive(ctx):
        if not outcomes:
            ctx.reason = "nothing left"
            return O.AREA_CLEAR
        frame = ctx.hw.camera.capture()
        ctx.log.frame(ctx, frame)
        ctx.log.cloud(ctx, PointCloud(ctx.rng.uniform(-0.1, 0.1, (6000, 3)) + [0.5, 0, 0.05]))
        ctx.hw.clock.sleep(0.2)
        return O.OK

    def sample(ctx):
        T = np.tile(np.eye(4), (5, 1, 1))
        T[:, :3, 3] = ctx.rng.uniform(-0.1, 0.1, (5, 3))
        ctx.candidates = [Grasp(t, 0.05) for t in T]
        return O.OK

    def score(ctx):
        s = np.linspace(0.1, 0.9, len(ctx.candidates))
        for g, v in zip(ctx.candidates, s, strict=True):
            g.score = float(v)
        ctx.log.candidates(ctx, ctx.candidates, s)
        ctx.order = list(np.argsort(-s))
        return O.OK

    def plan(ctx):
        ctx.chosen = ctx.candidates[ctx.order[0]]
        ctx.log.chosen(ctx, ctx.chosen)
        ctx.record.grasp = {"score": ctx.chosen.score}
        ctx.record.planning_outcome = "ok"
        return O.OK

    def grasp(ctx):
        t = np.linspace(0.0, 1.0, 241)
        q = np.outer(t, np.full(6, 0.2))
        ctx.hw.clock.sleep(1.0)
        ctx.log.executed(ctx, JointTrajectory(t, q, np.zeros_like(q)))
        return O.OK

    def verify(ctx):
        return outcomes.pop(0)

    def ok(ctx):
        return O.OK

    return {
        State.PERCEIVE: perceive,
        State.SAMPLE: sample,
        State.SCORE: score,
        State.PLAN: plan,
        State.GRASP: grasp,
        State.VERIFY: verify,
        State.DROP: ok,
        State.RECOVER: ok,
        State.UNLOCK: ok,
    }


def _run(tmp_path, verify_outcomes):
    cfg = CellConfig()
    hw = CellHardware(StillArm(), StillGripper(), BlankCamera(), ManualClock())
    folder = RunFolder(tmp_path, cfg)
    log = RerunLog(folder.recording_path, cfg.supervisor.rerun)
    summary = run_rounds(
        cfg,
        same_parts(hw, None, FixedScene(objects=3)),
        folder=folder,
        log=log,
        behaviours=_behaviours(verify_outcomes),
        rounds=1,
        seed=5,
    )
    log.close()
    folder.close()
    return summary


def test_recording_holds_the_attempts_of_attempts_jsonl(tmp_path):
    summary = _run(tmp_path, [O.HOLDING, O.MISSED, O.HOLDING])
    rows, _ = read_jsonl(tmp_path / "attempts.jsonl")
    assert len(rows) == 3 and summary["attempts"] == 3 and summary["gsr"] == pytest.approx(2 / 3)
    c = read_recording(tmp_path / "run.rrd")
    assert c.salvaged_bytes is None
    for ent in (
        "camera/rgb",
        "camera/depth",
        "perception/cloud",
        "grasps/candidates",
        "grasps/chosen",
        "fsm/state",
        "fsm/transitions",
        "attempts/row",
        "attempts/log",
        "attempts/table",
        "rounds/log",
        "timeline/fsm",
        "timeline/verify",
        "metrics/verify_success",
    ):
        assert ent in c.entities, ent
    assert [a["attempt_index"] for a in c.attempts] == [1, 2, 3]
    # the rows in the recording are the rows of attempts.jsonl, bar the size measured after logging
    for a, r in zip(c.attempts, rows, strict=True):
        r = dict(r, extra={k: v for k, v in r["extra"].items() if not k.startswith("rrd_bytes")})
        assert a == json.loads(json.dumps(r))
    assert format_attempt_table(c.attempts) == format_attempt_table(rows)
    assert "P>S>Sc>Pl>G>V>D" in format_attempt_table(rows)
    assert c.rounds and c.rounds[0]["attempts"] == 3
    assert {s for _, _, s in c.states} >= {"PERCEIVE", "GRASP", "VERIFY", "DONE"}
    # size per attempt is measured and written with the row
    assert all(r["extra"]["rrd_bytes_attempt"] > 0 for r in rows)


def test_truncated_recording_gives_an_error_and_what_could_be_read(tmp_path):
    _run(tmp_path, [O.HOLDING, O.HOLDING, O.MISSED])
    data = (tmp_path / "run.rrd").read_bytes()
    cut = tmp_path / "cut.rrd"
    cut.write_bytes(data[: int(len(data) * 0.8)])
    with pytest.raises(RecordingError, match="damaged or truncated") as err:
        read_recording(cut)
    part = err.value.contents
    assert part is not None and part.salvaged_bytes == complete_prefix(cut.read_bytes())
    assert "fsm/state" in part.entities
    # what was salvaged is the whole recording's beginning, row for row: nothing invented
    full = read_recording(tmp_path / "run.rrd")
    assert 0 < len(part.attempts) <= len(full.attempts) == 3
    assert part.attempts == full.attempts[: len(part.attempts)]


def test_not_a_recording(tmp_path):
    junk = tmp_path / "junk.rrd"
    junk.write_bytes(b"hello, this is not rerun data" * 10)
    with pytest.raises(RecordingError, match="not a Rerun recording"):
        read_recording(junk)
    with pytest.raises(RecordingError, match="does not exist"):
        read_recording(tmp_path / "missing.rrd")


def test_score_colours_and_gripper_shape():
    c = score_colors(np.array([0.0, 0.5, 1.0]))
    assert tuple(c[0]) == (255, 0, 0) and tuple(c[2]) == (0, 255, 0) and tuple(c[1]) == (255, 255, 0)
    T = np.eye(4)
    T[:3, 3] = [1.0, 2.0, 3.0]
    fingers, stem = gripper_outline(T, 0.04)
    assert np.allclose(fingers[1], [1.0, 1.98, 3.0]) and np.allclose(fingers[2], [1.0, 2.02, 3.0])
    assert stem[1][0] < 1.0  # the stem points back along -approach


def test_robot_from_urdf_is_posed_over_time(tmp_path):
    from robots import description as desc
    try:
        urdf = desc.ur5_2f85_urdf()
    except Exception as exc:  # model packages missing
        pytest.skip(f"robot description unavailable: {exc}")
    from types import SimpleNamespace

    log = RerunLog(
        tmp_path / "robot.rrd", urdf=urdf, arm_joints=desc.ARM_JOINTS, gripper_joint=desc.GRIPPER_DRIVE_JOINT
    )
    ctx = SimpleNamespace(hw=SimpleNamespace(clock=ManualClock()), attempts=1, round_index=0)
    ctx.hw.clock.sleep(2.0)
    t = np.linspace(0.0, 2.0, 481)
    q = np.outer(t, np.full(6, 0.3))
    log.executed(ctx, JointTrajectory(t, q, np.zeros_like(q), joint_names=desc.ARM_JOINTS))
    log.joint_state(ctx, q[-1], gripper_width=0.02)
    log.close()
    c = read_recording(tmp_path / "robot.rrd")
    assert "robot/joint_transforms" in c.entities
    assert any(e.endswith("visual_0") for e in c.entities)  # link meshes from the URDF
