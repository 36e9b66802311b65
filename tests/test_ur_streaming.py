"""What the UR driver streams (robots/ur/streaming.resample): servo targets at the control rate by
cubic Hermite interpolation of the planner's samples, exact where the motion is a cubic, on the
samples themselves, and ending on the last sample (the mutation run of #22 found it unpinned)."""

from __future__ import annotations

import numpy as np
import pytest

from robots.errors import InvalidTrajectoryError
from robots.types import JointTrajectory
from robots.ur.kinematics import flange_poses, tcp_poses
from robots.ur.streaming import ServoStream, check_stream, resample

RATE = 125.0  # Hz, a UR's servo rate


def _cubic(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A joint motion that is a cubic in time, 6 joints with their own coefficients, and its velocity."""
    a = np.array([0.3, -0.2, 0.1, 0.05, -0.4, 0.25])
    b = np.array([-0.5, 0.4, 0.0, 0.3, 0.6, -0.1])
    c = np.array([0.2, 0.1, -0.3, 0.0, 0.1, 0.4])
    d = np.array([0.0, -1.5, 1.6, -1.4, -1.57, 0.3])
    tt = t[:, None]
    return a * tt**3 + b * tt**2 + c * tt + d, 3 * a * tt**2 + 2 * b * tt + c


def _traj(times: list[float] | np.ndarray) -> JointTrajectory:
    t = np.asarray(times, dtype=float)
    q, v = _cubic(t)
    return JointTrajectory(t, q, v)


@pytest.mark.parametrize(
    "times",
    [
        [0.0, 0.4, 1.0],  # samples off the servo grid
        [0.0, 0.013, 0.2, 0.21, 0.77, 1.3],  # irregular steps, some shorter than a period
        np.linspace(0.0, 0.96, 9),
    ],
)
def test_a_cubic_motion_is_streamed_exactly(times) -> None:  # type: ignore[no-untyped-def]
    traj = _traj(times)
    stream = resample(traj, RATE)
    assert stream.dt == pytest.approx(1.0 / RATE)
    ts = np.minimum(np.arange(len(stream)) * stream.dt, traj.times[-1])
    expected, _ = _cubic(ts)
    np.testing.assert_allclose(stream.positions, expected, atol=1e-12, rtol=0)


def test_the_stream_covers_the_motion_and_ends_on_its_last_sample() -> None:
    traj = _traj([0.0, 0.5, 1.0])  # 1 s at 125 Hz: 125 periods, 126 targets
    stream = resample(traj, RATE)
    assert len(stream) == 126
    np.testing.assert_array_equal(stream.positions[0], traj.positions[0])
    np.testing.assert_allclose(stream.positions[-1], traj.positions[-1], atol=1e-12, rtol=0)


def test_a_duration_between_periods_ends_with_the_last_sample_held() -> None:
    traj = _traj([0.0, 0.3, 0.5013])  # 62.66 periods: 63 periods, the last target at t = 0.5013
    stream = resample(traj, RATE)
    assert len(stream) == 64
    np.testing.assert_allclose(stream.positions[-1], traj.positions[-1], atol=1e-12, rtol=0)
    assert not np.allclose(stream.positions[-2], traj.positions[-1])


def test_on_the_samples_the_targets_are_the_samples() -> None:
    times = np.arange(0, 11) * 0.04  # every 5th servo period
    q = np.random.default_rng(3).normal(size=(11, 6))  # not a cubic: only the samples are known
    v = np.random.default_rng(4).normal(size=(11, 6))
    stream = resample(JointTrajectory(times, q, v), RATE)
    np.testing.assert_allclose(stream.positions[::5], q, atol=1e-12, rtol=0)
    # between samples the velocities count: the same positions with other velocities stream otherwise
    other = resample(JointTrajectory(times, q, -v), RATE)
    np.testing.assert_allclose(other.positions[::5], q, atol=1e-12, rtol=0)
    assert np.abs(other.positions[1::5] - stream.positions[1::5]).min() > 0.0


def test_another_rate_gives_its_own_period() -> None:
    stream = resample(_traj([0.0, 0.5, 1.0]), 500.0)
    assert stream.dt == pytest.approx(0.002) and len(stream) == 501


# --- check_stream: what is refused before a target is sent ----------------------------------------
NAMES = tuple(f"j{i}" for i in range(6))
LO, HI, VEL = np.full(6, -3.0), np.full(6, 3.0), np.full(6, 1.0)
ACC = np.full(6, 1e9)  # the acceleration check has its own tests below
TOL = 1e-3
Q0 = np.array([0.0, -1.57, 1.57, -1.57, -1.57, 0.0])  # TCP at (-0.487, -0.109, 0.282), flange 15 cm above
BOX = (np.array([-1.0, -1.0, 0.0]), np.array([1.0, 1.0, 1.0]))


def _stream(*targets: np.ndarray, dt: float = 0.01) -> ServoStream:
    return ServoStream(dt=dt, positions=np.array(targets, dtype=float))


def _check(stream: ServoStream, **kw) -> None:  # type: ignore[no-untyped-def]
    args = dict(joint_names=NAMES, lower=LO, upper=HI, velocity_limits=VEL, acceleration_limits=ACC,
                workspace_min=BOX[0], workspace_max=BOX[1], model="ur5", tcp_offset=0.15)  # fmt: skip
    check_stream(stream, **{**args, **kw})


def _refused(stream: ServoStream, match: str, **kw) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(InvalidTrajectoryError, match=match):
        _check(stream, **kw)


def _at(j: int, value: float, q: np.ndarray = Q0) -> np.ndarray:
    out = q.copy()
    out[j] = value
    return out


def test_a_stream_inside_every_bound_passes() -> None:
    _check(_stream(Q0, Q0, Q0))
    _check(_stream(Q0))  # one target: no velocity between targets


@pytest.mark.parametrize(
    ("name", "key"),
    [("joint lower limits", "lower"), ("joint upper limits", "upper"), ("velocity limits", "velocity_limits"),
     ("acceleration limits", "acceleration_limits"),
     ("workspace_min", "workspace_min"), ("workspace_max", "workspace_max")],
)  # fmt: skip
def test_non_finite_bounds_are_named_and_refused(name: str, key: str) -> None:
    bad = {"lower": LO, "upper": HI, "velocity_limits": VEL, "acceleration_limits": ACC, "workspace_min": BOX[0],
           "workspace_max": BOX[1]}[key]  # fmt: skip
    bad = np.array(bad, dtype=float)
    bad[1] = np.nan
    _refused(_stream(Q0), rf"^{name} \[.*nan.*\] are not finite: refusing to stream$", **{key: bad})


def test_non_finite_targets_are_refused() -> None:
    _refused(_stream(Q0, _at(2, np.inf)), "^servo targets contain NaN or inf$")


@pytest.mark.parametrize("side", ["below", "above"])
def test_joint_limits_at_their_edge_and_just_past(side: str) -> None:
    lo, hi = np.full(6, -1.0), np.full(6, 1.0)
    q = np.clip(Q0, -0.9, 0.9)
    edge = -1.0 - TOL if side == "below" else 1.0 + TOL
    past = edge + (-1e-6 if side == "below" else 1e-6)
    # one joint moved slowly to its edge (velocity and workspace stay fine)
    _check(_stream(_at(5, edge, q), _at(5, edge, q)), lower=lo, upper=hi, velocity_limits=np.full(6, 1e3))
    bound = "-1.0000, 1.0000"
    _refused(
        _stream(_at(5, edge, q), _at(5, past, q)),
        rf"^servo target 1 \(t=0\.010s\): joint j5 = {past:.4f} rad outside \[{bound}\]$",
        lower=lo, upper=hi, velocity_limits=np.full(6, 1e3),
    )  # fmt: skip


def test_velocity_between_targets_at_its_edge_and_just_past() -> None:
    dt = 0.01
    allowed = (1.0 * (1 + TOL) + TOL) * dt  # rad per period at the limit with its tolerance
    _check(_stream(Q0, _at(0, allowed * (1 - 1e-9)), dt=dt))
    step = allowed * 1.001
    _refused(
        _stream(Q0, Q0, _at(0, step), dt=dt),
        rf"^servo targets 1->2 \(t=0\.010s\): joint j0 would move at {step / dt:.3f} rad/s, limit 1\.000 rad/s$",
    )


def test_the_tcp_and_the_flange_must_stay_in_the_box() -> None:
    tcp = tcp_poses(Q0[None], "ur5", 0.15)[0][:3, 3]
    flange = flange_poses(Q0[None], "ur5")[0][:3, 3]
    assert flange[2] > tcp[2] + 0.1  # pointing down: the flange above the TCP
    # the floor of the box between the two: the TCP leaves it, the flange does not
    floor = np.array([-1.0, -1.0, (tcp[2] + flange[2]) / 2])
    message = (r"^servo target 0 \(t=0\.000s\): TCP at \(-0\.487, -0\.109, 0\.282\) m leaves the workspace box "
               r"\[-1\.000, 1\.000\] x \[-1\.000, 1\.000\] x \[0\.357, 1\.000\] m \(robot base frame\)$")  # fmt: skip
    _refused(_stream(Q0, Q0), message, workspace_min=floor)
    # a tool 0 m long: the TCP is the flange, inside
    _check(_stream(Q0), workspace_min=floor, tcp_offset=0.0)
    # the ceiling between them: the flange leaves it
    ceiling = np.array([1.0, 1.0, (tcp[2] + flange[2]) / 2])
    _refused(_stream(Q0), r"^servo target 0 .*: flange at \(-0\.487, -0\.109, 0\.432\) m leaves", workspace_max=ceiling)
    # the box's edge itself, with the tolerance, is inside
    _check(_stream(Q0), workspace_min=np.array([-1.0, -1.0, tcp[2] + TOL * 0.99]))
    _refused(_stream(Q0), "TCP at", workspace_min=np.array([-1.0, -1.0, tcp[2] + TOL * 1.01]))
    _check(_stream(Q0), workspace_max=np.array([1.0, 1.0, flange[2] - TOL * 0.99]))


def test_the_first_target_out_of_the_box_is_named() -> None:
    low = _at(1, -1.2)  # the shoulder turned: the TCP lower
    assert tcp_poses(low[None], "ur5", 0.15)[0][2, 3] < 0.2 < tcp_poses(Q0[None], "ur5", 0.15)[0][2, 3]
    _refused(_stream(Q0, Q0, low, low), r"^servo target 2 \(t=0\.020s\): TCP at", workspace_min=np.array([-1, -1, 0.2]),
             velocity_limits=np.full(6, 1e3))  # fmt: skip


def test_a_velocity_exactly_at_the_limit_passes() -> None:
    # binary fractions and no tolerance: the step is exactly the limit times the period
    _check(_stream(Q0, _at(0, 0.5), dt=0.5), tolerance=0.0)
    _refused(_stream(Q0, _at(0, 0.5 + 2**-20), dt=0.5), r"^servo targets 0->1 .*limit 1\.000 rad/s$", tolerance=0.0)


# --- ur_specs and prepare_stream: the arm as the project drives it ---------------------------------
def test_ur_specs_scale_speed_by_the_project_and_the_speed_scaling() -> None:
    from robots.settings.devices import RobotConfig
    from robots.settings.hardware import URConfig
    from robots.ur.checks import ur_specs

    cfg = URConfig(speed_scaling=0.5, control_rate_hz=125.0, max_tracking_error=0.07, unlock_wait_s=6.0)
    robot = RobotConfig(velocity_scale=0.8)
    specs = ur_specs(cfg, robot)
    np.testing.assert_allclose(specs.velocity_limits, np.asarray(cfg.velocity_limits) * 0.8 * 0.5)
    np.testing.assert_allclose(specs.acceleration_limits, np.asarray(robot.acceleration_limits) * 0.25)
    np.testing.assert_array_equal(specs.lower_limits, cfg.lower_limits)
    np.testing.assert_array_equal(specs.upper_limits, cfg.upper_limits)
    assert specs.lower_limits.dtype == specs.upper_limits.dtype == np.float64
    assert (specs.control_rate_hz, specs.max_tracking_error, specs.unlock_wait_s) == (125.0, 0.07, 6.0)
    assert specs.feels_contact is True  # the controller's contact detection


def test_prepare_stream_uses_the_configured_start_tolerance() -> None:
    from robots.settings.devices import RobotConfig
    from robots.settings.hardware import URConfig
    from robots.ur.checks import prepare_stream, ur_specs

    cfg = URConfig(model="ur5", start_tolerance=0.05, workspace_min=(-1.0, -1.0, 0.0), workspace_max=(1.0, 1.0, 1.0))
    specs = ur_specs(cfg, RobotConfig())
    t = np.linspace(0.0, 0.5, 6)
    traj = JointTrajectory(t, np.tile(Q0, (6, 1)), np.zeros((6, 6)), joint_names=specs.joint_names)
    here = _at(0, 0.03)  # 0.03 rad off: inside 0.05, outside the checker's default 0.02
    stream = prepare_stream(traj, here, cfg, specs)
    assert len(stream) == int(round(0.5 * cfg.control_rate_hz)) + 1
    with pytest.raises(InvalidTrajectoryError, match="starts 0.0600 rad away"):
        prepare_stream(traj, _at(0, 0.06), cfg, specs)


def test_the_box_holds_its_own_faces_and_names_each_bound() -> None:
    tcp = tcp_poses(Q0[None], "ur5", 0.15)[0][:3, 3]
    flange = flange_poses(Q0[None], "ur5")[0][:3, 3]
    # no tolerance: a TCP exactly on the floor and a flange exactly on the ceiling are inside
    _check(_stream(Q0), workspace_min=np.array([-1.0, -1.0, tcp[2]]), tolerance=0.0)
    _check(_stream(Q0), workspace_max=np.array([1.0, 1.0, flange[2]]), tolerance=0.0)
    # every bound of a box with six different faces appears where it belongs
    lo, hi = np.array([-1.1, -1.3, 0.3]), np.array([1.2, 1.4, 1.5])
    _refused(_stream(Q0), r"box \[-1\.100, 1\.200\] x \[-1\.300, 1\.400\] x \[0\.300, 1\.500\] m", workspace_min=lo,
             workspace_max=hi)  # fmt: skip


# --- acceleration: the arm at rest before the first target and after the last ----------------------
def _joint0(x: np.ndarray) -> np.ndarray:
    return np.array([_at(0, Q0[0] + v) for v in x])


def test_a_stream_that_jumps_to_speed_or_ends_at_speed_is_refused() -> None:
    """A trajectory from rest to 99% of the velocity limit in 2 ms passed every check (accelerations
    not given, or given as zeros: they were trusted) and went out, 777 rad/s^2 against 5; one that
    ends at speed leaves servoStop to coast the arm past the last checked target."""
    acc, dt = np.full(6, 5.0), 0.002
    at_once = ServoStream(dt, _joint0(0.0018 * np.arange(50)))  # 0.9 rad/s from the first target
    first = r"^servo target 0 of 50 \(t=0\.000s\): joint j0 would accelerate at 450\.00"
    _refused(at_once, first, acceleration_limits=acc)
    t = np.arange(100) * dt
    speeding_up = 0.5 * 4.0 * t**2  # 4 rad/s^2 from rest, 0.8 rad/s at the end
    _refused(ServoStream(dt, _joint0(speeding_up)), r"^servo target 99 of 100 .*ends at rest", acceleration_limits=acc)
    braked = np.concatenate([speeding_up, 2 * speeding_up[-1] - speeding_up[::-1][1:]])  # back to rest, as fast
    _check(ServoStream(dt, _joint0(braked)), acceleration_limits=acc)
    _refused(ServoStream(dt, _joint0(braked)), "would accelerate at 4\\.00", acceleration_limits=np.full(6, 3.0))


def test_planned_motions_pass_the_acceleration_check_at_the_servo_rate() -> None:
    """TOPP-RA's output (cell.planning.timing) at the arm's own rate and resampled from another:
    the margin covers what resampling adds (measured at most 1.09x), nothing a planner makes is refused."""
    from cell.planning.timing import Limits, time_path

    acc, vel = np.full(6, 5.0), np.full(6, 1.57)
    rng = np.random.default_rng(0)
    for plan_hz, stream_hz in ((500.0, 500.0), (125.0, 125.0), (125.0, 500.0), (240.0, 500.0)):
        for trial in range(12):
            path = Q0 + np.cumsum(rng.normal(0.0, [0.01, 0.1, 0.4][trial % 3], (2 + trial % 4, 6)), axis=0)
            traj = time_path(path, Limits(vel, acc, plan_hz), smooth=bool(trial % 2))
            wide = dict(lower=LO * 9, upper=HI * 9, workspace_min=np.full(3, -9.0), workspace_max=np.full(3, 9.0))
            _check(resample(traj, stream_hz), acceleration_limits=acc, velocity_limits=vel * 1.01, **wide)
