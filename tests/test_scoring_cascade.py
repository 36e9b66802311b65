"""PointNet scoring in two passes (``scoring.cascade_points`` / ``cascade_keep``): a first pass on
a few points of every crop ranks all candidates, the full crop scores only the best. It must make
the one-pass scorer's decisions on real candidates. Measured with 64 points, both shipped models:
on 12 procedural piles (seeds 100-105, 5 and 3 objects) the same top-1 on 24 of 24 with the best
32 rescored, at least 9 of the top 10 shared; the one-pass best ranked at most 8th in the first
pass on 24 more (seeds 120-131) and at most 26th on 26 piles of YCB training objects (seeds
300-315), so the default rescored count is 64. Thresholds here: the same top-1, at least 8 of the
top 10 shared."""

from __future__ import annotations

import numpy as np
import pytest

from cell.config import load_config
from cell.scoring import make_scorer
from cell.scoring.scorers import NetworkScorer, engine_description

TOP10_SHARED = 8


@pytest.fixture(scope="module")
def pile():  # type: ignore[no-untyped-def]
    """GPG candidates of a seeded 3-object pile (the scorers' real input) and the cloud."""
    from cell.experiment.sim.scenes import capture_scene
    from cell.grasping.gpg import sample_grasps
    from cell.grasping.hand import ROBOTIQ_2F85
    from cell.perception import process_frame

    cfg = load_config(overrides=["scene.objects=3", "scene.seed=102"])
    frame, _ = capture_scene(cfg)
    per = process_frame(frame, cfg.perception)
    grasps = sample_grasps(per.cloud, per.plane, ROBOTIQ_2F85, cfg.sampling, np.random.default_rng(0), views=per.views)
    assert len(grasps) > 200
    return cfg, grasps, per.cloud


def _scorer(cfg, **update) -> NetworkScorer:  # type: ignore[no-untyped-def]
    s = make_scorer("pointnetgpd", cfg.scoring.model_copy(update=update))
    assert isinstance(s, NetworkScorer)
    return s


def _top(q: np.ndarray, k: int = 10) -> np.ndarray:
    return np.argsort(-q, kind="stable")[:k]


@pytest.mark.parametrize("classes", [2, 3])
def test_two_passes_make_the_one_pass_decisions(pile, classes: int) -> None:  # type: ignore[no-untyped-def]
    cfg, grasps, cloud = pile
    two = _scorer(cfg, classes=classes)
    assert two.cascades and cfg.scoring.cascade_points < two.points
    q2 = two(grasps, cloud)
    q1 = _scorer(cfg, classes=classes, cascade_points=0)(grasps, cloud)
    assert q1.std() > 0.05  # the scores spread: ranking them means something
    assert _top(q2)[0] == _top(q1)[0]
    assert len(set(_top(q2)) & set(_top(q1))) >= TOP10_SHARED
    # the best of the first pass carry the full pass's scores; every other ranks below them. In bf16
    # a batch of other crops picks other kernels: up to 1.3e-5 apart (fp32: 2.4e-7), where a first
    # pass's score is a median 0.037 from the full one (measured on this pile)
    full = _top(q2, cfg.scoring.cascade_keep)
    np.testing.assert_allclose(q2[full], q1[full], atol=1e-6 if two.precision == "fp32" else 1e-4)
    rest = np.setdiff1d(np.arange(len(grasps)), full)
    assert q2[rest].max() < q2[full].min()
    # and less work: the engine ran fewer distinct points than the one pass
    assert two._engine is not None and two._engine.tally[0] == len(grasps) + cfg.scoring.cascade_keep


def test_few_candidates_or_the_cascade_off_is_one_full_pass(pile) -> None:  # type: ignore[no-untyped-def]
    cfg, grasps, cloud = pile
    one = _scorer(cfg, cascade_points=0)(grasps[:40], cloud)
    np.testing.assert_array_equal(_scorer(cfg, cascade_keep=40)(grasps[:40], cloud), one)
    np.testing.assert_array_equal(_scorer(cfg, cascade_points=256)(grasps[:40], cloud), one)  # the model's own count
    assert not _scorer(cfg, cascade_points=256).cascades
    assert not np.array_equal(_scorer(cfg, cascade_keep=8)(grasps[:40], cloud), one)


def test_the_run_summary_names_the_two_passes() -> None:
    cfg = load_config().scoring
    assert "first pass on 64 points" in engine_description(cfg)
    assert "first pass" not in engine_description(cfg.model_copy(update={"cascade_points": 0}))
