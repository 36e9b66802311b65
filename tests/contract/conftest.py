"""The HAL contract suite: generic checks every backend must pass, written against ``robots.hal``.

Backends under test: ``$CELL_CONTRACT_BACKENDS`` (comma-separated entry-point names, default
``pybullet``), each built from ``$CELL_CONTRACT_CONFIG`` (a TOML file) when set. On hardware the
suite moves the last wrist joint by up to 0.3 rad and opens/closes the empty gripper: clear the cell
first. Each move is timed from the arm's specs (velocity and acceleration limits, so the config's
speed_scaling): 1-3 s at full speed, longer on a cell set slower.
"""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest
from fakes.rigs import FaultRig, SimRig

from cell.config import load_config
from robots.hal import CellHardware
from robots.registry import make_cell
from robots.sim.backend import SimCell

BACKENDS = [b.strip() for b in os.environ.get("CELL_CONTRACT_BACKENDS", "pybullet").split(",") if b.strip()]


@pytest.fixture(scope="module", params=BACKENDS)
def hw(request: pytest.FixtureRequest) -> Iterator[CellHardware]:
    cfg = load_config(os.environ.get("CELL_CONTRACT_CONFIG"), [f'backend="{request.param}"'])
    cell = make_cell(cfg)
    try:
        yield cell
    finally:
        cell.close()


@pytest.fixture
def rig(hw: CellHardware) -> FaultRig:
    """How to cause faults on this backend; the checks that need one skip where there is none."""
    if isinstance(hw, SimCell):
        return SimRig(hw.world)
    pytest.skip(f"{hw.backend_name}: no fault rig (a real cell has no button for a protective stop)")
