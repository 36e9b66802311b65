"""Batched crop helpers give what the per-grasp ones give: ``resample_many`` the same crops from
the same generator draws as ``resample`` in a loop, ``_grasp_depths`` each grasp's ``_grasp_depth``."""

from __future__ import annotations

import numpy as np
import pytest

from cell.grasping import gpg
from cell.grasping.crop import resample, resample_many
from cell.grasping.hand import ROBOTIQ_2F85 as HAND


@pytest.mark.parametrize("seed", range(6))
def test_resample_many_is_resample_in_turn(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = 64
    sizes = rng.choice([1, 2, 17, 63, 64, 65, 300], size=25)
    crops = [rng.normal(size=(int(k), 3)) for k in sizes]
    a, b = np.random.default_rng(100 + seed), np.random.default_rng(100 + seed)
    want = np.stack([resample(c, n, a) for c in crops])
    got = resample_many(crops, n, b)
    assert np.array_equal(got, want)
    assert a.integers(0, 2**40) == b.integers(0, 2**40)  # the generator left in the same state
    assert (sizes < n).sum() > 3 and (sizes > n).sum() > 1


def test_resample_many_refuses_an_empty_crop() -> None:
    with pytest.raises(ValueError, match="empty crop"):
        resample_many([np.zeros((3, 3)), np.zeros((0, 3))], 8, np.random.default_rng(0))
    assert resample_many([], 8, np.random.default_rng(0)).shape == (0, 8, 3)


def test_grasp_depths_are_each_grasps_depth() -> None:
    rng = np.random.default_rng(3)
    tips = HAND.finger_length + HAND.closing_rise
    n, per = 40, 120
    local = np.column_stack(
        [
            rng.uniform(-0.01, tips + 2 * gpg.PAST_TIPS, n * per),
            rng.uniform(-HAND.max_width, HAND.max_width, n * per) / 1.5,
            rng.uniform(-HAND.finger_width, HAND.finger_width, n * per),
        ]
    )
    edge = rng.choice(n * per, 300, replace=False)  # exactly on the bounds the checks compare with
    local[edge[:100], 0] = rng.choice([0.0, HAND.finger_length, tips, tips + gpg.PAST_TIPS], 100)
    local[edge[100:200], 1] = rng.choice([-1, 1], 100) * HAND.max_width / 2
    local[edge[200:], 2] = rng.choice([-1, 1], 100) * HAND.finger_width / 2
    pid = np.repeat(np.arange(n), per)
    local[pid == 5, 0] = tips + 0.5 * gpg.PAST_TIPS  # nothing between the pads, plenty past them
    for min_points in (1, 6, 12):
        got = gpg._grasp_depths(local, pid, n, HAND, min_points)
        want = [gpg._grasp_depth(local[pid == i], HAND, min_points) for i in range(n)]
        assert [None if np.isnan(g) else float(g) for g in got] == want
    assert np.isnan(got).any() and (~np.isnan(got)).any() and 0.0 in got
