"""ContactGuard: what stops a guarded motion. Against the motion the guard's force; across it (a
pad sliding along an object's side) its max_force; NaN always."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robots.types import ContactGuard

DOWN = (0.0, 0.0, -1.0)  # the motion goes down: a force pushing up is against it


def test_without_a_direction_any_force_above_the_limit_stops() -> None:
    g = ContactGuard(10.0)
    assert not g.trips(10.0, np.array([0.0, 0.0, 10.0]))
    assert g.trips(10.5, np.array([10.5, 0.0, 0.0]))
    assert g.trips(10.5)
    assert g.against_motion(np.array([3.0, 4.0, 0.0])) == pytest.approx(5.0)


def test_against_the_motion_the_force_stops_across_it_the_max_force() -> None:
    g = ContactGuard(10.0, DOWN, max_force=30.0)
    assert g.against_motion(np.array([0.0, 0.0, 12.0])) == pytest.approx(12.0)
    assert g.against_motion(np.array([0.0, 0.0, -12.0])) == pytest.approx(-12.0)  # pulled along
    assert g.trips(12.0, np.array([0.0, 0.0, 12.0]))  # a finger landing on something
    assert not g.trips(20.0, np.array([20.0, 0.0, 0.0]))  # a pad sliding along a side
    assert not g.trips(20.0, np.array([19.0, 0.0, 6.0]))  # ... a little against the motion too
    assert g.trips(31.0, np.array([31.0, 0.0, 0.0]))  # a hard push across: stop
    assert g.trips(20.0, np.array([16.0, 0.0, 12.0]))  # 12 N against the motion
    # the felt magnitude (the contacts' normal forces summed) may exceed the net vector's
    assert g.trips(31.0, np.array([5.0, 0.0, 0.0]))


def test_an_unnormalised_direction_is_normalised() -> None:
    g = ContactGuard(10.0, (0.0, 0.0, -5.0), max_force=30.0)
    assert g.against_motion(np.array([0.0, 0.0, 12.0])) == pytest.approx(12.0)
    assert g.trips(12.0, np.array([0.0, 0.0, 12.0]))


def test_max_force_defaults_to_the_force_and_never_lowers_it() -> None:
    assert ContactGuard(10.0, DOWN).trips(11.0, np.array([11.0, 0.0, 0.0]))
    low = ContactGuard(10.0, DOWN, max_force=5.0)
    assert not low.trips(9.0, np.array([9.0, 0.0, 0.0]))
    assert low.trips(11.0, np.array([11.0, 0.0, 0.0]))


def test_a_direction_without_a_force_vector_falls_back_to_the_magnitude() -> None:
    g = ContactGuard(10.0, DOWN, max_force=30.0)
    assert g.trips(11.0, None)


@pytest.mark.parametrize(
    "felt, vec",
    [
        (math.nan, np.array([0.0, 0.0, 0.0])),
        (20.0, np.array([math.nan, 0.0, 0.0])),
        (20.0, np.array([0.0, 0.0, math.nan])),
        (math.inf, np.array([1.0, 0.0, 0.0])),
    ],
)
def test_a_non_finite_reading_stops(felt: float, vec: np.ndarray) -> None:
    assert ContactGuard(10.0, DOWN, max_force=30.0).trips(felt, vec)
    assert ContactGuard(10.0).trips(felt, vec)
