"""Shared fixtures. Tests use real PyBullet (DIRECT), open3d, fcl, pinocchio, toppra, torch, rerun."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def ycb_dir() -> Path | None:
    """The YCB objects for development tests: $CELL_YCB_DIR or <repo>/../shared/ycb."""
    env = os.environ.get("CELL_YCB_DIR")
    candidates = [Path(env)] if env else []
    candidates.append(REPO.parent / "shared" / "ycb")
    for c in candidates:
        if c.is_dir() and any(c.glob("*.urdf")):
            return c
    return None


@pytest.fixture(scope="session")
def ycb_path() -> Path:
    p = ycb_dir()
    if p is None:
        pytest.skip("YCB objects not found (set CELL_YCB_DIR or provide ../shared/ycb)")
    return p


@pytest.fixture(scope="module")
def cell():  # type: ignore[no-untyped-def]
    """A default simulated cell, shared by the tests of one module (restore between tests)."""
    from cell.config import CellConfig
    from robots.sim.backend import make_backend

    c = make_backend(CellConfig())
    yield c
    c.close()


@pytest.fixture(scope="module")
def kin(cell):  # type: ignore[no-untyped-def]
    """Kinematics of that cell's robot, placed where the simulator put it."""
    from cell.planning.kinematics import Kinematics

    return Kinematics(T_world_base=cell.world.T_world_base)


def pytest_collection_modifyitems(config, items):  # type: ignore[no-untyped-def]
    """A test that needs the YCB folder must say so with the ``ycb`` marker."""
    uses = [i for i in items if "ycb_path" in getattr(i, "fixturenames", ())]
    missing = [i.nodeid for i in uses if not i.get_closest_marker("ycb")]
    if missing:
        raise pytest.UsageError(f"tests use ycb_path without @pytest.mark.ycb: {missing}")
