"""The pieces of a hardware run around the supervisor: the operator's prompt, the rounds of
``scene.reset = none``, the home move that cannot be planned (FAULT, never an unchecked move), and
``--resume`` of a hardware run (in this process, its own recording)."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterator
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from fakes import virtual_faults
from typer.testing import CliRunner

from cell.cli import app
from cell.config import CellConfig, load_config
from cell.errors import UserError
from cell.experiment.hardware.operator import TerminalOperator, stop_after
from cell.experiment.hardware.setup import hardware_parts
from cell.experiment.runfolder import load_run
from cell.replay.rrd import read_recording
from cell.types import PointCloud
from robots.hal import CellHardware
from robots.hardware_backend import make_backend
from robots.types import JointTrajectory

VIRTUAL = Path(__file__).resolve().parents[1] / "examples" / "virtual_cell.toml"


def test_the_operator_is_asked_until_the_answer_is_a_count() -> None:
    answers, said = iter(["three", "", "2"]), []
    op = TerminalOperator(ask=lambda q: next(answers), say=said.append)
    assert op.scene_set(0, 5, 4) == 4  # an empty answer takes the default after one bad one
    assert said == ["'three' is not a count of objects (0-30)"]
    assert op.scene_set(1, 6, 4) == 2
    assert TerminalOperator(yes=True, say=said.append).scene_set(2, 7, 3) == 3

    def closed(q: str) -> str:
        raise EOFError

    with pytest.raises(UserError, match="use --yes"):
        TerminalOperator(ask=closed).scene_set(0, 0, 3)


def test_when_a_hardware_run_stops() -> None:
    each, once = load_config(VIRTUAL), load_config(VIRTUAL, ['scene.reset="none"'])
    fault = {"round_index": 0, "end_state": "FAULT", "end_reason": "fault: SafetyStopError: ..."}
    clear = {"round_index": 1, "end_state": "DONE", "end_reason": "area_clear: 0 object points"}
    failures = {"round_index": 1, "end_state": "DONE", "end_reason": "max_consecutive_failures: 2"}
    assert stop_after(each)(fault) and stop_after(once)(fault).startswith("round 0 ended in FAULT")
    assert stop_after(each)(clear) is None  # the next round gets a new scene
    assert stop_after(once)(clear) == "the work area is clear"
    assert stop_after(once)(failures) is None  # no new scene: go on picking what is left


class Operator:
    def __init__(self) -> None:
        self.asked: list[int] = []

    def say(self, text: str) -> None:
        pass

    def scene_set(self, round_index: int, seed: int, objects: int) -> int:
        self.asked.append(round_index)
        return objects


def _rest_to_rest(q0: np.ndarray, q1: np.ndarray, duration: float = 1.0) -> JointTrajectory:
    """A cosine move from rest to rest (the arm's stream refuses one that starts or ends at speed)."""
    t = np.linspace(0.0, duration, 30)
    s = 0.5 - 0.5 * np.cos(np.pi * t / duration)
    sd = 0.5 * np.pi / duration * np.sin(np.pi * t / duration)
    return JointTrajectory(t, q0 + np.outer(s, q1 - q0), np.outer(sd, q1 - q0))


@pytest.fixture
def virtual() -> Iterator[tuple[CellHardware, CellConfig]]:
    cfg = load_config(VIRTUAL, ["supervisor.max_recovers=1", "scoring.scorer=antipodal"])
    hw = make_backend(cfg)
    yield hw, cfg
    hw.close()


def test_reset_none_asks_once_and_the_arm_goes_home_first(virtual: tuple[CellHardware, CellConfig]) -> None:
    hw, cfg = virtual
    cfg = cfg.model_copy(update={"scene": cfg.scene.model_copy(update={"reset": "none", "objects": 3})})
    op = Operator()
    scene, _, _ = hardware_parts(hw, cfg, op)
    q = hw.arm.joint_positions()
    away = q + np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.0])
    hw.arm.execute(_rest_to_rest(q, away))
    assert scene.reset(cfg.scene.seed) == 3 and op.asked == [0]
    np.testing.assert_allclose(hw.arm.joint_positions(), cfg.robot.home, atol=2e-3)  # planned home first
    assert scene.reset(cfg.scene.seed + 1) == 0 and op.asked == [0]  # nothing new placed, nobody asked


def test_a_home_move_that_cannot_be_planned_ends_in_fault(virtual: tuple[CellHardware, CellConfig]) -> None:
    """On hardware there is no unchecked fallback: RECOVER gives up, the runner stops the arm and
    flushes the log, and nothing moves."""
    from behaviours import recover
    from cell.logging.base import NullLog
    from cell.supervisor.context import Context
    from cell.supervisor.runner import Runner
    from cell.supervisor.states import Outcome as O
    from cell.supervisor.states import State as S

    hw, cfg = virtual
    _, stages, _ = hardware_parts(hw, cfg, Operator())
    assert stages.unplanned_home is None
    q = hw.arm.joint_positions()
    away = q + np.array([0.0, 0.25, -0.25, 0.0, 0.0, 0.0])
    hw.arm.execute(_rest_to_rest(q, away))
    tcp = hw.arm.tcp_pose()[:3, 3]
    # the last perceived scene has points all around the gripper: no checked path leaves it
    rng = np.random.default_rng(0)
    blob = PointCloud(points=tcp + rng.uniform(-0.12, 0.12, size=(4000, 3)))
    ctl = hw.arm.control.controller  # type: ignore[attr-defined]

    class Flushes(NullLog):
        n = 0

        def flush(self) -> None:
            Flushes.n += 1

    def perceive(ctx: Context) -> O:
        ctx.perception = SimpleNamespace(scene_cloud=blob, cloud=blob)  # type: ignore[assignment]
        return O.PERCEPTION_FAILED

    behaviours = {s: (lambda ctx: O.OK) for s in S if not s.terminal}
    behaviours[S.PERCEIVE], behaviours[S.RECOVER] = perceive, recover.run
    ctx = Context(hw=hw, config=cfg, stages=stages, rng=np.random.default_rng(0), log=Flushes())
    n0 = ctl.state.servo_count
    result = Runner(behaviours).run_round(ctx)
    last = result.transitions[-1]
    assert (last.source, last.outcome, last.target) == ("RECOVER", "give_up", "FAULT")
    assert "no checked path home" in last.reason and "arm stopped" in last.reason and "log flushed" in last.reason
    assert ctl.state.servo_count == n0  # nothing was streamed
    np.testing.assert_allclose(hw.arm.joint_positions(), away, atol=2e-3)
    assert Flushes.n >= 1


@pytest.mark.slow
def test_resume_a_hardware_run(tmp_path: Path) -> None:
    out = tmp_path / "run"
    argv = ["run", "--config", str(VIRTUAL), "--yes", "--scorer", "antipodal", "--objects", "2", "--rounds", "2"]
    # an emergency stop ends a round (a protective stop is unlocked and the round goes on)
    argv += ["--set", 'hardware.drivers="fakes.virtual_faults:emergency_stop"', "--out", str(out)]
    first = CliRunner().invoke(app, argv)
    assert first.exit_code != 0 and "round 0 ended in FAULT" in str(first.exception)
    again = CliRunner().invoke(app, ["run", "--resume", str(out), "--yes"])
    # the folder's own config: the same fault at the same servoJ of the new connection, in round 1
    assert again.exit_code != 0 and "round 1 ended in FAULT" in str(again.exception), again.output
    assert "1 of 2 rounds done" in again.output
    attempts, rounds, _ = load_run(out)
    assert [r["round_index"] for r in rounds] == [0, 1] and len(attempts) == 2
    # the resumed round's recording merged into the one file: both rounds, in order
    assert (out / "run.rrd").is_file() and not (out / "recordings").exists()
    assert [r["round_index"] for r in read_recording(out / "run.rrd").rounds] == [0, 1]
    assert len(json.loads((out / "resumes.jsonl").read_text().splitlines()[0])["rounds_to_run"]) == 1
    assert virtual_faults.CLOSED[-1]["servo_count"] == virtual_faults.FAULT_AT + 1


@pytest.mark.slow
def test_resuming_a_hardware_run_whose_rounds_are_all_done_prints_its_results(tmp_path: Path) -> None:
    """Review: the last round ended in FAULT and the message said ``cell run --resume DIR``; with
    no round left to run the resume wrote a summary.json without metrics and printing the results
    raised KeyError 'rounds' (a traceback). Now it prints the folder's results, as a simulated
    run's resume does, and summary.json keeps them."""
    out = tmp_path / "run"
    argv = ["run", "--config", str(VIRTUAL), "--yes", "--scorer", "antipodal", "--objects", "2", "--rounds", "1"]
    argv += ["--set", 'hardware.drivers="fakes.virtual_faults:emergency_stop"', "--out", str(out)]
    first = CliRunner().invoke(app, argv)
    assert first.exit_code != 0 and "round 0 ended in FAULT" in str(first.exception), first.output
    before = json.loads((out / "summary.json").read_text())
    rrd = (out / "run.rrd").read_bytes()
    again = CliRunner().invoke(app, ["run", "--resume", str(out), "--yes"])
    assert again.exit_code == 0, again.output + repr(again.exception)
    assert "1 of 1 rounds done" in again.output and "antipodal" in again.output
    after = json.loads((out / "summary.json").read_text())
    assert after["rounds"] == before["rounds"] == 1 and after["gsr"] == before["gsr"]
    assert after["attempts"] == before["attempts"] and load_run(out)[1][0]["end_state"] == "FAULT"
    assert (out / "run.rrd").read_bytes() == rrd  # the recording of the run is kept as it was


@pytest.mark.slow
def test_resume_a_hardware_run_interrupted_in_its_first_round(tmp_path: Path) -> None:
    """Before: with no round finished the resume opened the folder as a new run and was refused
    ("already holds a run"), after it had dropped the interrupted round's rows."""
    out = tmp_path / "run"
    argv = ["run", "--config", str(VIRTUAL), "--yes", "--scorer", "antipodal", "--objects", "1", "--rounds", "1"]
    argv += ["--set", 'hardware.drivers="fakes.virtual_faults:interrupted_once"', "--out", str(out)]
    virtual_faults.INTERRUPTS.clear()
    first = CliRunner().invoke(app, argv)
    assert virtual_faults.INTERRUPTS == [virtual_faults.FAULT_AT] and first.exit_code != 0
    assert not load_run(out)[1]  # no round finished
    again = CliRunner().invoke(app, ["run", "--resume", str(out), "--yes"])
    assert again.exit_code == 0, again.output + repr(again.exception)
    assert "0 of 1 rounds done" in again.output
    _, rounds, _ = load_run(out)
    assert [r["round_index"] for r in rounds] == [0]


@pytest.mark.slow
def test_a_no_rerun_run_cut_in_its_first_round_resumes_without_a_recording(tmp_path: Path) -> None:
    """Review 32a: --no-rerun was not kept in the run folder, and a resume with no round done took
    the missing run.rrd for a recording yet to start: it recorded (9.8 MB, 1.7x slower)."""
    out = tmp_path / "run"
    argv = ["run", "--config", str(VIRTUAL), "--yes", "--scorer", "antipodal", "--objects", "1", "--rounds", "1"]
    argv += ["--set", 'hardware.drivers="fakes.virtual_faults:interrupted_once"', "--out", str(out), "--no-rerun"]
    virtual_faults.INTERRUPTS.clear()
    assert CliRunner().invoke(app, argv).exit_code != 0 and virtual_faults.INTERRUPTS  # cut in round 0
    again = CliRunner().invoke(app, ["run", "--resume", str(out), "--yes"])
    assert again.exit_code == 0, again.output + repr(again.exception)
    assert [r["round_index"] for r in load_run(out)[1]] == [0]
    assert not (out / "run.rrd").exists() and not (out / "recordings").exists()
    assert load_config(out / "config.toml").supervisor.rerun.enabled is False  # where it is kept


@pytest.mark.slow
def test_a_resume_refused_at_its_start_logs_no_resume(tmp_path: Path) -> None:
    """Review 32a: a resume that failed to start (its extrinsics file missing) still appended a
    resumes.jsonl row, and the one that then ran read as a second resume."""
    from robots.realsense.frames import camera_pose

    run, calib = tmp_path / "run", tmp_path / "calib.json"
    run.mkdir()
    # examples/virtual_cell.toml ends in [hardware.realsense]
    text = VIRTUAL.read_text() + f'\nextrinsics_file = "{calib}"\n[scene]\nobjects = 1\n'
    (run / "config.toml").write_text(text + '[scoring]\nscorer = "antipodal"\n')
    refused = CliRunner().invoke(app, ["run", "--resume", str(run), "--yes"])
    assert refused.exit_code != 0 and "does not exist" in str(refused.exception), refused.output
    assert not (run / "resumes.jsonl").exists()
    _calibration(calib, camera_pose(load_config(VIRTUAL).hardware.realsense))
    again = CliRunner().invoke(app, ["run", "--resume", str(run), "--yes"])
    assert again.exit_code == 0, again.output + repr(again.exception)
    assert len((run / "resumes.jsonl").read_text().splitlines()) == 1


def _calibration(path: Path, T: np.ndarray) -> str:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"T_world_camera": T.tolist()}))
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.mark.slow
def test_a_resume_reads_the_calibration_the_run_started_with(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Review 32a, finding 2: the run folder kept ``extrinsics_file = "calib/T_world_camera.json"``,
    so a resume started in another directory read the calibration there (another cell's, 5 cm off:
    every grasp missed, every start check passed). Now the path is the config file's folder's, the
    run folder keeps it absolute with the file's SHA-256, and a file changed since is refused."""
    from robots.realsense.frames import camera_pose

    lab, other, out = tmp_path / "lab", tmp_path / "other", tmp_path / "run"
    true_pose = camera_pose(load_config(VIRTUAL).hardware.realsense)
    off = true_pose.copy()
    off[:2, 3] += (0.04, 0.03)
    lab_sha = _calibration(lab / "calib" / "T_world_camera.json", true_pose)
    other_sha = _calibration(other / "calib" / "T_world_camera.json", off)
    # examples/virtual_cell.toml ends in [hardware.realsense]
    (lab / "cell.toml").write_text(VIRTUAL.read_text() + '\nextrinsics_file = "calib/T_world_camera.json"\n')
    monkeypatch.chdir(lab)
    argv = ["run", "--config", "cell.toml", "--yes", "--scorer", "antipodal", "--objects", "1", "--rounds", "1"]
    argv += ["--set", 'hardware.drivers="fakes.virtual_faults:interrupted_once"', "--out", str(out)]
    virtual_faults.INTERRUPTS.clear()
    assert CliRunner().invoke(app, argv).exit_code != 0 and virtual_faults.INTERRUPTS  # cut in round 0
    lab_file = str(lab / "calib" / "T_world_camera.json")
    assert load_config(out / "config.toml").hardware.realsense.extrinsics_file == lab_file
    record = json.loads((out / "camera.json").read_text())
    assert record["extrinsics_file"] == lab_file and record["sha256"] == lab_sha
    np.testing.assert_allclose(record["T_world_camera"], true_pose)
    # recalibrated since (the camera bumped): refused, naming both files and digests; nothing dropped
    kept = (out / "attempts.jsonl").read_bytes()
    _calibration(lab / "calib" / "T_world_camera.json", off)
    refused = CliRunner().invoke(app, ["run", "--resume", str(out), "--yes"])
    assert isinstance(refused.exception, UserError), refused.output  # exit code 2, one line
    said = str(refused.exception)
    assert lab_sha in said and other_sha in said and "start a new run" in said, said
    assert (out / "attempts.jsonl").read_bytes() == kept
    # the file put back, a resume from another directory (with its own calib/) reads the lab's
    _calibration(lab / "calib" / "T_world_camera.json", true_pose)
    monkeypatch.chdir(other)
    again = CliRunner().invoke(app, ["run", "--resume", str(out), "--yes"])
    assert again.exit_code == 0, again.output + repr(again.exception)
    assert "0 of 1 rounds done" in again.output
    assert [r["round_index"] for r in load_run(out)[1]] == [0]
    assert json.loads((out / "camera.json").read_text()) == record


def test_a_device_fault_before_the_round_stops_the_arm_and_keeps_the_run(
    virtual: tuple[CellHardware, CellConfig], tmp_path: Path
) -> None:
    """The move home and the gripper's open before each round run outside the machine. Before, a
    fault there (a gripper that no longer answers) left an empty run folder and one line on stderr:
    no stop, no round row, no summary. Now it is the round's FAULT row, the arm stopped, the log
    flushed, the run stopped with a summary."""
    from cell.experiment.episode import run_rounds, same_parts
    from cell.experiment.runfolder import RunFolder
    from robots.errors import DeviceTimeoutError

    hw, cfg = virtual
    scene, stages, stop = hardware_parts(hw, cfg, Operator())
    stops: list[bool] = []
    real_stop = hw.arm.stop

    def silent(*args: object, **kw: object) -> object:
        raise DeviceTimeoutError("Robotiq gripper at 127.0.0.1:63352 did not reply to 'GET POS' within 1.0 s")

    def stop_seen() -> None:
        stops.append(True)
        real_stop()

    hw.gripper.open = silent  # type: ignore[method-assign]
    hw.arm.stop = stop_seen  # type: ignore[method-assign]
    folder = RunFolder(tmp_path / "run", cfg)
    try:
        summary = run_rounds(cfg, same_parts(hw, stages, scene), folder=folder, rounds=2, stop_after=stop)
    finally:
        folder.close()
    attempts, rounds, _ = load_run(tmp_path / "run")
    assert [r["end_state"] for r in rounds] == ["FAULT"] and not attempts  # the run stopped after it
    why = rounds[0]["end_reason"]
    assert "before the round: DeviceTimeoutError" in why and "arm stopped" in why and "log flushed" in why
    assert stops and "round 0 ended in FAULT" in summary["stopped"]
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["stopped"] == summary["stopped"]


@pytest.mark.slow
def test_an_object_held_when_the_recovery_begins_is_carried_to_the_bin(tmp_path: Path) -> None:
    """A review's case: a protective stop in the transit to the bin (the object 15 cm up), unlocked;
    RECOVER opened the jaws where the arm stood and the object fell. Now it is carried to the bin
    (or put back where it was taken) before the jaws open."""
    out = tmp_path / "run"
    argv = ["run", "--config", str(VIRTUAL), "--yes", "--scorer", "antipodal", "--objects", "1", "--rounds", "1"]
    argv += ["--set", 'hardware.drivers="fakes.virtual_faults:protective_stop_while_carrying"', "--out", str(out)]
    virtual_faults.CLOSED.clear()
    run = CliRunner().invoke(app, argv)
    assert run.exit_code == 0, run.output + repr(run.exception)
    trans = [json.loads(t) for t in (out / "transitions.jsonl").read_text().splitlines()]
    path = [(t["source"], t["outcome"], t["target"]) for t in trans]
    assert ("DROP", "protective_stop", "UNLOCK") in path and ("UNLOCK", "ok", "RECOVER") in path, path
    recover = next(t for t in trans if t["source"] == "RECOVER")
    assert recover["outcome"] == "ok" and "carried to the bin" in recover["reason"], recover["reason"]
    assert virtual_faults.CLOSED[-1]["in_bin"], virtual_faults.CLOSED[-1]  # delivered, not dropped
    # and counted as removed: the robot let go of it over the bin (before, only a DROP that ended
    # ok was, and the run read DR 0% with the object in the bin)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["objects_removed"] == 1 and summary["dr"] == 1.0, summary


@pytest.mark.parametrize(
    ("change", "said"),
    [
        ({"model": "ur5e"}, r"the planner puts the TCP \d+\.\d mm"),  # a review: 44-78 mm on a UR5e
        ({"tcp_offset": 0.1503}, r"the planner puts the TCP 20\.0 mm"),
    ],
)
def test_a_planner_model_that_is_not_the_arms_is_refused_before_motion(change: dict, said: str) -> None:
    """Before: the planner always planned a UR5 with a 0.1303 m TCP, whatever the arm was (the
    virtual cell refuses another model itself: the driver's settings are changed under it here)."""
    from cell.experiment.hardware.checks import check_cell

    cfg = load_config(VIRTUAL)
    hw = make_backend(cfg)
    try:
        check_cell(hw, cfg)  # the virtual cell's own model: the planner's
        hw.arm.cfg = hw.arm.cfg.model_copy(update=change)  # type: ignore[attr-defined]
        with pytest.raises(
            UserError, match=f"the planner's model and limits are not this cell's:\\n  at the joints read now {said}"
        ):
            check_cell(hw, cfg)
    finally:
        hw.close()


def test_a_gripper_the_hand_model_does_not_fit_is_refused_before_motion() -> None:
    """Before: a 40 mm gripper was planned as the 86 mm 2F-85, its openings clipped silently."""
    import dataclasses

    from cell.experiment.hardware.checks import check_cell

    cfg = load_config(VIRTUAL)
    hw = make_backend(cfg)
    try:
        hw.gripper.specs = dataclasses.replace(hw.gripper.specs, max_width=0.04)
        with pytest.raises(UserError, match=r"the gripper opens 40.0 mm; the planner's hand .* opens 86.0 mm"):
            check_cell(hw, cfg)
    finally:
        hw.close()


def test_a_config_missing_the_cells_geometry_is_refused_before_anything_connects(tmp_path: Path) -> None:
    """Before: the devices connected and the Robotiq activated (its fingers travel the stroke), then
    the config check refused the run."""
    text = "\n".join(
        line for line in VIRTUAL.read_text().splitlines() if not line.startswith(("home =", "confirmed_defaults"))
    )
    cfg_file = tmp_path / "unset.toml"
    cfg_file.write_text(text)
    made = len(virtual_faults.CLOSED)
    argv = ["run", "--config", str(cfg_file), "--yes", "--scorer", "antipodal", "--objects", "1", "--rounds", "1"]
    argv += ["--set", 'hardware.drivers="fakes.virtual_faults:recorded"', "--out", str(tmp_path / "run")]
    run = CliRunner().invoke(app, argv)
    assert run.exit_code != 0 and "robot.home = (0.525" in str(run.exception), run.output
    assert "is the simulated cell's default" in str(run.exception)
    assert len(virtual_faults.CLOSED) == made  # no cell was made (one made is closed, and recorded)


def test_arm_specs_faster_than_the_config_allows_are_refused_before_motion() -> None:
    """Before: robot.velocity_scale and hardware.ur.speed_scaling reached the UR driver only; a
    lab's own arm moved at full speed with both at 10%."""
    import dataclasses

    from cell.experiment.hardware.checks import check_cell

    timeouts = ["supervisor.timeouts.grasp=400", "supervisor.timeouts.drop=300", "supervisor.timeouts.recover=300"]
    cfg = load_config(VIRTUAL, ["hardware.ur.speed_scaling=0.1", *timeouts])
    hw = make_backend(cfg)
    try:
        check_cell(hw, cfg)  # the UR driver scales its own specs
        specs = hw.arm.specs
        hw.arm.specs = dataclasses.replace(specs, velocity_limits=np.asarray(specs.velocity_limits) * 10)
        with pytest.raises(
            UserError, match=r"allow a joint velocity of .* on joint 0, above the .*speed_scaling = 0.1"
        ):
            check_cell(hw, cfg)
    finally:
        hw.close()


def test_a_camera_pose_that_puts_the_table_elsewhere_is_refused_before_the_first_round() -> None:
    """A rigid but wrong camera pose (6 cm too high: a calibration of another mounting) passed every
    check and put every grasp 6 cm off. One frame at the start: the table must be where [world] is."""
    ok = load_config(VIRTUAL, ["scoring.scorer=antipodal"])
    hw = make_backend(ok)
    try:
        hardware_parts(hw, ok, Operator())  # the virtual cell's own pose: the table where [world] has it
    finally:
        hw.close()
    off = load_config(VIRTUAL, ["scoring.scorer=antipodal", "hardware.realsense.position=[0.95, 0.0, 0.81]"])
    hw = make_backend(off)
    try:
        with pytest.raises(UserError, match=r"sees the table at z = 0\.0[5-7]\d m.*world\.table_top_z = 0\.0 m"):
            hardware_parts(hw, off, Operator())
    finally:
        hw.close()
