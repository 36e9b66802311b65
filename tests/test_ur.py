"""UR backend against fakes of ur-rtde's interface objects (no robot here)."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
from fakes.rtde import FakeController, fake_rtde_factory

from robots.errors import (
    DeviceTimeoutError,
    HardwareError,
    InvalidTrajectoryError,
    NotConnectedError,
    SafetyStopError,
    WatchdogStopError,
)
from robots.settings.devices import RobotConfig
from robots.settings.hardware import URConfig
from robots.types import JointTrajectory, SafetyState
from robots.ur import URArm
from robots.ur.kinematics import tcp_poses
from robots.ur.streaming import resample

HOME = np.array([0.0, -1.7, 1.7, -1.57, -1.57, 0.0])


def toppra_trajectory(
    waypoints: np.ndarray, vlim: np.ndarray, alim: np.ndarray, rate: float = 100.0
) -> JointTrajectory:
    """A TOPP-RA time-parameterisation sampled at a planner rate (not the servo rate)."""
    import toppra as ta
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    ta.setup_logging("WARNING")
    path = ta.SplineInterpolator(np.linspace(0, 1, len(waypoints)), waypoints)
    limits = [
        constraint.JointVelocityConstraint(np.c_[-vlim, vlim]),
        constraint.JointAccelerationConstraint(np.c_[-alim, alim]),
    ]
    inst = algo.TOPPRA(
        limits,
        path,
        parametrizer="ParametrizeConstAccel",
    )
    jt = inst.compute_trajectory()
    ts = np.append(np.arange(0.0, jt.duration, 1.0 / rate), jt.duration)
    ts = ts[np.r_[np.diff(ts) > 1e-9, True]]
    return JointTrajectory(times=ts, positions=jt(ts), velocities=jt(ts, 1), accelerations=jt(ts, 2))


def line_trajectory(q0: np.ndarray, q1: np.ndarray, duration: float, n: int = 50) -> JointTrajectory:
    """Smooth (cosine) joint-space motion from q0 to q1."""
    t = np.linspace(0.0, duration, n)
    s = 0.5 - 0.5 * np.cos(np.pi * t / duration)
    sd = 0.5 * np.pi / duration * np.sin(np.pi * t / duration)
    q = q0 + s[:, None] * (q1 - q0)
    qd = sd[:, None] * (q1 - q0)
    return JointTrajectory(times=t, positions=q, velocities=qd)


@pytest.fixture
def robot() -> FakeController:
    return FakeController(q=HOME.copy())


# the short cosine moves below peak at 12-25 rad/s^2: planned at a UR's joint maximum (40), not the
# cell's default 5, so that the stream's acceleration check passes them and they stay short
QUICK_ARM = RobotConfig(acceleration_limits=(40.0,) * 6)


@pytest.fixture
def arm(robot: FakeController) -> Iterator[URArm]:
    a = URArm(URConfig(host="ur-fake", control_rate_hz=500.0), QUICK_ARM, rtde_factory=fake_rtde_factory(robot))
    yield a
    a.disconnect()


def test_connect_sets_the_controller_watchdog(arm: URArm, robot: FakeController) -> None:
    assert [c.args for c in robot.named("setWatchdog")] == [(10.0,)]
    np.testing.assert_allclose(arm.joint_positions(), HOME)
    assert arm.safety_state() is SafetyState.NORMAL


def test_toppra_trajectory_is_streamed_at_the_control_rate_within_limits(arm: URArm, robot: FakeController) -> None:
    goal = HOME + np.array([0.4, 0.2, -0.3, 0.2, 0.3, 0.5])
    traj = toppra_trajectory(
        np.array([HOME, HOME + 0.5 * (goal - HOME) + 0.05, goal]),
        arm.specs.velocity_limits * 0.9,
        arm.specs.acceleration_limits * 0.9,
    )
    result = arm.execute(traj)
    servo = robot.named("servoJ")
    dt = 1.0 / 500.0
    # one target per 2 ms period over the whole trajectory, each servoJ told to control for dt
    assert len(servo) == int(np.ceil(traj.duration / dt - 1e-9)) + 1
    assert {c.args[3] for c in servo} == {dt}
    assert {(c.args[4], c.args[5]) for c in servo} == {(0.1, 300.0)}
    q = np.array([c.args[0] for c in servo])
    # the targets are the trajectory itself at k * dt (Hermite between the 100 Hz planner samples)
    k = np.arange(0, len(q), 50)
    idx = np.searchsorted(traj.times, k * dt)
    on_sample = np.isclose(traj.times[np.minimum(idx, len(traj) - 1)], k * dt)
    np.testing.assert_allclose(q[k[on_sample]], traj.positions[idx[on_sample]], atol=1e-9)
    np.testing.assert_allclose(q[-1], goal, atol=1e-6)
    # and within limits: positions and the velocity between consecutive targets
    assert np.all(q >= arm.specs.lower_limits) and np.all(q <= arm.specs.upper_limits)
    vel = np.abs(np.diff(q, axis=0)) / dt
    assert np.all(vel <= arm.specs.velocity_limits * 1.001)
    # streamed in real time: the loop waited out each period (a lower bound, not a timing test)
    assert servo[-1].t - servo[0].t >= (len(servo) - 1) * dt * 0.999
    # ends with servoStop, after the last target, and reports the final position
    names = [c.name for c in robot.commands]
    assert names[-1] == "servoStop" and len(robot.named("servoStop")) == 1
    assert result.completed and result.max_tracking_error < 0.05
    np.testing.assert_allclose(result.final_positions, goal, atol=1e-6)
    assert robot.kicks >= len(servo)  # the controller watchdog was kicked every period


def test_resampling_hits_the_end_exactly() -> None:
    traj = line_trajectory(HOME, HOME + 0.1, 0.2031)
    s = resample(traj, 125.0)
    assert len(s) == int(np.ceil(0.2031 * 125)) + 1
    np.testing.assert_allclose(s.positions[0], HOME)
    np.testing.assert_allclose(s.positions[-1], HOME + 0.1)


def test_protective_stop_during_trajectory_raises_safety_stop(arm: URArm, robot: FakeController) -> None:
    robot.protective_stop_at = 40
    traj = line_trajectory(HOME, HOME + np.array([0.3, 0, 0, 0, 0, 0.3]), 0.4)
    with pytest.raises(SafetyStopError, match=r"PROTECTIVE_STOP during the trajectory \(servo target 40") as err:
        arm.execute(traj)
    assert err.value.kind == "protective"
    assert len(robot.named("servoJ")) == 41  # nothing sent after the stop
    assert arm.safety_state() is SafetyState.PROTECTIVE_STOP
    # the next trajectory is refused before it starts
    n = len(robot.commands)
    with pytest.raises(SafetyStopError, match="before motion"):
        arm.execute(line_trajectory(arm.joint_positions(), HOME, 0.4))
    assert len(robot.motion_commands()) == 41 and len(robot.commands) == n


def test_emergency_stop_is_its_own_kind(arm: URArm, robot: FakeController) -> None:
    robot.emergency_stop_at = 5
    with pytest.raises(SafetyStopError, match="ROBOT_EMERGENCY_STOP") as err:
        arm.execute(line_trajectory(HOME, HOME + 0.1, 0.2))
    assert err.value.kind == "emergency"
    assert arm.safety_state() is SafetyState.EMERGENCY_STOP


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (np.array([0, 0, 4.0, 0, 0, 0]), "position limit"),  # elbow past pi
        (np.array([2.0, 0, 0, 0, 0, 0]), "velocity limit violated"),  # too fast for 0.3 s
    ],
)
def test_limit_violation_is_refused_before_anything_is_sent(
    arm: URArm, robot: FakeController, change: np.ndarray, match: str
) -> None:
    before = len(robot.commands)
    traj = line_trajectory(HOME, HOME + change, 0.3)
    with pytest.raises(InvalidTrajectoryError, match=match):
        arm.execute(traj)
    assert len(robot.commands) == before and robot.servo_count == 0


def test_positions_inconsistent_with_velocities_are_caught_on_the_stream(arm: URArm, robot: FakeController) -> None:
    # every declared velocity is 0 (within limits), yet the positions move 1 rad in 0.4 s: the
    # planner's samples pass, the servo targets between them would not
    traj = line_trajectory(HOME, HOME + np.array([1.0, 0, 0, 0, 0, 0]), 0.4, n=5)
    traj.velocities[:] = 0.0
    with pytest.raises(InvalidTrajectoryError, match=r"servo targets \d+->\d+ .* would move at"):
        arm.execute(traj)
    assert robot.servo_count == 0


def test_planner_velocity_sample_over_limit_is_refused(arm: URArm, robot: FakeController) -> None:
    traj = line_trajectory(HOME, HOME + np.array([0.5, 0, 0, 0, 0, 0]), 1.0)
    traj.velocities[10, 0] = 10.0  # a bad sample in what the planner handed over
    with pytest.raises(InvalidTrajectoryError, match="velocity limit violated at sample 10"):
        arm.execute(traj)
    assert robot.servo_count == 0


def test_workspace_box_is_checked_on_every_target(robot: FakeController) -> None:
    cfg = URConfig(host="ur-fake", workspace_min=(-0.85, -0.85, 0.30))
    arm = URArm(cfg, RobotConfig(), rtde_factory=fake_rtde_factory(robot))
    try:
        goal = HOME + np.array([0.0, 0.25, 0.0, 0.0, 0.0, 0.0])  # shoulder down: TCP drops
        assert tcp_poses(goal, "ur5e")[2, 3] < 0.30 < tcp_poses(HOME, "ur5e")[2, 3]
        with pytest.raises(InvalidTrajectoryError, match=r"TCP at .* leaves the workspace box"):
            arm.execute(line_trajectory(HOME, goal, 1.0))
        assert robot.servo_count == 0 and not robot.motion_commands()
    finally:
        arm.disconnect()


def test_trajectory_for_other_joints_is_refused(arm: URArm, robot: FakeController) -> None:
    traj = line_trajectory(HOME, HOME + 0.1, 0.5)
    traj.joint_names = ("a", "b", "c", "d", "e", "f")
    with pytest.raises(InvalidTrajectoryError, match="do not match"):
        arm.execute(traj)
    assert robot.servo_count == 0


def test_trajectory_not_starting_at_the_arm_is_refused(arm: URArm, robot: FakeController) -> None:
    with pytest.raises(InvalidTrajectoryError, match="starts .* away from the current position"):
        arm.execute(line_trajectory(HOME + 0.1, HOME, 0.5))
    assert robot.servo_count == 0


def test_stalled_loop_is_stopped_by_the_watchdog(arm: URArm, robot: FakeController) -> None:
    robot.stall_at = (20, 0.25)  # the 21st servoJ blocks 250 ms: the client stalls
    # a safety stop (the round ends in FAULT), not a timeout the supervisor would retry
    with pytest.raises(WatchdogStopError, match="stalled .* the watchdog stopped the arm"):
        arm.execute(line_trajectory(HOME, HOME + 0.2, 0.5))
    servo = robot.named("servoJ")
    stops = [c for c in robot.named("servoStop") if c.thread == "ur-watchdog"]
    assert stops, "the watchdog thread did not stop the arm"
    names = [c.name for c in robot.commands]
    # the watchdog's stop went out while the stalled call was still blocked: between its start and
    # its return (an order of events, not a time bound)
    stalled = [i for i, c in enumerate(robot.commands) if c.name == "servoJ"][20]
    returned = names.index("servoJ returned from the stall")
    assert stalled < robot.commands.index(stops[0]) < returned
    assert servo[20].t <= stops[0].t
    assert len(servo) == 21  # nothing more was streamed after the stall
    # the controller-side watchdog (10 Hz) also fired while no kicks arrived
    assert any(e == "controller watchdog stop" for _, e in robot.events)


def test_stop_from_another_thread_ends_the_stream(arm: URArm, robot: FakeController) -> None:
    import threading

    out: dict[str, object] = {}
    t = threading.Thread(target=lambda: out.setdefault("res", arm.execute(line_trajectory(HOME, HOME + 0.3, 1.0))))
    t.start()
    while robot.servo_count < 50 and t.is_alive():  # bounded by the 1 s trajectory
        threading.Event().wait(0.005)
    arm.stop()
    t.join(timeout=5.0)
    res = out["res"]
    assert not res.completed and res.stop_reason == "stopped by stop()"  # type: ignore[attr-defined]
    n = robot.servo_count
    assert 50 <= n < 501  # ended early
    stop_t = robot.named("servoStop")[0].t
    assert all(c.t <= stop_t for c in robot.named("servoJ"))  # nothing streamed after the stop


def test_dropped_link_reconnects_before_the_next_trajectory(arm: URArm, robot: FakeController) -> None:
    robot.connected = False
    with pytest.raises(NotConnectedError, match="ur-fake"):
        arm.joint_positions()
    arm.execute(line_trajectory(HOME, HOME + 0.05, 0.1))  # reconnects first
    assert robot.named("reconnect") and robot.servo_count > 0


def test_unreachable_controller_is_a_clear_error() -> None:
    robot = FakeController(reachable=False)
    with pytest.raises(NotConnectedError, match="ur-fake.*after 2 attempts"):
        URArm(URConfig(host="ur-fake", connect_attempts=2, reconnect_wait_s=0.0), rtde_factory=fake_rtde_factory(robot))


def test_missing_ur_rtde_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    import builtins

    real_import = builtins.__import__

    def no_rtde(name: str, *a: object, **k: object) -> object:
        if name.startswith("rtde_"):
            raise ImportError(f"No module named {name!r}")
        return real_import(name, *a, **k)  # type: ignore[arg-type]

    monkeypatch.setattr(builtins, "__import__", no_rtde)
    from robots.ur.rtde_loader import MissingDriverError

    with pytest.raises(MissingDriverError, match=r"pip install 'cell\[ur\]'"):
        URArm(URConfig(host="10.0.0.1"))


def test_real_ur_rtde_unreachable_controller_is_a_clear_error() -> None:
    """With ur-rtde installed: nothing listens on loopback's RTDE port, the real library fails to
    connect and the driver says where."""
    pytest.importorskip("rtde_control")
    with pytest.raises(NotConnectedError, match=r"UR controller at 127.0.0.1.*after 1 attempts"):
        URArm(URConfig(host="127.0.0.1", connect_attempts=1))


def test_fake_speaks_the_real_ur_rtde_api() -> None:
    """With ur-rtde installed: every method of the fakes exists on the real interface classes."""
    rtde_control = pytest.importorskip("rtde_control")
    rtde_receive = pytest.importorskip("rtde_receive")
    from fakes.rtde import FakeRTDEControl, FakeRTDEReceive

    for fake, real in (
        (FakeRTDEControl, rtde_control.RTDEControlInterface),
        (FakeRTDEReceive, rtde_receive.RTDEReceiveInterface),
    ):
        public = [n for n in vars(fake) if not n.startswith("_") and callable(getattr(fake, n))]
        missing = [n for n in public if not hasattr(real, n)]
        assert not missing, f"{fake.__name__} has methods the real {real.__name__} lacks: {missing}"


def test_speed_slider_slows_the_stream_along_the_checked_path(arm: URArm, robot: FakeController) -> None:
    traj = line_trajectory(HOME, HOME + 0.1, 0.2)
    full = len(arm.prepare(traj))
    robot.target_speed_fraction, robot.speed_scaling = 0.5, 0.8  # slider 50%, runtime scaling 80%
    arm.execute(traj)
    q = np.array([c.args[0] for c in robot.named("servoJ")])
    assert len(q) == pytest.approx(full / 0.4, abs=2)  # 40% speed: 2.5x the periods
    steps = np.abs(np.diff(q, axis=0)).max()
    assert steps <= np.abs(np.diff(arm.last_stream.positions, axis=0)).max() * 0.4 + 1e-9
    np.testing.assert_allclose(q[-1], HOME + 0.1, atol=1e-12)  # the same end, reached slower


@pytest.mark.parametrize("reading", [float("nan"), 1.5, -0.1])
def test_a_bad_speed_reading_stops_the_stream(arm: URArm, robot: FakeController, reading: float) -> None:
    robot.target_speed_fraction = reading
    with pytest.raises(HardwareError, match="speed slider"):
        arm.execute(line_trajectory(HOME, HOME + 0.1, 0.2))
    assert robot.servo_count == 1 and robot.named("servoStop")  # one period, then stopped


def test_a_paused_slider_times_out(robot: FakeController) -> None:
    arm = URArm(URConfig(host="ur-fake", speed_pause_timeout_s=0.05), QUICK_ARM, rtde_factory=fake_rtde_factory(robot))
    robot.target_speed_fraction = 0.0
    with pytest.raises(DeviceTimeoutError, match="paused .*speed_pause_timeout_s"):
        arm.execute(line_trajectory(HOME, HOME + 0.1, 0.2))
    assert robot.named("servoStop")
    arm.disconnect()
