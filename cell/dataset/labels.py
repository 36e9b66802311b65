"""Class labels from the continuous quality Q = Q_fc + beta * Q_gws (paper Section V-A)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cell.config.dataset import LabelThresholds


def labels(quality: ArrayLike, classes: int = 2, thresholds: LabelThresholds | None = None) -> NDArray[np.int64]:
    """Integer class per grasp: 2-class 1 = positive (quality > 1/0.6 by default);
    3-class 2 = best (> 1/0.5), 1 = middle (> 1/1.2), 0 = rest.

    Comparisons are strict, as in the paper: a grasp with Q_fc exactly at a threshold level
    (gamma = 0.5 or 1.2) crosses it only through its (positive) Q_gws share.
    """
    th = thresholds or LabelThresholds()
    q = np.asarray(quality, dtype=np.float64)
    if classes == 2:
        return (q > th.two_class).astype(np.int64)
    if classes == 3:
        lo, hi = th.three_class
        return np.where(q > hi, 2, np.where(q > lo, 1, 0)).astype(np.int64)
    raise ValueError(f"classes must be 2 or 3, got {classes}")
