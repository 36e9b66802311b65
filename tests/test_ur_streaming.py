"""What the UR driver streams (robots/ur/streaming.resample): servo targets at the control rate by
cubic Hermite interpolation of the planner's samples, exact where the motion is a cubic, on the
samples themselves, and ending on the last sample (the mutation run of #22 found it unpinned)."""

from __future__ import annotations

import numpy as np
import pytest

from robots.types import JointTrajectory
from robots.ur.streaming import resample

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
