"""What a backend hands back is checked before anything uses it: a lab's own backend (an entry
point) that returns the wrong thing, devices that do not implement the HAL, or specs that could
not bound a motion are refused naming the backend, instead of a traceback mid-round or a
gripper told to 'open' to 10 mm."""

from __future__ import annotations

import math
import numbers
from typing import Any

from robots.errors import BackendNotFoundError, HardwareError, SetupError
from robots.hal import Arm, CellHardware, Clock, DepthCamera, Gripper
from robots.trajectory_check import require_finite_specs
from robots.types import ArmSpecs, GripperSpecs


def gripper_spec_problems(specs: Any) -> list[str]:
    if not isinstance(specs, GripperSpecs):
        return [f"gripper.specs is a {type(specs).__name__}, not robots.types.GripperSpecs"]
    out = []
    for name in ("min_width", "max_width", "max_force", "max_speed", "finger_width"):
        v = getattr(specs, name)
        if isinstance(v, bool) or not (isinstance(v, numbers.Real) and math.isfinite(v)):
            out.append(f"gripper.specs.{name} = {v!r} is not a finite number")
    if not out:
        if not 0.0 <= specs.min_width < specs.max_width:
            out.append(
                f"gripper.specs: min_width {specs.min_width} m must be >= 0 and below max_width {specs.max_width} m"
            )
        for name in ("max_force", "max_speed"):
            if not getattr(specs, name) > 0.0:
                out.append(f"gripper.specs.{name} = {getattr(specs, name)} must be > 0")
    return out


def check_made_cell(hw: Any, name: str) -> CellHardware:
    """``hw`` as a backend named ``name`` returned it; raises SetupError listing what is wrong."""
    if not isinstance(hw, CellHardware):
        raise SetupError(f"backend {name!r} returned a {type(hw).__name__}, not robots.hal.CellHardware")
    problems = []
    for field, cls in (("arm", Arm), ("gripper", Gripper), ("camera", DepthCamera), ("clock", Clock)):
        dev = getattr(hw, field)
        if not isinstance(dev, cls):
            problems.append(f"{field} is a {type(dev).__name__}, not a robots.hal.{cls.__name__}")
    if isinstance(hw.arm, Arm):
        specs = getattr(hw.arm, "specs", None)
        if not isinstance(specs, ArmSpecs):
            problems.append(f"arm.specs is a {type(specs).__name__}, not robots.types.ArmSpecs")
        else:
            try:
                require_finite_specs(specs)
            except HardwareError as exc:
                problems.append(str(exc))
    if isinstance(hw.gripper, Gripper):
        problems += gripper_spec_problems(getattr(hw.gripper, "specs", None))
    if problems:
        hw.close()
        raise SetupError(f"backend {name!r} cannot run: " + "; ".join(problems))
    return hw


def make_checked(factory: Any, config: Any, name: str) -> CellHardware:
    try:
        hw = factory(config)
    except (HardwareError, SetupError):
        raise
    except Exception as exc:  # a lab's plug-in failing its own way: name it, keep the cause
        raise BackendNotFoundError(f"backend {name!r} failed to start: {type(exc).__name__}: {exc}") from exc
    return check_made_cell(hw, name)
