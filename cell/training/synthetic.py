"""A small synthetic grasp dataset in the documented format, for tests and benchmarks.

Each crop is two walls between the fingers (grasp frame: x approach, y closing). The walls lean
by an angle theta about the z axis (a wedge); a wedge grips without slipping when the friction
coefficient is at least tan(theta), so the label follows the paper's rule with
gamma = the lowest level of the friction sweep >= tan(theta), Q_fc = 1 / gamma. The "single
view" row of a grasp keeps one wall and a third of the other (what one camera sees).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from cell.grasping.hand import ROBOTIQ_2F85, HandGeometry

GAMMAS = (0.4, 0.45, 0.5, 0.8, 1.2, 1.6, 2.0)


def _wall(rng: np.random.Generator, n: int, y0: float, theta: float, hand: HandGeometry) -> np.ndarray:
    x = rng.uniform(0.0, hand.finger_length, n)
    z = rng.uniform(-0.5 * hand.finger_width, 0.5 * hand.finger_width, n)
    y = y0 + np.tan(theta) * (x - 0.5 * hand.finger_length)  # leaning about z
    return np.stack([x, y, z], axis=1)


def synthetic_crop(
    rng: np.random.Generator,
    theta: float,
    points: int,
    hand: HandGeometry = ROBOTIQ_2F85,
    single: bool = False,
    noise: float = 0.0005,
) -> np.ndarray:
    half = rng.uniform(0.008, 0.025)
    shift = rng.uniform(-0.006, 0.006)
    sign = rng.choice([-1.0, 1.0])
    n_left = points // 2
    left = _wall(rng, n_left, shift - half, sign * theta, hand)
    right = _wall(rng, points - n_left, shift + half, -sign * theta, hand)
    if single:
        right = right[: max(1, len(right) // 3)]
    pts = np.concatenate([left, right])
    pts += rng.normal(0.0, noise, pts.shape)
    m = np.abs(pts[:, 1]) <= 0.5 * hand.max_width
    pts = pts[m]
    idx = rng.choice(len(pts), points, replace=len(pts) < points)
    return pts[idx].astype(np.float32)


def synthetic_quality(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(gamma, q_fc) of wedges leaning by theta: lowest sweep level >= tan(theta)."""
    t = np.tan(np.abs(theta))
    levels = np.array(GAMMAS)
    pos = np.searchsorted(levels, t - 1e-9)
    gamma = np.where(pos < len(levels), levels[np.minimum(pos, len(levels) - 1)], np.inf)
    q_fc = np.where(np.isfinite(gamma), 1.0 / gamma, 0.0)
    return gamma.astype(np.float32), q_fc.astype(np.float32)


def write_synthetic_dataset(
    out: str | Path,
    grasps_per_object: int = 60,
    objects: int = 6,
    points: int = 256,
    test_objects: int = 2,
    seed: int = 0,
) -> Path:
    """Write a dataset folder (manifest + shards, via cell.dataset.store) and return its path."""
    from cell.config.dataset import LabelThresholds
    from cell.dataset.store import FORMAT_VERSION, write_json_atomic, write_shard

    root = Path(out)
    root.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    obj_rows, shards = [], []
    for o in range(objects):
        split = "test" if o >= objects - test_objects else "train"
        obj_rows.append({"name": f"wedges_{o}", "library": "synthetic", "split": split, "status": "ok", "reason": None})
        # theta spread so that every Q_fc level appears (tan(theta) up to ~2.2)
        theta = np.arctan(rng.uniform(0.0, 2.2, grasps_per_object))
        gamma, q_fc = synthetic_quality(theta)
        q_gws = (0.1 * np.cos(theta)).astype(np.float32)
        rows = {k: [] for k in ("crops", "view_kind", "grasp_index", "view_index")}
        for g in range(grasps_per_object):
            for kind in (0, 1):
                rows["crops"].append(synthetic_crop(rng, float(theta[g]), points, single=kind == 0))
                rows["view_kind"].append(kind)
                rows["grasp_index"].append(g)
                rows["view_index"].append(0 if kind == 0 else -1)
        rep = np.repeat(np.arange(grasps_per_object), 2)
        m = len(rep)
        arrays = {
            "crops": np.stack(rows["crops"]).astype(np.float32),
            "q_fc": q_fc[rep],
            "q_gws": q_gws[rep],
            "quality": (q_fc + 0.01 * q_gws)[rep].astype(np.float32),
            "gamma": gamma[rep],
            "object_index": np.full(m, o, np.int32),
            "grasp_index": np.asarray(rows["grasp_index"], np.int32),
            "view_index": np.asarray(rows["view_index"], np.int16),
            "view_kind": np.asarray(rows["view_kind"], np.uint8),
            "grasp_pose": np.tile(np.eye(4, dtype=np.float32), (m, 1, 1)),
            "width": np.full(m, 0.085, np.float32),
        }
        info = write_shard(root, arrays)
        shards.append({**info.as_dict(), "split": split})
    manifest = {
        "format_version": FORMAT_VERSION,
        "config": {"n_points": points, "generator": "cell.training.synthetic"},
        "seed": seed,
        "objects": obj_rows,
        "shards": shards,
        "counts": {},
        "thresholds": json.loads(LabelThresholds().model_dump_json()),
        "software": {},
        "skipped": [],
    }
    write_json_atomic(root / "manifest.json", manifest)
    return root
