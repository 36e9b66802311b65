"""Hardware runs (``cell run --backend ur_robotiq``) through the real backend's own drivers, on the
virtual cell (robots/virtual: ur-rtde's interfaces, the URCap socket and the RealSense pipeline
over a simulated UR5 + 2F-85 + camera), selected by configuration only.

- a 3-object pile is cleared into the bin: the run's own account (VERIFY labels, releases over the
  bin) is compared with where the objects physically ended (the virtual world, read as it closes);
  the run folder, ``cell report`` and ``cell replay --summary`` work as in simulation;
- an emergency stop, a lost connection and a stalled control loop each stop the run at once (FAULT,
  arm stopped, log flushed, nothing more streamed, the next round not run) and everything written
  so far is kept and readable;
- a protective stop is waited out, unlocked through the (virtual) dashboard and the run goes on.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from fakes import virtual_faults
from typer.testing import CliRunner

from cell.cli import app
from cell.experiment.runfolder import load_run
from cell.replay.rrd import read_recording

REPO = Path(__file__).resolve().parents[1]
VIRTUAL = REPO / "examples" / "virtual_cell.toml"


def _run(out: Path, drivers: str, *args: str) -> tuple[int, str]:
    argv = ["run", "--config", str(VIRTUAL), "--backend", "ur_robotiq", "--yes", "--scorer", "antipodal"]
    argv += ["--set", f'hardware.drivers="{drivers}"', "--out", str(out), *args]
    res = CliRunner().invoke(app, argv)
    return res.exit_code, f"{res.output}\n{res.exception!r}"


@pytest.mark.slow
def test_virtual_cell_clears_a_pile_through_the_real_backend(tmp_path: Path) -> None:
    out = tmp_path / "run"
    n = len(virtual_faults.CLOSED)
    code, text = _run(out, "fakes.virtual_faults:recorded", "--objects", "3", "--rounds", "1", "--seed", "1")
    assert code == 0, text
    where = virtual_faults.CLOSED[n]
    attempts, rounds, _ = load_run(out)
    summary = json.loads((out / "summary.json").read_text())
    row = rounds[0]
    # nothing pretends there is a ground truth: VERIFY labels every attempt, and the folder says so
    assert summary["label_source"] == "verify" and all(a["ground_truth_success"] is None for a in attempts)
    assert row["objects_placed"] == 3 and row["attempts"] == len(attempts) >= 3
    # the pile is cleared into the bin, and the run's account of it is what physically happened
    assert sorted(where["in_bin"]) and not where["elsewhere"], where
    assert len(where["in_bin"]) == 3 == row["objects_removed"]
    assert row["end_reason"].startswith("area_clear"), row
    released = [a for a in attempts if a["extra"].get("released_over_bin")]
    assert len(released) == 3 and all(a["verify_success"] for a in released)
    # the same run folder, recording and tools as in simulation
    assert "verify" in CliRunner().invoke(app, ["report", str(out)]).output
    rrd = read_recording(out / "run.rrd")
    assert len(rrd.attempts) == len(attempts)
    replay = CliRunner().invoke(app, ["replay", str(out), "--summary"])
    assert replay.exit_code == 0 and "3/3 removed" in replay.output, replay.output


FAULTS = {
    "emergency_stop": ("SafetyStopError", "EMERGENCY_STOP"),
    "lost_connection": ("NotConnectedError", "connection lost"),
    "stalled_loop": ("WatchdogStopError", "stalled"),
}


@pytest.mark.slow
@pytest.mark.parametrize("fault", sorted(FAULTS))
def test_a_fault_stops_the_run_and_keeps_what_was_written(tmp_path: Path, fault: str) -> None:
    out = tmp_path / "run"
    n = len(virtual_faults.CLOSED)
    # the stall (0.6 s) must outlast the client watchdog; the other faults keep the config's slack
    watchdog = ("--set", "hardware.ur.watchdog_timeout_s=0.2") if fault == "stalled_loop" else ()
    code, text = _run(out, f"fakes.virtual_faults:{fault}", "--objects", "2", "--rounds", "2", "--seed", "3", *watchdog)
    kind, words = FAULTS[fault]
    assert code != 0 and "the run stopped: round 0 ended in FAULT" in text, text
    assert f"cell run --resume {out}" in text
    where = virtual_faults.CLOSED[n]
    # nothing more was streamed after the fault (the fault's own servoJ is the last)
    assert where["servo_count"] == virtual_faults.FAULT_AT + 1, where
    attempts, rounds, _ = load_run(out)
    assert [r["end_state"] for r in rounds] == ["FAULT"]  # round 1 never started
    assert len(attempts) == 1 and attempts[0]["verify_success"] is False
    last = attempts[0]["transitions"][-1]
    assert (last["source"], last["target"]) == ("GRASP", "FAULT")
    assert kind in last["reason"] and words in last["reason"], last["reason"]
    assert "log flushed" in last["reason"]
    assert ("arm stopped" if fault != "lost_connection" else "arm.stop() failed") in last["reason"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["attempts"] == 1 and summary["stopped"].startswith("round 0 ended in FAULT")
    assert len(read_recording(out / "run.rrd").attempts) == 1  # the recording was closed cleanly


@pytest.mark.slow
def test_a_motion_outside_the_workspace_box_is_a_candidate_passed_over(tmp_path: Path) -> None:
    """The planning scene does not model a UR's workspace box: a grasp whose TCP went below the
    box's floor was refused by the driver mid-attempt (FAULT, the run stopped on its second
    attempt with z_min = 0.05 m). PLAN asks the arm first and takes the next candidate."""
    out = tmp_path / "run"
    code, text = _run(
        out,
        "fakes.virtual_faults:recorded",
        *("--objects", "3", "--rounds", "1", "--seed", "0", "--max-attempts", "4"),
        *("--set", "hardware.ur.workspace_min=[-0.85, -0.85, 0.05]"),
    )
    assert code == 0, text
    attempts, rounds, _ = load_run(out)
    assert rounds[0]["end_state"] != "FAULT", rounds[0]
    refused = [r for a in attempts for r in a["extra"].get("plan_rejections", []) if "arm_refuses" in str(r)]
    assert refused and all("leaves the workspace box" in str(r) for r in refused), refused


def test_start_checks_name_the_fields(tmp_path: Path) -> None:
    """The simulated cell's defaults are not a real cell's: refused before anything moves (before
    anything connects: no cell was made)."""
    made = len(virtual_faults.CLOSED)
    code, text = _run(
        tmp_path / "run",
        "fakes.virtual_faults:recorded",
        *("--set", "hardware.ur.speed_scaling=0.1", "--set", "hardware.ur.workspace_max=[0.85, 0.85, 0.3]"),
        *("--set", "hardware.ur.upper_limits=[6.28, 6.28, 3.14, 6.28, 6.28, -0.5]"),
    )
    assert code != 0
    assert "robot.home[5] = 0.0000 rad is outside hardware.ur limits [-6.28" in text
    assert "robot.home: the TCP at" in text and "leaves the workspace box hardware.ur.workspace_min/max" in text
    assert "supervisor.timeouts.grasp = 40 s is too short at 10% speed" in text
    assert not (tmp_path / "run" / "attempts.jsonl").exists()  # no run folder for a refused start
    assert len(virtual_faults.CLOSED) == made  # nothing connected, nothing moved


def test_required_fields_and_drivers_are_checked() -> None:
    from cell.config import load_config
    from cell.experiment.hardware.checks import missing_fields

    required = [
        "robot.home",
        "world.bin_center",
        "hardware.ur.workspace_min",
        "hardware.ur.workspace_max",
        "hardware.ur.speed_scaling",
    ]
    missing = missing_fields(load_config(None, ["backend=ur_robotiq"]))
    assert [m.split(" ")[0] for m in missing] == required
    assert missing_fields(load_config(VIRTUAL)) == []
    # a full dump (`cell config > my_cell.toml`, a run folder's config.toml) sets every field: the
    # simulated cell's values are still refused (they passed, full speed included, as "set")
    dump = load_config(None, ["backend=ur_robotiq"])
    full = dump.model_validate(dump.model_dump())
    assert "home" in full.robot.model_fields_set
    assert [m.split(" ")[0] for m in missing_fields(full)] == required
    assert missing_fields(load_config(None, ["backend=ur_robotiq", 'hardware.confirmed_defaults=["robot.homes"]']))[
        0
    ].startswith("hardware.confirmed_defaults: 'robot.homes' is not one of")
    from robots.errors import SetupError
    from robots.hardware_backend import make_backend

    with pytest.raises(SetupError, match=r"hardware.drivers = 'nope.nothing:drivers': cannot load it"):
        make_backend(load_config(VIRTUAL, ['hardware.drivers="nope.nothing:drivers"']))
    with pytest.raises(SetupError, match=r"hardware.ur.model = 'ur5e': the virtual cell simulates robot.model = 'ur5'"):
        make_backend(load_config(VIRTUAL, ['hardware.ur.model="ur5e"']))


@pytest.mark.slow
def test_a_protective_stop_is_unlocked_and_the_run_goes_on(tmp_path: Path) -> None:
    out = tmp_path / "run"
    n = len(virtual_faults.CLOSED)
    code, text = _run(out, "fakes.virtual_faults:protective_stop", "--objects", "2", "--rounds", "1", "--seed", "3")
    assert code == 0, text
    where = virtual_faults.CLOSED[n]
    assert "protective stop unlocked" in where["events"], where["events"]
    attempts, rounds, _ = load_run(out)
    path = [(t["source"], t["outcome"], t["target"]) for t in attempts[0]["transitions"]]
    assert ("GRASP", "protective_stop", "UNLOCK") in path and ("UNLOCK", "ok", "RECOVER") in path, path
    assert rounds[0]["end_state"] == "DONE" and len(attempts) >= 2  # went on after the stop
    summary = json.loads((out / "summary.json").read_text())
    assert summary["recovered"]["protective_stop"] == 1


def test_ur_joint_speeds_above_the_planners_model_are_refused_before_connecting_naming_the_field() -> None:
    """A UR5 datasheet's 6.28 rad/s on the wrist: refused after connecting with "a backend must
    scale its specs", naming neither the field nor the model's 3.2 rad/s."""
    from cell.config import load_config
    from cell.errors import UserError
    from cell.experiment.hardware.checks import check_config
    from cell.planning.kinematics import kinematics_from_config

    cfg = load_config(VIRTUAL, ["hardware.ur.velocity_limits=[3.14,3.14,3.14,6.28,3.14,3.14]"])
    with pytest.raises(
        UserError, match=r"hardware.ur.velocity_limits\[3\] = 6.28 rad/s is above the planner model's 3.20"
    ):
        check_config(cfg, kinematics_from_config(cfg))
    ok = load_config(VIRTUAL)
    check_config(ok, kinematics_from_config(ok))
