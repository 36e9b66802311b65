"""The cell's fixed furniture the camera may see inside its work-area crop: the bin (and what it
holds). Its points are not objects to grasp: the planning scene has the bin as boxes already, and a
bin wall in the object cloud became a "target" (or joined the real one, so its lift was planned
into the bin's floor) wherever a lab's bin stood within the crop."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from robots.types import FloatArray

Box = tuple[FloatArray, FloatArray]  # (lower corner, upper corner), world frame


def bin_box(world: object, margin: float) -> Box:
    """The bin's outer box (floor to rim top), grown by ``margin`` on every side."""
    cx, cy, cz = (float(v) for v in world.bin_center)  # type: ignore[attr-defined]
    sx, sy, sz = (float(v) for v in world.bin_size)  # type: ignore[attr-defined]
    lo = np.array([cx - sx / 2, cy - sy / 2, cz]) - margin
    hi = np.array([cx + sx / 2, cy + sy / 2, cz + sz]) + margin
    return lo, hi


def cell_fixtures(config: object) -> tuple[Box, ...]:
    """The boxes whose points perception takes out (``perception.remove_fixtures``, ``fixture_margin``)."""
    p = config.perception  # type: ignore[attr-defined]
    if not p.remove_fixtures:
        return ()
    return (bin_box(config.world, float(p.fixture_margin)),)  # type: ignore[attr-defined]


def outside(points: FloatArray, boxes: Sequence[Box]) -> np.ndarray:
    """Mask of the points inside none of the boxes."""
    keep = np.ones(len(points), dtype=bool)
    for lo, hi in boxes:
        keep &= ~np.all((points >= lo) & (points <= hi), axis=1)
    return keep
