"""Scoring: architecture sizes, folded inference = training model, weights files, scorers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from cell.config.scoring import ScoringConfig
from cell.scoring import make_scorer
from cell.scoring.gpd import GPDNet, grasp_image
from cell.scoring.inference import FoldedPointNet
from cell.scoring.pointnet import PointNetGPD, count_parameters, gaussian_init
from cell.scoring.weights import WeightsError, load_weights, save_weights, shipped_weights
from cell.training.synthetic import synthetic_crop
from cell.types import Grasp, PointCloud


def _lin(a: int, b: int) -> int:
    return a * b + b


def _bn(c: int) -> int:
    return 2 * c


def test_pointnet_parameter_count_matches_architecture() -> None:
    mlp = _lin(3, 64) + _lin(64, 128) + _lin(128, 1024) + _bn(64) + _bn(128) + _bn(1024)
    fc = _lin(1024, 512) + _lin(512, 256) + _bn(512) + _bn(256)
    tnet = mlp + fc + _lin(256, 9)
    for c in (2, 3):
        assert count_parameters(PointNetGPD(c)) == tnet + mlp + fc + _lin(256, c)
        assert count_parameters(PointNetGPD(c, use_tnet=False)) == mlp + fc + _lin(256, c)
    assert count_parameters(PointNetGPD(2)) == 1_604_363  # the paper's "about 1.6 M"


def test_gpd_parameter_counts() -> None:
    for ch in (3, 12):
        expected = ch * 25 * 20 + 20 + 20 * 25 * 50 + 50 + _lin(50 * 12 * 12, 500) + _lin(500, 2)
        assert count_parameters(GPDNet(ch, 2)) == expected
        assert count_parameters(GPDNet(ch, 2, dropout=True)) == expected
    assert round(count_parameters(GPDNet(3, 2)) / 1e6, 2) == 3.63


def _trained_like(use_tnet: bool, classes: int = 2) -> PointNetGPD:
    """A model with non-trivial BatchNorm statistics and T-Net output (as after training)."""
    torch.manual_seed(0)
    m = PointNetGPD(classes, use_tnet)
    gaussian_init(m, 0)
    with torch.no_grad():
        for mod in m.modules():
            if isinstance(mod, torch.nn.BatchNorm1d):
                mod.weight.uniform_(0.5, 1.5)
                mod.bias.uniform_(-0.2, 0.2)
        if m.tnet is not None:
            m.tnet.head[-1].weight.normal_(0.0, 0.05)
        m.train()
        for _ in range(3):
            m(torch.randn(16, 200, 3) * 0.02)
    return m.eval()


@pytest.mark.parametrize("use_tnet", [True, False])
def test_folded_model_matches_training_model(use_tnet: bool) -> None:
    m = _trained_like(use_tnet)
    x = torch.randn(37, 300, 3) * 0.02  # not a multiple of the chunk size
    with torch.inference_mode():
        ref = m(x)
    got = FoldedPointNet(m, batch_size=16).logits(x)
    assert ref.shape == got.shape == (37, 2)
    assert ref.std() > 1e-3  # outputs differ between inputs, so the comparison means something
    torch.testing.assert_close(got, ref, rtol=1e-4, atol=1e-4)


def test_weights_round_trip(tmp_path: Path) -> None:
    m = _trained_like(True, classes=3)
    f = tmp_path / "w.pt"
    save_weights(f, m, {"model": "pointnetgpd", "classes": 3, "points": 300, "thresholds": {"a": 1.0}})
    m2, meta = load_weights(f, classes=3, points=300)
    assert meta["classes"] == 3 and meta["points"] == 300 and meta["thresholds"] == {"a": 1.0}
    x = torch.randn(5, 300, 3) * 0.02
    with torch.inference_mode():
        torch.testing.assert_close(m2(x), m(x))


def test_bad_weight_files_give_clear_errors(tmp_path: Path) -> None:
    m = _trained_like(False)
    good = tmp_path / "good.pt"
    save_weights(good, m, {"model": "pointnet-notnet", "classes": 2, "points": 500})

    with pytest.raises(WeightsError, match=r"missing\.pt does not exist"):
        load_weights(tmp_path / "missing.pt")

    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(good.read_bytes()[:2000])
    with pytest.raises(WeightsError, match=r"truncated\.pt is corrupt"):
        load_weights(truncated)

    other = tmp_path / "plain_state_dict.pt"
    torch.save(m.state_dict(), other)
    with pytest.raises(WeightsError, match=r"plain_state_dict\.pt is not a cell weights file"):
        load_weights(other)

    with pytest.raises(WeightsError, match=r"good\.pt is a 2-class model, 3 classes"):
        load_weights(good, classes=3)
    with pytest.raises(WeightsError, match=r"good\.pt expects 500 points per crop, got 1000"):
        load_weights(good, points=1000)

    lying = tmp_path / "lying.pt"  # metadata says 3 classes, tensors are for 2
    save_weights(lying, m, {"model": "pointnet-notnet", "classes": 3, "points": 500})
    with pytest.raises(WeightsError, match=r"lying\.pt does not fit a 3-class pointnet-notnet"):
        load_weights(lying)


def _grasp(points: np.ndarray | None) -> Grasp:
    return Grasp(T_world_grasp=np.eye(4), width=0.085, points_in_hand=points)


@pytest.mark.parametrize(("precision", "atol"), [("fp32", 1e-5), ("bf16", 1e-2)])
def test_network_scorer_via_make_scorer(tmp_path: Path, precision: str, atol: float) -> None:
    """Both precisions, whatever this CPU's ``auto`` picks (bf16 emulated where it has no bf16 units)."""
    m = _trained_like(True)
    f = tmp_path / "p.pt"
    save_weights(f, m, {"model": "pointnetgpd", "classes": 2, "points": 128})
    rng = np.random.default_rng(0)
    crops = [synthetic_crop(rng, 0.1, 300), synthetic_crop(rng, 0.9, 60), np.zeros((0, 3))]
    cloud_pts = synthetic_crop(rng, 0.2, 400).astype(np.float64)  # cloud in world = grasp frame here
    grasps = [_grasp(c) for c in crops] + [_grasp(None)]
    scorer = make_scorer("pointnetgpd", ScoringConfig(weights=str(f), threads=1, precision=precision))
    q = scorer(grasps, PointCloud(points=cloud_pts))
    assert q.shape == (4,) and np.all((q >= 0) & (q <= 1))
    assert q[2] == 0.0  # nothing between the fingers
    assert q[3] > 0.0  # cropped from the cloud
    # same outputs as the training model on the same resampled crops
    batch, valid = scorer.crops(grasps, PointCloud(points=cloud_pts))  # type: ignore[attr-defined]
    with torch.inference_mode():
        ref = torch.softmax(m(torch.from_numpy(batch[valid])), 1)[:, 1].numpy()
    np.testing.assert_allclose(q[valid], ref, rtol=1e-4 if precision == "fp32" else 0.0, atol=atol)
    np.testing.assert_array_equal(scorer(grasps, PointCloud(points=cloud_pts)), q)  # deterministic

    with pytest.raises(WeightsError, match="gpd scorer needs gpd3/gpd12"):
        make_scorer("gpd", ScoringConfig(weights=str(f)))


def test_gpd_scorer_and_images(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    crop = synthetic_crop(rng, 0.0, 400)
    img12, img3 = grasp_image(crop, 12), grasp_image(crop, 3)
    assert img12.shape == (12, 60, 60) and img3.shape == (3, 60, 60)
    assert 0 < (img12[0] > 0).mean() < 1 and img12[0].max() == pytest.approx(1.0)
    # two walls perpendicular to the closing axis: normals mostly along y
    occ = img12[0] > 0
    assert np.abs(img12[2][occ]).mean() > 0.8
    net = GPDNet(12, 3, dropout=True).eval()
    f = tmp_path / "g.pt"
    save_weights(f, net, {"model": "gpd12", "classes": 3, "points": 400, "dropout": True})
    cfg = ScoringConfig(weights=str(f), threads=1, classes=3)
    q = make_scorer("gpd", cfg)([_grasp(crop)], PointCloud(np.zeros((0, 3))))
    assert q.shape == (1,) and 0.0 <= q[0] <= 1.0


def test_antipodal_prefers_parallel_walls() -> None:
    rng = np.random.default_rng(2)
    s = make_scorer("antipodal", ScoringConfig())
    parallel = [_grasp(synthetic_crop(rng, 0.0, 300)) for _ in range(5)]
    tilted = [_grasp(synthetic_crop(rng, 0.9, 300)) for _ in range(5)]
    qp = s(parallel, PointCloud(np.zeros((0, 3))))
    qt = s(tilted, PointCloud(np.zeros((0, 3))))
    assert np.all((qp >= 0) & (qp <= 1)) and np.all((qt >= 0) & (qt <= 1))
    assert qp.min() > qt.max()
    assert s([_grasp(np.zeros((0, 3)))], PointCloud(np.zeros((0, 3))))[0] == 0.0


def test_random_scorer_is_seeded() -> None:
    grasps = [_grasp(None) for _ in range(10)]
    cloud = PointCloud(np.zeros((0, 3)))
    a = make_scorer("random", ScoringConfig(scorer="random", seed=3))(grasps, cloud)
    b = make_scorer("random", ScoringConfig(scorer="random", seed=3))(grasps, cloud)
    c = make_scorer("random", ScoringConfig(scorer="random", seed=4))(grasps, cloud)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c) and np.all((a >= 0) & (a <= 1))
    with pytest.raises(ValueError, match="unknown scorer 'nope'"):
        make_scorer("nope", ScoringConfig())


@pytest.mark.parametrize(
    ("name", "model", "classes"),
    [("pointnetgpd", "pointnetgpd", 2), ("pointnetgpd", "pointnetgpd", 3), ("gpd", "gpd12", 2), ("gpd", "gpd12", 3)],
)
def test_default_scorers_use_shipped_weights(name: str, model: str, classes: int) -> None:
    try:
        path = shipped_weights(classes, model=model)
    except WeightsError as exc:
        assert "no shipped" in str(exc)
        with pytest.raises(WeightsError, match="no shipped"):
            make_scorer(name, ScoringConfig(classes=classes))
        return
    scorer = make_scorer(name, ScoringConfig(classes=classes, threads=1))
    assert scorer.meta["classes"] == classes  # type: ignore[attr-defined]
    assert path.stat().st_size < 20e6
    rng = np.random.default_rng(0)
    q = scorer([_grasp(synthetic_crop(rng, 0.1, 300))], PointCloud(np.zeros((0, 3))))
    assert 0.0 <= q[0] <= 1.0


# The shipped weights' class probabilities on five seeded synthetic crops (walls tilted 0 .. 1.2 rad),
# from the plain PyTorch model: a changed file, a wrong output column or a broken preprocessing shows
# here. (Retrained weights: recompute these and say so in the commit.)
PINNED = {
    ("pointnetgpd", 2): [
        [0.00441, 0.99559],
        [0.02263, 0.97737],
        [0.9573, 0.0427],
        [0.98515, 0.01485],
        [0.19367, 0.80633],
    ],
    ("pointnetgpd", 3): [
        [0.00213, 0.01206, 0.98581],
        [0.01631, 0.03109, 0.9526],
        [0.48488, 0.3761, 0.13903],
        [0.66215, 0.1888, 0.14904],
        [0.01746, 0.0551, 0.92744],
    ],
    ("gpd12", 2): [[0.00018, 0.99982], [0.01722, 0.98278], [0.9738, 0.0262], [0.98141, 0.01859], [0.98262, 0.01738]],
}


@pytest.mark.parametrize(("model", "classes"), sorted(PINNED))
def test_shipped_weights_give_their_pinned_scores(model: str, classes: int) -> None:
    from cell.training.data import to_input

    rng = np.random.default_rng(7)
    crops = np.stack([synthetic_crop(rng, th, 256) for th in (0.0, 0.3, 0.6, 0.9, 1.2)]).astype(np.float32)
    net, meta = load_weights(shipped_weights(classes, model=model))
    with torch.inference_mode():
        p = torch.softmax(net(to_input(crops, meta["model"])), dim=1).numpy()
    np.testing.assert_allclose(p, PINNED[(model, classes)], atol=2e-4)
    # the scorer (its own inference path) gives the last class's probability of the same crops, in
    # both precisions whatever this CPU's `auto` picks (bf16 is emulated where the CPU lacks bf16
    # units): fp32 to the pinned rounding; bf16 measured 9e-4 (2-class) and 2.2e-3 (3-class) off on
    # AVX512-BF16 (AMD Zen4)
    name = "gpd" if model == "gpd12" else "pointnetgpd"
    want = np.asarray(PINNED[(model, classes)])[:, -1]
    for precision, atol in (("fp32", 2e-4), ("bf16", 1e-2)):
        scorer = make_scorer(name, ScoringConfig(classes=classes, threads=1, precision=precision))
        q = scorer([_grasp(c) for c in crops], PointCloud(np.zeros((0, 3))))
        np.testing.assert_allclose(q, want, atol=atol, err_msg=f"{name} scorer in {precision}")


@pytest.mark.parametrize("classes", [2, 3])
def test_the_full_split_weights_load_and_score(classes: int) -> None:
    # the models trained on the whole regenerated dataset (cell/scoring/weights/README.md), chosen
    # with scoring.weights; not the default until the clutter tables are re-run with them
    from cell.scoring.weights import SHIPPED_DIR

    path = SHIPPED_DIR / f"pointnetgpd_{classes}class_full.pt"
    net, meta = load_weights(path)
    assert meta["classes"] == classes and meta["points"] == 256 and meta["model"] == "pointnetgpd"
    scorer = make_scorer("pointnetgpd", ScoringConfig(classes=classes, threads=1, weights=str(path)))
    rng = np.random.default_rng(0)
    q = scorer([_grasp(synthetic_crop(rng, th, 300)) for th in (0.0, 1.2)], PointCloud(np.zeros((0, 3))))
    assert np.all((q >= 0.0) & (q <= 1.0))
