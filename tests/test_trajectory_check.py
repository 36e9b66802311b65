"""The pre-motion trajectory check (robots/trajectory_check.py), every refusal and every bound at
its edge: a value on the bound passes, a value just past it is refused with a message naming the
limit, the sample, the joint and the bound (the mutation run of issue #22 found these untested)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from robots.errors import InvalidTrajectoryError
from robots.trajectory_check import check_start, check_trajectory
from robots.types import ArmSpecs, JointTrajectory

NAMES = tuple(f"j{i}" for i in range(6))
LO, HI = np.full(6, -2.0), np.full(6, 2.0)
VEL, ACC = np.full(6, 1.5), np.full(6, 4.0)
SPECS = ArmSpecs(NAMES, LO, HI, VEL, ACC, 125.0)
TOL = 1e-3
EPS = 1e-6  # past a bound by this much is refused


def _traj(q: np.ndarray, qd: np.ndarray | None = None, qdd: np.ndarray | None = None, t=None) -> JointTrajectory:
    q = np.asarray(q, dtype=float)
    t = np.linspace(0.0, 1.0, len(q)) if t is None else np.asarray(t, dtype=float)
    return JointTrajectory(t, q, np.zeros_like(q) if qd is None else qd, qdd)


def _still(n: int = 5, value: float = 0.0) -> np.ndarray:
    return np.full((n, 6), value)


def _with(arr: np.ndarray, k: int, j: int, value: float) -> np.ndarray:
    out = arr.copy()
    out[k, j] = value
    return out


def _refused(traj: JointTrajectory, match: str, specs: ArmSpecs = SPECS, **kw) -> None:
    with pytest.raises(InvalidTrajectoryError, match=match):
        check_trajectory(traj, specs, **kw)


def test_a_trajectory_inside_every_bound_passes() -> None:
    check_trajectory(_traj(_still()), SPECS, current=np.zeros(6))
    check_trajectory(_traj(_still(2)), SPECS)  # two samples are enough
    check_trajectory(_traj(_still()), SPECS, tolerance=0.0, start_tolerance=0.0, current=np.zeros(6))


@pytest.mark.parametrize("side, bound", [("below", -2.0), ("above", 2.0)])
def test_positions_at_and_past_the_limits(side: str, bound: float) -> None:
    sign = -1.0 if side == "below" else 1.0
    edge = bound + sign * TOL
    check_trajectory(_traj(_with(_still(), 3, 4, edge)), SPECS)
    _refused(
        _traj(_with(_still(), 3, 4, edge + sign * EPS)),
        rf"^position limit violated at sample 3 \(t=0\.750s\) on joint j4: bound {bound:.4f} rad$",
    )


def test_the_first_violation_is_named() -> None:
    q = _with(_with(_still(), 1, 2, 2.5), 3, 0, -2.5)
    _refused(_traj(q), r"at sample 1 \(t=0\.250s\) on joint j2: bound 2\.0000 rad")
    q = _with(_still(), 2, 5, -2.5)
    _refused(_traj(q), r"at sample 2 .* on joint j5: bound -2\.0000 rad")


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_velocities_at_and_past_the_limits(sign: float) -> None:
    edge = 1.5 * (1 + TOL) + TOL
    check_trajectory(_traj(_still(), qd=_with(_still(), 2, 1, sign * edge)), SPECS)
    _refused(
        _traj(_still(), qd=_with(_still(), 2, 1, sign * (edge + EPS))),
        r"^velocity limit violated at sample 2 \(t=0\.500s\) on joint j1: bound 1\.5000 rad/s$",
    )


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_accelerations_at_and_past_the_limits(sign: float) -> None:
    edge = 4.0 * (1 + TOL) + TOL
    check_trajectory(_traj(_still(), qdd=_with(_still(), 4, 3, sign * edge)), SPECS)
    _refused(
        _traj(_still(), qdd=_with(_still(), 4, 3, sign * (edge + EPS))),
        r"^acceleration limit violated at sample 4 \(t=1\.000s\) on joint j3: bound 4\.0000 rad/s\^2$",
    )


def test_accelerations_are_checked_only_when_given_and_then_in_full() -> None:
    check_trajectory(_traj(_still()), SPECS)  # none given: nothing to check
    _refused(_traj(_still(), qdd=np.zeros((4, 6))), r"accelerations \(4, 6\) are not finite values shaped like")
    _refused(_traj(_still(), qdd=_with(_still(), 0, 0, np.nan)), "are not finite values shaped like the positions")


def test_shapes() -> None:
    _refused(_traj(np.zeros(5)), r"^positions have shape \(5,\), expected \(T, 6\)$")
    _refused(_traj(np.zeros((5, 5))), r"^positions have shape \(5, 5\), expected \(T, 6\)$")
    q = _still()
    _refused(JointTrajectory(np.linspace(0, 1, 5), q, np.zeros((5, 5))), r"velocities \(5, 5\) do not match")
    _refused(JointTrajectory(np.linspace(0, 1, 4), q, np.zeros((5, 6))), r"^times \(4,\) / velocities \(5, 6\)")
    _refused(_traj(_still(1)), "^a trajectory needs at least 2 samples$")


@pytest.mark.parametrize("where", ["positions", "velocities", "times"])
@pytest.mark.parametrize("value", [np.nan, np.inf])
def test_one_non_finite_value_anywhere_is_refused(where: str, value: float) -> None:
    q, qd, t = _still(), _still(), np.linspace(0.0, 1.0, 5)
    if where == "times":
        t[2] = value
    else:
        (q if where == "positions" else qd)[2, 3] = value
    _refused(JointTrajectory(t, q, qd), "^trajectory contains NaN or inf$")


@pytest.mark.parametrize(
    "times, ok",
    [
        ([0.0, 0.25, 0.5, 0.75, 1.0], True),
        ([1e-9, 0.25, 0.5, 0.75, 1.0], True),  # within 1 ns of 0
        ([2e-9, 0.25, 0.5, 0.75, 1.0], False),
        ([0.5, 0.75, 1.0, 1.25, 1.5], False),
        ([0.0, 0.25, 0.25, 0.75, 1.0], False),  # a repeated time
        ([0.0, 0.5, 0.25, 0.75, 1.0], False),
    ],
)
def test_times_start_at_zero_and_strictly_increase(times: list[float], ok: bool) -> None:
    traj = _traj(_still(), t=times)
    if ok:
        check_trajectory(traj, SPECS)
    else:
        _refused(traj, "^times must start at 0 and strictly increase$")


def test_the_start_must_be_where_the_arm_is() -> None:
    q = _still()
    q[1:] = 0.5  # only the first sample is compared with the arm
    check_trajectory(_traj(q), SPECS, current=np.zeros(6))
    here = np.zeros(6)
    here[2] = 0.02
    check_trajectory(_traj(_still()), SPECS, current=here, start_tolerance=0.02)  # on the tolerance
    here[2] = 0.02 + EPS
    here[4] = 0.01
    _refused(
        _traj(_still()),
        r"^trajectory starts 0\.0200 rad away from the current position on joint j2$",
        current=here,
        start_tolerance=0.02,
    )
    check_start(np.zeros(6), [0, 0, 0, 0, 0, 0], 0.0, NAMES)  # integers are positions too


@pytest.mark.parametrize("current", [np.array([0, 0, np.nan, 0, 0, 0]), np.zeros(5), np.full(6, np.inf)])
def test_an_unknown_arm_position_is_refused(current: np.ndarray) -> None:
    _refused(_traj(_still()), r"^the current joint positions \[.*\] are not finite: no motion$", current=current)


@pytest.mark.parametrize("name", ["tolerance", "start_tolerance"])
@pytest.mark.parametrize("value", [-1e-9, np.nan, np.inf])
def test_tolerances_must_be_finite_and_not_negative(name: str, value: float) -> None:
    _refused(_traj(_still()), rf"^{name} = {value} is not finite and >= 0: refusing", **{name: value})


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("velocity_limits", np.array([1.5, 1.5, 0.0, 1.5, 1.5, 1.5]), "velocity and acceleration limits must be > 0$"),
        ("acceleration_limits", np.array([4.0, 4.0, 4.0, 4.0, 4.0, 0.0]), "velocity and acceleration limits must"),
        ("velocity_limits", np.full(6, -1.0), "velocity and acceleration limits must be > 0"),
        ("lower_limits", HI.copy(), "^arm specs: lower_limits must be below upper_limits$"),
        ("upper_limits", np.full(6, -2.0), "lower_limits must be below upper_limits"),
        ("lower_limits", np.zeros(5), r"^arm specs: lower_limits \[0\.0, 0\.0, 0\.0, 0\.0, 0\.0\] is not finite"),
        ("max_tracking_error", 0.0, r"^arm specs: max_tracking_error = 0\.0 is not finite and > 0: refusing to move$"),
    ],
)
def test_specs_that_bound_nothing_are_refused(field: str, value: object, match: str) -> None:
    _refused(_traj(_still()), match, specs=dataclasses.replace(SPECS, **{field: value}))


def test_small_positive_limits_are_limits() -> None:
    slow = dataclasses.replace(SPECS, velocity_limits=np.full(6, 0.5), acceleration_limits=np.full(6, 0.5))
    check_trajectory(_traj(_still()), slow)
    _refused(_traj(_still(), qd=_with(_still(), 1, 0, 0.6)), "velocity limit violated .* bound 0.5000 rad/s", slow)


def test_the_start_is_compared_where_the_arm_stands_away_from_zero() -> None:
    q = _still(value=0.7)
    check_trajectory(_traj(q), SPECS, current=np.full(6, 0.7))  # the arm stands at the first sample
    check_trajectory(_traj(q), SPECS, current=[0.7] * 6)  # a measured list of joints is read as floats
    _refused(_traj(q), r"^trajectory starts 0\.0300 rad away", current=np.full(6, 0.67))


def test_the_default_start_tolerance_is_two_centiradians() -> None:
    here = np.zeros(6)
    here[0] = 0.02
    check_trajectory(_traj(_still()), SPECS, current=here)
    here[0] = 0.02 + EPS
    _refused(_traj(_still()), r"^trajectory starts 0\.0200 rad away .* on joint j0$", current=here)
