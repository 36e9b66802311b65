"""PERCEIVE uses only a frame of the scene as it is now (review 32b: the supervisor never looked at
``CameraFrame.timestamp``; a lab's camera backend handing back a frame buffered before the last
motion, or before the last grasp took an object, had the cell plan on a scene that no longer
existed). The simulated cell is real here; only the camera's misbehaviour is a fake.

Also: the HAL contract suite fails such a backend, naming the camera and the stamps."""

from __future__ import annotations

import importlib.util
import math
import re
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
from fakes.cameras import BufferedCamera, MisStampedCamera

from cell.config import CellConfig, load_config
from cell.experiment.sim.scenes import build_scene, scene_rng
from cell.supervisor.context import Context
from cell.supervisor.runner import RoundResult, Runner, default_behaviours
from cell.supervisor.stages import RealStages
from robots.sim.backend import SimCell, make_backend

_SUITE = Path(__file__).resolve().parent / "contract" / "test_hal_contract.py"


@pytest.fixture(scope="module")
def config() -> CellConfig:
    return load_config(
        overrides=['scene.protocol="pile"', "scene.objects=3", "scene.seed=7", "supervisor.area_clear_looks=1"]
    )


@pytest.fixture
def cell(config: CellConfig) -> Iterator[SimCell]:
    cell = make_backend(config)
    try:
        build_scene(cell.world, config.scene, scene_rng(7))
        yield cell
    finally:
        cell.close()


def _round(cell: SimCell, config: CellConfig) -> RoundResult:
    ctx = Context(hw=cell, config=config, stages=RealStages(config, cell), rng=np.random.default_rng(7))
    return Runner(default_behaviours()).run_round(ctx)


def _pile_then_taken(cell: SimCell, stale: int) -> BufferedCamera:
    """The camera keeps a frame of the pile; then every object is taken and the arm moves 1 s."""
    camera = BufferedCamera(cell.camera, stale)
    camera.capture()
    cell.world.clear_objects()
    cell.clock.sleep(1.0)
    cell.camera = camera
    return camera


def test_a_frame_from_before_the_objects_were_taken_is_refused_and_a_fresh_one_used(
    cell: SimCell, config: CellConfig
) -> None:
    """Before: PERCEIVE saw the 3 objects in the buffered frame and grasped where they had been."""
    camera = _pile_then_taken(cell, stale=1)
    res = _round(cell, config)
    first = res.transitions[0]
    assert (first.source, first.outcome, first.target) == ("PERCEIVE", "area_clear", "DONE"), first.reason
    assert "1 older frame(s) refused first" in first.reason and "before" in first.reason, first.reason
    assert camera.captures == 3 and not res.attempts  # the kept one, the stale one again, a fresh one


@pytest.mark.parametrize(
    ("stamp", "says"),
    [
        (lambda t: t - 1.0, r"s before .* \(an older scene\)"),
        (lambda t: math.nan, r"stamped nan \(not a time on the clock\)"),
        (lambda t: t + 5.0, r"5\.000 s after the clock's now"),
    ],
    ids=["old", "nan", "future"],
)
def test_a_camera_that_keeps_giving_unusable_stamps_is_a_fault_and_nothing_moves(
    cell: SimCell, config: CellConfig, stamp: Callable[[float], float], says: str
) -> None:
    q0 = cell.arm.joint_positions()
    camera = MisStampedCamera(cell.camera, stamp)
    cell.camera = camera
    res = _round(cell, config)
    assert [(t.source, t.outcome, t.target) for t in res.transitions] == [("PERCEIVE", "stale_frame", "FAULT")]
    reason = res.transitions[0].reason
    assert "camera main: 3 frames in a row not of the scene since PERCEIVE began" in reason, reason
    assert "arm stopped" in reason and res.end_reason.startswith("stale_frame: "), reason
    assert re.search(says, reason), reason
    assert camera.captures == 3 and not res.attempts
    np.testing.assert_allclose(cell.arm.joint_positions(), q0, atol=1e-4)  # no motion on doubt


def test_the_contract_suite_fails_a_camera_that_hands_back_a_frame_from_before_a_motion(cell: SimCell) -> None:
    spec = importlib.util.spec_from_file_location("hal_contract_for_fresh_frames", _SUITE)
    assert spec is not None and spec.loader is not None
    suite = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(suite)
    check = suite.test_camera_frame_after_a_motion_shows_the_scene_after_it
    check(cell)  # the simulator's own camera passes
    q0 = cell.arm.joint_positions()
    cell.camera = BufferedCamera(cell.camera, stale=1)
    with pytest.raises(AssertionError, match=r"camera main: captured after a motion that ended at .* s before"):
        check(cell)
    np.testing.assert_allclose(cell.arm.joint_positions(), q0, atol=5e-3)  # moved back all the same
