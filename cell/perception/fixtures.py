"""What the camera may see inside its work-area crop that is not an object to grasp: the bin (and
what it holds) and the robot itself. The planning scene has both already (boxes, the robot model),
and their points in the object cloud became "targets" or joined the real one: a bin wall made every
lift collide with the bin's floor wherever a lab's bin stood within the crop."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from robots.types import FloatArray


class Region(Protocol):
    def contains(self, points: FloatArray) -> np.ndarray: ...


@dataclass(frozen=True)
class AxisBox:
    """A world-axis-aligned box, (lower corner, upper corner)."""

    lo: FloatArray
    hi: FloatArray

    def contains(self, points: FloatArray) -> np.ndarray:
        return np.all((points >= self.lo) & (points <= self.hi), axis=1)


def bin_box(world: object, margin: float) -> AxisBox:
    """The bin's footprint grown by ``margin``, from its floor up without end: what stands in the
    bin above its rim (a tall object dropped in, a heap) is the bin's too, not a target."""
    cx, cy, cz = (float(v) for v in world.bin_center)  # type: ignore[attr-defined]
    sx, sy, _ = (float(v) for v in world.bin_size)  # type: ignore[attr-defined]
    lo = np.array([cx - sx / 2 - margin, cy - sy / 2 - margin, cz - margin])
    hi = np.array([cx + sx / 2 + margin, cy + sy / 2 + margin, np.inf])
    return AxisBox(lo, hi)


def cell_fixtures(config: object) -> tuple[Region, ...]:
    """The bin's box, whose points perception takes out (``perception.remove_fixtures``,
    ``fixture_margin``)."""
    p = config.perception  # type: ignore[attr-defined]
    if not p.remove_fixtures:
        return ()
    return (bin_box(config.world, float(p.fixture_margin)),)  # type: ignore[attr-defined]


def outside(points: FloatArray, regions: Sequence[Region]) -> np.ndarray:
    """Mask of the points inside none of the regions."""
    keep = np.ones(len(points), dtype=bool)
    for r in regions:
        keep &= ~r.contains(points)
    return keep
