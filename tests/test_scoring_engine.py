"""The scoring engine (``cell.scoring.inference.PointNetEngine``) makes the training model's
decisions on real candidates: GPG candidates of a seeded simulated pile, scored with the shipped
weights. Thresholds (measured on four piles, seeds 100-103, both shipped models: fp32 max |dp|
<= 9e-7 with the same top-10 order; bf16 max |dp| <= 0.0093, top-10 sets equal, top-1 equal):

- fp32: max |delta p| <= 1e-5 and the same top-10 candidates in the same order;
- bf16 (AMX / AVX512-BF16, forced here where the CPU lacks them: oneDNN then emulates it):
  max |delta p| <= 0.02 and at least 8 of the top-10 candidates shared.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cell.config import load_config
from cell.scoring import make_scorer
from cell.scoring.inference import CpuSupport, PointNetEngine, choose_precision, unique_rows
from cell.scoring.scorers import NetworkScorer, engine_description, resolve_precision
from cell.scoring.weights import shipped_weights

FP32_MAX_DP = 1e-5
BF16_MAX_DP = 0.02
BF16_TOP10_SHARED = 8


@pytest.fixture(scope="module")
def pile_crops() -> dict[int, tuple[torch.nn.Module, np.ndarray]]:
    """Real candidates: a 5-object pile (seed 100), perceived and sampled with the default config;
    the crops as the 2- and 3-class scorers feed them to the network."""
    from cell.experiment.sim.scenes import capture_scene
    from cell.grasping.gpg import sample_grasps
    from cell.grasping.hand import ROBOTIQ_2F85
    from cell.perception import process_frame

    cfg = load_config(overrides=["scene.objects=5", "scene.seed=100"])
    frame, _ = capture_scene(cfg)
    per = process_frame(frame, cfg.perception)
    grasps = sample_grasps(per.cloud, per.plane, ROBOTIQ_2F85, cfg.sampling, np.random.default_rng(0))
    assert len(grasps) >= 100
    out = {}
    for classes in (2, 3):
        scorer = make_scorer("pointnetgpd", cfg.scoring.model_copy(update={"classes": classes}))
        assert isinstance(scorer, NetworkScorer)
        crops, valid = scorer.crops(grasps, per.cloud)
        out[classes] = (scorer._net, crops[valid])
    return out


def _reference(net: torch.nn.Module, crops: np.ndarray) -> np.ndarray:
    with torch.inference_mode():
        return torch.softmax(net(torch.from_numpy(crops)), dim=1)[:, -1].numpy()


def _top10(p: np.ndarray) -> np.ndarray:
    return np.argsort(-p, kind="stable")[:10]


@pytest.mark.parametrize("classes", [2, 3])
def test_fp32_engine_makes_the_training_models_decisions(pile_crops, classes: int) -> None:
    net, crops = pile_crops[classes]
    ref = _reference(net, crops)
    got = PointNetEngine(net, "fp32").probabilities(crops)[:, -1].numpy()
    assert ref.std() > 0.05  # the scores spread: ranking them means something
    assert np.abs(got - ref).max() <= FP32_MAX_DP
    assert (_top10(got) == _top10(ref)).all()


@pytest.mark.parametrize("classes", [2, 3])
def test_bf16_engine_stays_within_its_thresholds(pile_crops, classes: int) -> None:
    net, crops = pile_crops[classes]
    crops = crops[:128]  # emulated bf16 (a CPU without bf16 units) is slow
    ref = _reference(net, crops)
    got = PointNetEngine(net, "bf16").probabilities(crops)[:, -1].numpy()
    dp = np.abs(got - ref).max()
    assert 1e-4 < dp <= BF16_MAX_DP  # far above fp32 rounding: bf16 really ran
    assert len(set(_top10(got)) & set(_top10(ref))) >= BF16_TOP10_SHARED


def test_repeated_points_are_computed_once_and_change_nothing() -> None:
    rng = np.random.default_rng(1)
    base = (rng.standard_normal((6, 40, 3)) * 0.02).astype(np.float32)
    # crops of 256 drawn from 40 points (as resample fills a small crop), one crop with no repeats
    crops = np.stack([b[rng.integers(0, 40, 256)] for b in base])
    crops[0] = (rng.standard_normal((256, 3)) * 0.02).astype(np.float32)
    # points that share one or two coordinates are still distinct points
    column = np.repeat(crops[1, :8], 32, axis=0)
    column[:, 2] += np.float32(0.001) * (np.arange(256) % 4)
    crops[1] = column  # 8 x 4 distinct points
    order, counts = unique_rows(crops)
    assert counts[0] == 256 and counts[1] == len(np.unique(crops[1], axis=0)) == 32
    for b in range(1, 6):
        assert counts[b] == len(np.unique(crops[b], axis=0))
        assert len(np.unique(crops[b][order[b, : counts[b]]], axis=0)) == counts[b]
    net, _ = (make_scorer("pointnetgpd")._net, None)  # type: ignore[union-attr]
    eng = PointNetEngine(net, "fp32", rows=512)  # several groups of different sizes
    assert len(eng.batches(counts)) > 1
    ref = _reference(net, crops)
    np.testing.assert_allclose(eng.probabilities(crops)[:, -1].numpy(), ref, atol=FP32_MAX_DP)


def test_distinct_points_are_kept_when_their_keys_collide(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """The sort key is a hash: two distinct points may share it, and only their coordinates may
    decide that one is a repeat (a collision may keep a repeat, which the pool ignores, but never
    drop a point). A key of x alone makes every point of a crop collide."""
    import cell.scoring.inference as inference

    rng = np.random.default_rng(2)
    base = (rng.standard_normal((3, 30, 3)) * 0.02).astype(np.float32)
    base[:, :, 0] = base[:, :1, 0]  # one x for all 30 points of a crop
    crops = np.stack([b[rng.integers(0, 30, 200)] for b in base])
    want = [len(np.unique(c, axis=0)) for c in crops]
    monkeypatch.setattr(inference, "point_keys", lambda p: p.view(np.uint32)[..., 0].astype(np.uint64))
    order, counts = inference.unique_rows(crops)
    for b in range(3):
        kept = np.unique(crops[b][order[b, : counts[b]]], axis=0)
        assert counts[b] >= want[b] and kept.tobytes() == np.unique(crops[b], axis=0).tobytes()


def test_precision_follows_the_cpu_and_falls_back_to_fp32() -> None:
    none, amx, avx = CpuSupport(False, False), CpuSupport(True, False), CpuSupport(False, True)
    assert choose_precision("auto", none) == "fp32"
    assert choose_precision("auto", amx) == "bf16" and choose_precision("auto", avx) == "bf16"
    assert choose_precision("fp32", amx) == "fp32" and choose_precision("bf16", none) == "bf16"
    with pytest.raises(ValueError, match="fp16"):
        choose_precision("fp16", none)
    assert "no bf16 units" in none.describe() and amx.describe() == "AMX"


def test_scorer_on_a_cpu_without_bf16_units_runs_fp32(pile_crops) -> None:
    cfg = load_config().scoring  # precision auto
    scorer = NetworkScorer(cfg, str(shipped_weights(2)), support=CpuSupport(False, False))
    assert scorer.precision == "fp32" and " fp32," in scorer.engine
    forced = NetworkScorer(cfg, str(shipped_weights(2)), support=CpuSupport(True, False))
    assert forced.precision == "bf16" and "CPU: AMX" in forced.engine
    net, crops = pile_crops[2]
    np.testing.assert_allclose(scorer.probabilities(crops[:20])[:, -1], _reference(net, crops[:20]), atol=FP32_MAX_DP)


def test_the_run_config_names_the_precision_used() -> None:
    cfg = load_config().scoring
    resolved = resolve_precision(cfg)
    assert cfg.precision == "auto" and resolved.precision in ("fp32", "bf16")
    assert f" {resolved.precision}," in engine_description(resolved)
    assert engine_description(cfg.model_copy(update={"scorer": "antipodal"})) == "numpy (no network)"


@pytest.mark.parametrize("use_tnet", [True, False])
def test_engine_matches_a_model_with_batchnorm_statistics(use_tnet: bool) -> None:
    """Both architectures, 3 classes, BatchNorm statistics away from the identity, crop sizes that
    are not a multiple of anything, crops with and without repeats."""
    from cell.scoring.pointnet import PointNetGPD, gaussian_init

    torch.manual_seed(0)
    m = PointNetGPD(3, use_tnet)
    gaussian_init(m, 0)
    with torch.no_grad():
        for mod in m.modules():
            if isinstance(mod, torch.nn.BatchNorm1d):
                mod.weight.uniform_(0.5, 1.5)
                mod.bias.uniform_(-0.2, 0.2)
        if m.tnet is not None:
            m.tnet.head[-1].weight.normal_(0.0, 0.05)
        m.train()
        m(torch.randn(16, 200, 3) * 0.02)
    m.eval()
    rng = np.random.default_rng(2)
    crops = (rng.standard_normal((37, 300, 3)) * 0.02).astype(np.float32)
    crops[::2] = crops[::2, rng.integers(0, 60, 300)]  # every other crop: 60 points repeated
    with torch.inference_mode():
        ref = m(torch.from_numpy(crops))
    got = PointNetEngine(m, "fp32", rows=700).logits(crops)
    assert ref.std() > 1e-3
    torch.testing.assert_close(got, ref, rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("classes", [2, 3])
def test_logits_are_the_same_bits_on_any_number_of_threads(pile_crops, classes) -> None:
    """The engine computes each group of crops on one thread, so 1, 2 or 3 threads (a worker's
    share of the cores or the whole machine) give equal logits, bit for bit; torch's own threads,
    left at 2 by someone else, do not change that."""
    net, crops = pile_crops[classes]
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    one = PointNetEngine(net, "fp32", rows=2048, threads=1).logits(crops)
    try:
        for threads in (1, 2, 3):
            torch.set_num_threads(2)  # torch's two threads on a product gave other bits on these crops
            got = PointNetEngine(net, "fp32", rows=2048, threads=threads).logits(crops)
            assert torch.equal(got, one), f"{threads} threads: max |d logit| {float((got - one).abs().max()):.3g}"
            assert torch.get_num_threads() == 2  # given back as found
    finally:
        torch.set_num_threads(before)
    np.testing.assert_allclose(torch.softmax(one, 1)[:, -1].numpy(), _reference(net, crops), atol=FP32_MAX_DP)
    with pytest.raises(ValueError, match="threads"):
        PointNetEngine(net, "fp32", threads=0)


def test_the_scorer_keeps_to_the_process_thread_budget(monkeypatch) -> None:
    from cell.executor.threads import BUDGET_VAR

    cfg = load_config(overrides=["scoring.threads=2"]).scoring
    monkeypatch.setenv(BUDGET_VAR, "1")  # a worker given one core
    capped = NetworkScorer(cfg, str(shipped_weights(2)))
    assert capped.threads == 1 and capped._engine is not None and capped._engine.threads == 1
    monkeypatch.setenv(BUDGET_VAR, "4")
    assert NetworkScorer(cfg, str(shipped_weights(2))).threads == 2  # never more than asked
