"""Grasp scorers behind one interface: ``scorer(grasps, cloud) -> quality per grasp in [0, 1]``.

- ``pointnetgpd``: the network; quality = probability of the best (highest-quality) class.
- ``gpd``: the GPD CNN baseline on grasp images (12-channel 2-class weights are shipped).
- ``antipodal``: a geometric heuristic, no learning: normals of the points nearest each finger
  aligned with the closing axis, the crop centred between the fingers.
- ``random``: uniform, seeded.

A grasp's crop is ``grasp.points_in_hand`` (grasp frame) when set, else it is cut from the cloud
with THE crop function (``cell.grasping.crop``), so scoring sees what the dataset saw.
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np
import torch

from cell.config.scoring import ScoringConfig
from cell.grasping.crop import closing_area_mask, resample, to_grasp_frame
from cell.grasping.hand import ROBOTIQ_2F85, HandGeometry
from cell.scoring.inference import CpuSupport, choose_precision, cpu_support
from cell.types import Grasp, PointCloud

SCORER_NAMES = ("pointnetgpd", "gpd", "antipodal", "random")


@runtime_checkable
class Scorer(Protocol):
    name: str

    def __call__(self, grasps: list[Grasp], cloud: PointCloud) -> np.ndarray: ...


def grasp_crop_points(grasp: Grasp, cloud: PointCloud, hand: HandGeometry) -> np.ndarray:
    if grasp.points_in_hand is not None:
        return np.asarray(grasp.points_in_hand, dtype=np.float64).reshape(-1, 3)
    pg = to_grasp_frame(cloud.points, grasp.T_world_grasp)
    return pg[closing_area_mask(pg, hand)]


class NetworkScorer:
    """PointNetGPD (folded, fast path) or GPD (CNN on grasp images) from a weights file."""

    def __init__(
        self, cfg: ScoringConfig, weights: str, expect_model: str | None = None, *, support: CpuSupport | None = None
    ) -> None:
        """``support``: the CPU's bf16 units (default: detected now; tests force a fallback)."""
        from cell.executor.threads import capped
        from cell.scoring.inference import PointNetEngine, set_threads
        from cell.scoring.weights import load_weights

        net, meta = load_weights(weights, classes=cfg.classes, points=cfg.points or None)
        if expect_model == "gpd" and meta["model"] not in ("gpd3", "gpd12"):
            from cell.scoring.weights import WeightsError

            raise WeightsError(f"weights file {weights} holds a {meta['model']} model, the gpd scorer needs gpd3/gpd12")
        if expect_model == "pointnetgpd" and meta["model"] not in ("pointnetgpd", "pointnet-notnet"):
            from cell.scoring.weights import WeightsError

            raise WeightsError(f"weights file {weights} holds a {meta['model']} model, not a PointNet")
        self.name = meta["model"]
        self.meta = meta
        self.weights = weights
        self.cfg = cfg
        self.points = int(meta["points"])
        self.classes = int(meta["classes"])
        self.hand = ROBOTIQ_2F85
        self._net = net
        self._engine: PointNetEngine | None = None
        self.engine = "torch fp32 (GPD CNN on grasp images)"
        self.precision = "fp32"
        self.threads = capped(cfg.threads)  # at most the process's budget (a worker's share of the cores)
        if meta["model"].startswith("pointnet"):
            support = cpu_support() if support is None else support
            self.precision = choose_precision(cfg.precision, support)
            rows = cfg.batch_size * self.points
            self._engine = PointNetEngine(net, self.precision, rows=rows, threads=self.threads)  # type: ignore[arg-type]
            self.engine = pointnet_engine_name(self.precision, support, cfg if self.cascades else None)
        else:
            set_threads(self.threads)  # the GPD CNN runs on torch's own threads

    def crops(self, grasps: list[Grasp], cloud: PointCloud) -> tuple[np.ndarray, np.ndarray]:
        """(crops (B, points, 3) float32, valid mask) with a fresh seeded resampling per call."""
        crops, valid, _ = self._crops(grasps, cloud)
        return crops, valid

    def _crops(self, grasps: list[Grasp], cloud: PointCloud) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``crops``, and how many leading rows of each crop are distinct points (``resample``
        puts a small crop's own points first, then repeats)."""
        rng = np.random.default_rng(self.cfg.seed)
        out = np.zeros((len(grasps), self.points, 3), dtype=np.float32)
        valid = np.zeros(len(grasps), dtype=bool)
        distinct = np.zeros(len(grasps), dtype=np.int64)
        for i, g in enumerate(grasps):
            pts = grasp_crop_points(g, cloud, self.hand)
            if len(pts) >= self.cfg.min_points:
                out[i] = resample(pts, self.points, rng)
                valid[i] = True
                distinct[i] = min(len(pts), self.points)
        return out, valid, distinct

    def probabilities(self, crops: np.ndarray) -> np.ndarray:
        if self._engine is not None:
            return self._engine.probabilities(crops).numpy()
        from cell.scoring.gpd import grasp_images

        chans = 3 if self.meta["model"] == "gpd3" else 12
        outs = []
        with torch.inference_mode():
            for i in range(0, len(crops), self.cfg.batch_size):
                imgs = torch.from_numpy(grasp_images(crops[i : i + self.cfg.batch_size], chans, self.hand))
                outs.append(torch.softmax(self._net(imgs), dim=1).numpy())
        return np.concatenate(outs) if outs else np.zeros((0, self.classes), dtype=np.float32)

    def __call__(self, grasps: list[Grasp], cloud: PointCloud) -> np.ndarray:
        crops, valid, distinct = self._crops(grasps, cloud)
        q = np.zeros(len(grasps), dtype=np.float64)
        if valid.any():
            q[valid] = self._quality(crops[valid], distinct[valid])
        return np.clip(q, 0.0, 1.0)

    @property
    def cascades(self) -> bool:
        return self._engine is not None and 0 < self.cfg.cascade_points < self.points

    def _quality(self, crops: np.ndarray, distinct: np.ndarray) -> np.ndarray:
        """Probability of the highest-quality class (the last). Cascading: a first pass on
        ``cascade_points`` random distinct points of each crop ranks all; the best ``cascade_keep``
        get the full crop. One left out keeps its first-pass estimate, capped just below the lowest
        full-pass score: every fully scored candidate ranks before it."""
        keep = self.cfg.cascade_keep
        if not self.cascades or len(crops) <= keep:
            return self.probabilities(crops)[:, -1].astype(np.float64)
        rng = np.random.default_rng(self.cfg.seed + 1)
        key = rng.random(crops.shape[:2])
        key[np.arange(self.points)[None, :] >= distinct[:, None]] = np.inf  # repeats only after the distinct ones
        pick = np.argsort(key, axis=1)[:, : self.cfg.cascade_points]
        first = self.probabilities(np.take_along_axis(crops, pick[:, :, None], axis=1))[:, -1].astype(np.float64)
        best = np.argsort(-first, kind="stable")[:keep]
        full = self.probabilities(crops[best])[:, -1].astype(np.float64)
        q = np.minimum(first, float(full.min())) * (1.0 - 1e-6)
        q[best] = full
        return q


class AntipodalScorer:
    """Heuristic: both finger contacts see surface normals along the closing axis, and the crop
    sits centred in the hand. quality = sqrt(a_left * a_right) * (0.5 + 0.25 c_y + 0.25 c_z)."""

    name = "antipodal"

    def __init__(self, cfg: ScoringConfig, hand: HandGeometry = ROBOTIQ_2F85, band: float = 0.003) -> None:
        self.cfg = cfg
        self.hand = hand
        self.band = band

    def _crop_with_normals(self, g: Grasp, cloud: PointCloud) -> tuple[np.ndarray, np.ndarray]:
        if cloud.normals is not None and len(cloud) > 0:
            pg = to_grasp_frame(cloud.points, g.T_world_grasp)
            m = closing_area_mask(pg, self.hand)
            if m.any() or g.points_in_hand is None:
                return pg[m], cloud.normals[m] @ g.T_world_grasp[:3, :3]
        from cell.scoring.gpd import crop_normals

        pts = grasp_crop_points(g, cloud, self.hand)
        return pts, crop_normals(pts)

    def score_one(self, pts: np.ndarray, normals: np.ndarray) -> float:
        if len(pts) < max(self.cfg.min_points, 3):
            return 0.0
        y = pts[:, 1]
        lo, hi = y.min(), y.max()
        left, right = y <= lo + self.band, y >= hi - self.band
        a_left = float(np.abs(normals[left, 1]).mean())
        a_right = float(np.abs(normals[right, 1]).mean())
        c_y = 1.0 - min(1.0, abs(0.5 * (lo + hi)) / (0.5 * self.hand.max_width))
        c_z = 1.0 - min(1.0, abs(float(pts[:, 2].mean())) / (0.5 * self.hand.finger_width))
        return float(np.sqrt(a_left * a_right) * (0.5 + 0.25 * c_y + 0.25 * c_z))

    def __call__(self, grasps: list[Grasp], cloud: PointCloud) -> np.ndarray:
        q = np.array([self.score_one(*self._crop_with_normals(g, cloud)) for g in grasps], dtype=np.float64)
        return np.clip(q, 0.0, 1.0)


class RandomScorer:
    name = "random"

    def __init__(self, cfg: ScoringConfig) -> None:
        self._rng = np.random.default_rng(cfg.seed)

    def __call__(self, grasps: list[Grasp], cloud: PointCloud) -> np.ndarray:
        return self._rng.uniform(0.0, 1.0, size=len(grasps))


def pointnet_engine_name(precision: str, support: CpuSupport, cfg: ScoringConfig | None = None) -> str:
    passes = ""
    if cfg is not None and cfg.cascade_points:
        passes = (
            f", a first pass on {cfg.cascade_points} points per crop (where the model takes more), then the "
            f"full crop for the best {cfg.cascade_keep}"
        )
    return f"torch {torch.__version__} {precision}, distinct crop points only{passes} (CPU: {support.describe()})"


def engine_description(cfg: ScoringConfig) -> str:
    """What computes the scores of ``cfg.scorer`` on this machine (for the run folder's summary)."""
    if cfg.scorer == "pointnetgpd":
        support = cpu_support()
        return pointnet_engine_name(choose_precision(cfg.precision, support), support, cfg)
    if cfg.scorer == "gpd":
        return "torch fp32 (GPD CNN on grasp images)"
    return "numpy (no network)"


def resolve_precision(cfg: ScoringConfig) -> ScoringConfig:
    """``precision = auto`` replaced by what this CPU gets, so that a run's config says it (and a
    resumed run on another machine computes the same way)."""
    return cfg.model_copy(update={"precision": choose_precision(cfg.precision, cpu_support())})


def weights_file(cfg: ScoringConfig) -> Path | None:
    """The weights file ``cfg.scorer`` reads (None for the scorers without a network)."""
    from cell.scoring.weights import shipped_weights

    if cfg.scorer == "pointnetgpd":
        return Path(cfg.weights or shipped_weights(cfg.classes))
    if cfg.scorer == "gpd":
        return Path(cfg.weights or shipped_weights(cfg.classes, model="gpd12"))
    return None


def make_scorer(name: str, cfg: ScoringConfig | None = None) -> Scorer:
    """A scorer by name. ``pointnetgpd`` and ``gpd`` with no ``cfg.weights`` use the shipped weights."""
    from cell.scoring.weights import shipped_weights

    cfg = cfg or ScoringConfig()
    if name == "pointnetgpd":
        weights = cfg.weights or str(shipped_weights(cfg.classes))
        return NetworkScorer(cfg, weights, expect_model="pointnetgpd")
    if name == "gpd":  # the baseline: GPD's 12-channel images and CNN, shipped for 2 classes
        weights = cfg.weights or str(shipped_weights(cfg.classes, model="gpd12"))
        return NetworkScorer(cfg, weights, expect_model="gpd")
    if name == "antipodal":
        return AntipodalScorer(cfg)
    if name == "random":
        return RandomScorer(cfg)
    raise ValueError(f"unknown scorer {name!r} (expected one of {', '.join(SCORER_NAMES)})")
