"""The planning scene's compiled broad phase (``cell.planning.broadphase``) against numpy's
expression: the same boxes and overlapping pairs in the same order, boxes that only touch
included; and the scene's collisions with either, state by state."""

from __future__ import annotations

import numpy as np
import pytest

from cell.config import CellConfig
from cell.planning import broadphase
from cell.planning import scene as scene_module
from cell.planning.broadphase import boxes_and_pairs_numpy
from cell.planning.kinematics import kinematics_from_config
from cell.planning.scene import scene_from_config

pytestmark = pytest.mark.skipif(broadphase.njit is None, reason="numba not installed: numpy's path is the only one")


def _inputs(seed: int) -> tuple:
    """Boxes on a 1 cm grid (so that faces often coincide exactly), a few NaN corners."""
    rng = np.random.default_rng(seed)
    g, e = 19, 9
    cw = np.round(rng.uniform(-0.2, 0.2, (g, 8, 3)), 2)
    lo_e = np.round(rng.uniform(-0.2, 0.1, (e, 3)), 2)
    hi_e = lo_e + np.round(rng.uniform(0.0, 0.2, (e, 3)), 2)
    emask = rng.uniform(size=(e, g)) < 0.8
    pi, pj = np.triu_indices(g, 1)
    if seed % 3 == 0:
        cw[rng.integers(g), rng.integers(8), rng.integers(3)] = np.nan
    return cw, lo_e, hi_e, emask, pi.astype(np.int64), pj.astype(np.int64)


@pytest.mark.parametrize("seed", range(12))
def test_compiled_broad_phase_is_numpys(seed: int) -> None:
    args = _inputs(seed)
    got, ref = broadphase.boxes_and_pairs(*args), boxes_and_pairs_numpy(*args)
    for a, b, name in zip(got, ref, ("lo", "hi", "env_e", "env_g", "self_k"), strict=True):
        np.testing.assert_array_equal(a, b, err_msg=name)
    assert len(ref[2]) > 0 and len(ref[4]) > 0


def test_touching_boxes_overlap_in_both() -> None:
    cw = np.zeros((2, 8, 3))
    cw[0, 1:] = 1.0  # [0, 1]^3
    cw[1] = 1.0
    cw[1, 1:] = 2.0  # [1, 2]^3: one corner shared
    lo_e, hi_e = np.full((1, 3), 2.0), np.full((1, 3), 3.0)
    for fn in (broadphase.boxes_and_pairs, boxes_and_pairs_numpy):
        _, _, env_e, env_g, self_k = fn(cw, lo_e, hi_e, np.ones((1, 2), bool), np.array([0]), np.array([1]))
        assert env_g.tolist() == [1] and self_k.tolist() == [0]


def test_scene_collisions_are_the_same_with_either(monkeypatch) -> None:
    cfg = CellConfig()
    kin = kinematics_from_config(cfg)
    rng = np.random.default_rng(0)
    pts = rng.uniform((0.35, -0.15, 0.0), (0.65, 0.15, 0.12), (4000, 3))
    scene = scene_from_config(kin, cfg, pts)
    home = np.asarray(cfg.robot.home, float)
    qs = [home + rng.normal(0.0, 0.5, 6) for _ in range(300)]
    fast = [scene.collisions(q) for q in qs]
    monkeypatch.setattr(scene_module, "boxes_and_pairs", boxes_and_pairs_numpy)
    assert [scene.collisions(q) for q in qs] == fast
    assert 30 < sum(bool(h) for h in fast) < 290  # both free and colliding states were checked


def test_a_non_finite_state_is_never_free() -> None:
    cfg = CellConfig()
    scene = scene_from_config(kinematics_from_config(cfg), cfg, np.zeros((0, 3)))
    q = np.asarray(cfg.robot.home, float)
    assert scene.collisions(q) == []
    for bad in (np.nan, np.inf):
        q2 = q.copy()
        q2[2] = bad
        assert scene.collisions(q2, first_only=True) and scene.in_collision(q2) and not scene.is_valid(q2)
