"""``hardware.drivers`` targets for the tests: the virtual cell (robots.virtual) with a failure
injected at a given servoJ, and a record of where its objects ended when it closed (the tests'
ground truth about the real backend's run; the run itself never sees it)."""

from __future__ import annotations

from typing import Any

import numpy as np

from robots.hardware_backend import HardwareDrivers
from robots.settings import CellSettings
from robots.virtual import VirtualCell, VirtualFaults, drivers_for

FAULT_AT = 40  # servoJ index: within the first grasp's pre-grasp motion
CLOSED: list[dict[str, Any]] = []  # one entry per virtual cell closed: objects in the bin / on the table, events


def _recorded(settings: CellSettings, faults: VirtualFaults | None = None) -> HardwareDrivers:
    return _recorded_cell(settings, faults)[0]


def _recorded_cell(settings: CellSettings, faults: VirtualFaults | None = None) -> tuple[HardwareDrivers, VirtualCell]:
    cell = VirtualCell(settings, faults)
    d = drivers_for(cell)

    def close() -> None:
        CLOSED.append(_where_things_are(cell))
        cell.close()

    d.closer = close
    return d, cell


def _where_things_are(cell: VirtualCell) -> dict[str, Any]:
    w, geo = cell.world, cell.settings.world
    bx, by, _ = geo.bin_center
    in_bin, other = [], []
    for o in w.objects:
        lo, hi = w.aabb(o.body_id)
        c = (np.asarray(lo) + np.asarray(hi)) / 2
        inside = abs(c[0] - bx) < geo.bin_size[0] / 2 and abs(c[1] - by) < geo.bin_size[1] / 2
        (in_bin if inside and hi[2] < w.table_height + 0.3 else other).append(o.name)
    return {
        "in_bin": in_bin,
        "elsewhere": other,
        "events": list(cell.controller.state.events),
        "servo_count": cell.controller.state.servo_count,
    }


def recorded(settings: CellSettings) -> HardwareDrivers:
    return _recorded(settings)


def protective_stop(settings: CellSettings) -> HardwareDrivers:
    return _recorded(settings, VirtualFaults(protective_stop_at=FAULT_AT))


def emergency_stop(settings: CellSettings) -> HardwareDrivers:
    return _recorded(settings, VirtualFaults(emergency_stop_at=FAULT_AT))


def lost_connection(settings: CellSettings) -> HardwareDrivers:
    return _recorded(settings, VirtualFaults(disconnect_at=FAULT_AT))


def stalled_loop(settings: CellSettings) -> HardwareDrivers:
    # the call blocks longer than hardware.ur.watchdog_timeout_s (the tests set 0.2 s)
    return _recorded(settings, VirtualFaults(stall_at=(FAULT_AT, 0.6)))


INTERRUPTS: list[int] = []  # servoJ indices at which ``interrupted_once`` raised (once per test process)


def interrupted_once(settings: CellSettings) -> HardwareDrivers:
    """Ctrl-C inside servoJ FAULT_AT of the first cell made (round 0 of a run); the cells after it
    (a resumed run's) run on."""
    cell = VirtualCell(settings)
    servo = cell.controller.servo

    def interrupting(q: list[float], period: float) -> bool:
        if not INTERRUPTS and cell.controller.state.servo_count == FAULT_AT:
            INTERRUPTS.append(FAULT_AT)
            raise KeyboardInterrupt
        return servo(q, period)

    cell.controller.servo = interrupting  # type: ignore[method-assign]
    d = drivers_for(cell)
    d.closer = cell.close
    return d


def protective_stop_while_carrying(settings: CellSettings) -> HardwareDrivers:
    """A protective stop at the first servoJ with an object's bottom 15 cm above where it lay at
    the start of the run (carried in the transit to the bin), once per cell."""
    d, cell = _recorded_cell(settings)
    ctl, w = cell.controller, cell.world
    start: dict[str, float] = {}
    servo = ctl.servo

    def stopping(q: list[float], period: float) -> bool:
        low = {o.name: float(w.aabb(o.body_id)[0][2]) for o in w.objects}
        for name, z in low.items():
            start.setdefault(name, z)
        if "carried" not in start and any(z - start[n] > 0.15 for n, z in low.items()):
            start["carried"] = 1.0
            ctl.protective("the held object pressed on something (injected)")
            return False
        return servo(q, period)

    ctl.servo = stopping  # type: ignore[method-assign]
    return d
