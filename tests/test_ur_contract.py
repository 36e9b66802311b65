"""The HAL contract suite (tests/contract/test_hal_contract.py) run on the hardware backends:

- ``ur_robotiq`` wired to the fakes (the loopback Robotiq server, the fake RTDE controller);
  ``test_camera_frame`` is skipped there (the RealSense needs a device; no fake speaks its USB
  protocol, and the cell is built with ``hardware.camera = "none"``);
- ``ur_robotiq_shadow`` (the PyBullet cell behind the real drivers' checks), the whole suite;
- ``virtual_first_run``: the virtual cell (examples/virtual_cell.toml) at examples/ur_robotiq.toml's
  first-run speeds (what docs/hardware.md has a lab run the suite with), the whole suite: its moves
  must be sized from the arm's limits, not the defaults'.

The suite's own fixture builds cells by entry-point name from a config file, which cannot inject
the in-process RTDE fakes, so its test
functions are collected here with a fixture that builds the cells directly.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from fakes.rigs import FakeURRig, FaultRig, SimRig
from fakes.robotiq_server import PHYSICAL_CLOSED, FakeRobotiqServer
from fakes.rtde import FakeController, fake_dashboard_factory, fake_rtde_factory

from cell.config import CellConfig, load_config
from robots.hal import CellHardware

_SUITE = Path(__file__).resolve().parent / "contract" / "test_hal_contract.py"
_EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
_LEFT_OUT: set[str] = set()
_RIGS: dict[int, FaultRig] = {}  # id(cell) -> how to cause its faults

if _SUITE.is_file():
    _spec = importlib.util.spec_from_file_location("hal_contract_suite", _SUITE)
    assert _spec is not None and _spec.loader is not None
    _suite = importlib.util.module_from_spec(_spec)
    _spec.loader.exec_module(_suite)
    CONTRACT_TESTS = sorted(n for n in vars(_suite) if n.startswith("test_") and n not in _LEFT_OUT)
    globals().update({n: getattr(_suite, n) for n in CONTRACT_TESTS})
else:  # the suite is another helper's; without it there is nothing to run here
    CONTRACT_TESTS = []


def _first_run_speeds() -> CellConfig:
    """The virtual cell with examples/ur_robotiq.toml's speeds (read from it, so they stay in step)."""
    lab = load_config(_EXAMPLES / "ur_robotiq.toml")
    return load_config(
        _EXAMPLES / "virtual_cell.toml",
        [
            f"robot.velocity_scale={lab.robot.velocity_scale}",
            f"robot.acceleration_limits={list(lab.robot.acceleration_limits)}",
            f"hardware.ur.speed_scaling={lab.hardware.ur.speed_scaling}",
        ],
    )


def _virtual_first_run() -> tuple[CellHardware, FaultRig]:
    """The virtual cell at first-run speeds, and its faults caused in its simulated world."""
    from robots.hardware_backend import make_backend
    from robots.ur import URArm
    from robots.virtual.rtde import VirtualRTDEControl

    cell = make_backend(_first_run_speeds())
    assert isinstance(cell.arm, URArm) and isinstance(cell.arm.control, VirtualRTDEControl)
    return cell, SimRig(cell.arm.control.controller.cell.world)


def _rigged(cell: CellHardware, rig: object) -> Iterator[CellHardware]:
    """The cell, with its rig known to the fault tests, closed after them."""
    _RIGS[id(cell)] = rig
    try:
        yield cell
    finally:
        _RIGS.pop(id(cell))
        cell.close()


@pytest.fixture(scope="module", params=["ur_robotiq", "ur_robotiq_shadow", "virtual_first_run"])
def hw(request: pytest.FixtureRequest) -> Iterator[CellHardware]:
    if request.param == "virtual_first_run":
        yield from _rigged(*_virtual_first_run())
        return
    if request.param == "ur_robotiq_shadow":
        from robots.shadow_backend import make_backend as make_shadow

        cell = make_shadow(load_config(None, ["hardware.shadow_print=false"]))
        yield from _rigged(cell, SimRig(cell.world))
        return
    from robots.hardware_backend import make_backend

    robot = FakeController(q=np.array([0.0, -1.7, 1.7, -1.57, -1.57, 0.0]))
    with FakeRobotiqServer(activation_time=0.05) as server:
        cfg = load_config(
            None,
            [
                "backend=ur_robotiq",
                "hardware.camera=none",
                f'hardware.robotiq.host="{server.host}"',
                f"hardware.robotiq.port={server.port}",
                f"hardware.robotiq.closed_count={PHYSICAL_CLOSED}",
                'hardware.ur.host="ur-fake"',
                # the fake controller shares this Python process (and a loaded CI machine): its loop is
                # not real-time, so the client watchdog gets 0.5 s here (tests/test_ur.py tests it)
                "hardware.ur.watchdog_timeout_s=0.5",
                "hardware.ur.unlock_wait_s=0.2",  # the fake controller's, below: not a UR's 5 s
            ],
        )
        robot.unlock_after_s = 0.2
        cell = make_backend(cfg, rtde_factory=fake_rtde_factory(robot), dashboard_factory=fake_dashboard_factory(robot))
        yield from _rigged(cell, FakeURRig(robot, server))


@pytest.fixture
def rig(hw: CellHardware) -> FaultRig:
    return _RIGS[id(hw)]


def _with_a_camera(hw: CellHardware) -> None:
    if isinstance(_RIGS.get(id(hw)), FakeURRig):
        pytest.skip("no RealSense here (the fake cell has hardware.camera = 'none')")


if "test_camera_frame" in CONTRACT_TESTS:

    def test_camera_frame(hw: CellHardware) -> None:  # type: ignore[no-redef]
        _with_a_camera(hw)
        _suite.test_camera_frame(hw)


if "test_camera_frame_after_a_motion_shows_the_scene_after_it" in CONTRACT_TESTS:

    def test_camera_frame_after_a_motion_shows_the_scene_after_it(hw: CellHardware) -> None:  # type: ignore[no-redef]
        _with_a_camera(hw)
        _suite.test_camera_frame_after_a_motion_shows_the_scene_after_it(hw)


def test_contract_suite_was_found() -> None:
    if not CONTRACT_TESTS:
        pytest.skip(f"{_SUITE} not present")
    assert "test_execute_small_move_and_back" in CONTRACT_TESTS
