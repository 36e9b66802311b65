"""The HAL contract suite: generic checks every backend must pass, written against ``robots.hal``.

Backends under test: ``$CELL_CONTRACT_BACKENDS`` (comma-separated entry-point names, default
``pybullet``), each built from ``$CELL_CONTRACT_CONFIG`` (a TOML file) when set. On hardware the
suite moves the last wrist joint by 0.1 rad and opens/closes the empty gripper: clear the cell first.
"""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest

from cell.config import load_config
from robots.hal import CellHardware
from robots.registry import make_cell

BACKENDS = [b.strip() for b in os.environ.get("CELL_CONTRACT_BACKENDS", "pybullet").split(",") if b.strip()]


@pytest.fixture(scope="module", params=BACKENDS)
def hw(request: pytest.FixtureRequest) -> Iterator[CellHardware]:
    cfg = load_config(os.environ.get("CELL_CONTRACT_CONFIG"), [f'backend="{request.param}"'])
    cell = make_cell(cfg)
    try:
        yield cell
    finally:
        cell.close()
