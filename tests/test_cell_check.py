"""A backend's cell is checked before anything uses it (a review, with a lab's own plug-in): the
wrong return type, devices outside the HAL, a factory failing its own way, specs that cannot bound
a motion. Before: tracebacks mid-round, or a full run with 'open' at 10 mm and 'close' at 90 mm."""

from __future__ import annotations

import dataclasses

import pytest

from cell.config import CellConfig
from robots.cell_check import check_made_cell, make_checked
from robots.errors import BackendNotFoundError, SetupError
from robots.sim.backend import make_backend


@pytest.fixture
def sim():  # type: ignore[no-untyped-def]
    hw = make_backend(CellConfig())
    yield hw
    hw.close()


def test_the_simulated_cell_passes(sim) -> None:  # type: ignore[no-untyped-def]
    assert check_made_cell(sim, "sim") is sim


@pytest.mark.parametrize(
    ("change", "said"),
    [
        ({"min_width": 0.09, "max_width": 0.01}, "min_width 0.09 m must be >= 0 and below max_width 0.01 m"),
        ({"max_force": -5.0}, "max_force = -5.0 must be > 0"),
        ({"max_speed": float("nan")}, "max_speed = nan is not a finite number"),
        ({"max_width": True}, "max_width = True is not a finite number"),
    ],
)
def test_gripper_specs_that_cannot_bound_a_command_are_refused(sim, change: dict, said: str) -> None:  # type: ignore[no-untyped-def]
    sim.gripper.specs = dataclasses.replace(sim.gripper.specs, **change)
    with pytest.raises(SetupError, match=f"backend 'lab' cannot run: .*{said}"):
        check_made_cell(sim, "lab")


def test_arm_specs_with_nan_limits_are_refused_at_start(sim) -> None:  # type: ignore[no-untyped-def]
    import numpy as np

    v = np.array(sim.arm.specs.velocity_limits, float)
    v[2] = np.nan
    sim.arm.specs = dataclasses.replace(sim.arm.specs, velocity_limits=v)
    with pytest.raises(SetupError, match="velocity_limits .* is not finite"):
        check_made_cell(sim, "lab")


def test_devices_outside_the_hal_are_named(sim) -> None:  # type: ignore[no-untyped-def]
    class NotAnArm:
        pass

    sim.arm = NotAnArm()
    with pytest.raises(SetupError, match="arm is a NotAnArm, not a robots.hal.Arm"):
        check_made_cell(sim, "lab")
    with pytest.raises(SetupError, match="backend 'lab' returned a NoneType, not robots.hal.CellHardware"):
        check_made_cell(None, "lab")


def test_a_factory_failing_its_own_way_is_named() -> None:
    def broken(config: object) -> object:
        raise RuntimeError("serial port /dev/ttyUSB0 busy")

    with pytest.raises(BackendNotFoundError, match=r"backend 'lab' failed to start: RuntimeError: serial port"):
        make_checked(broken, CellConfig(), "lab")
