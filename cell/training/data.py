"""Training data: crops and labels from a dataset folder, point-count selection, augmentation."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from cell.grasping.hand import ROBOTIQ_2F85, HandGeometry

VIEWS = ("single", "full", "all")


@dataclass
class Split:
    crops: np.ndarray  # (M, P, 3) float32
    labels: np.ndarray  # (M,) int64
    object_index: np.ndarray

    def __len__(self) -> int:
        return len(self.labels)


def load_split(dataset: str | Path, split: str, views: str, classes: int) -> Split:
    from cell.dataset.store import load_crops

    cs = load_crops(dataset, split, views)  # type: ignore[arg-type]
    return Split(np.ascontiguousarray(cs.crops, dtype=np.float32), cs.labels(classes), cs.object_index)


def select_points(crops: np.ndarray, points: int, seed: int) -> np.ndarray:
    """``points`` of each crop's P points through one seeded permutation (P >= points), or
    repeats (P < points). Stored crops may list their original points first and repeats after,
    so taking a prefix would be biased: a permutation is not."""
    return np.ascontiguousarray(crops[:, point_indices(crops.shape[1], points, np.random.default_rng(seed))])


def point_indices(p: int, points: int, rng: np.random.Generator) -> np.ndarray:
    """``points`` indices into P stored points: a random subset, or all plus random repeats."""
    if p >= points:
        return rng.permutation(p)[:points]
    return np.concatenate([np.arange(p), rng.integers(0, p, points - p)])


def random_offsets(
    crops: np.ndarray, rng: np.random.Generator, hand: HandGeometry = ROBOTIQ_2F85, max_offset: float = 0.01
) -> np.ndarray:
    """The paper's augmentation: shift each crop by a random offset that keeps every point
    inside the closing area (capped at ``max_offset`` per axis)."""
    lo_box = np.array([0.0, -0.5 * hand.max_width, -0.5 * hand.finger_width])
    hi_box = np.array([hand.finger_length, 0.5 * hand.max_width, 0.5 * hand.finger_width])
    lo = np.maximum(lo_box - crops.min(axis=1), -max_offset)  # (M, 3)
    hi = np.minimum(hi_box - crops.max(axis=1), max_offset)
    ok = lo <= hi
    lo, hi = np.where(ok, lo, 0.0), np.where(ok, hi, 0.0)
    off = rng.uniform(size=lo.shape) * (hi - lo) + lo
    return (crops + off[:, None, :]).astype(np.float32)


def to_input(crops: np.ndarray, model_kind: str, hand: HandGeometry = ROBOTIQ_2F85) -> torch.Tensor:
    """Network input of a batch: the crops themselves, or GPD images for gpd3/gpd12."""
    if model_kind in ("gpd3", "gpd12"):
        from cell.scoring.gpd import grasp_images

        return torch.from_numpy(grasp_images(crops, int(model_kind[3:]), hand))
    return torch.from_numpy(np.ascontiguousarray(crops, dtype=np.float32))
