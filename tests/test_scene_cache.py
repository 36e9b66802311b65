"""The supervisor's planning scene is built once per perception. It was keyed by ``id()`` of the
perception: once a result is freed, CPython gives its address to the next object of its size, and a
new perception at that address got the previous attempt's scene (planning against the last cloud)."""

from __future__ import annotations

import gc
from types import SimpleNamespace

import numpy as np

from cell.config import CellConfig
from cell.supervisor.stages import RealStages
from cell.types import PointCloud


def _perception(x: float) -> SimpleNamespace:
    pts = np.column_stack([np.full(200, x), np.linspace(-0.05, 0.05, 200), np.linspace(0.01, 0.1, 200)])
    cloud = PointCloud(points=pts)
    return SimpleNamespace(scene_cloud=cloud, cloud=cloud)


def test_a_new_perception_at_a_freed_ones_address_gets_its_own_scene() -> None:
    stages = RealStages(CellConfig(), hw=None, scorer=object())  # type: ignore[arg-type]
    ctx = SimpleNamespace(perception=_perception(0.5))
    first = stages.planning_scene(ctx)  # type: ignore[arg-type]
    assert stages.planning_scene(ctx) is first  # the same perception: built once
    freed = id(ctx.perception)
    ctx.perception = None
    gc.collect()
    # new results until one lands at the freed address, as CPython soon gives it out (with the fix
    # the stages hold the old result, so none can: then any new one shows the same)
    candidates = [_perception(0.6) for _ in range(50)]
    reused = [c for c in candidates if id(c) == freed]
    ctx.perception = (reused or candidates)[0]
    assert stages.planning_scene(ctx) is not first, f"a perception at the freed address {freed:#x} got its scene"
