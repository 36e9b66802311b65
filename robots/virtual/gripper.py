"""The registers of a Robotiq 2F-85 (URCap socket) driven by the virtual cell's simulated gripper.

A ``GTO 1`` runs the requested move in the simulator (simulated time passes, the arm holds) before
the request is acknowledged; afterwards ``OBJ`` says how it ended (2: stopped on an object while
closing, 1: while opening, 3: at the requested position) and ``POS`` reads the simulated jaw
opening in counts. The counts are those of an empty 2F-85: 0 fully open (85 mm), 227 closed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from robots.robotiq.protocol import STA_ACTIVE, ObjectStatus

if TYPE_CHECKING:
    from robots.virtual.shared import SharedWorld

OPEN_WIDTH = 0.085
CLOSED_COUNT = 227  # where the empty 2F-85 stops when asked for 255
MIN_SPEED, MAX_SPEED = 0.02, 0.15  # m/s at SPE 0 / 255
MIN_FORCE, MAX_FORCE = 20.0, 235.0  # N at FOR 0 / 255
FAULT_NOT_ACTIVE = 7  # the activation bit must be set prior to an action


@dataclass
class Registers:
    act: int = 0
    gto: int = 0
    atr: int = 0
    adr: int = 0
    pos_request: int = 0
    spe: int = 255
    force: int = 150
    sta: int = 0
    flt: int = 0
    obj: int = 0


def width_of(count: int) -> float:
    return OPEN_WIDTH * (1.0 - min(max(count, 0), CLOSED_COUNT) / CLOSED_COUNT)


def count_of(width: float) -> int:
    return int(min(max(round((OPEN_WIDTH - width) / OPEN_WIDTH * CLOSED_COUNT), 0), 255))


class VirtualGripperModel:
    """A ``robots.virtual.urcap.RegisterModel`` over the virtual cell's ``SimGripper``."""

    def __init__(self, cell: SharedWorld) -> None:
        self.cell = cell
        self.r = Registers()

    def update(self) -> None:
        """Simulated time: a move has run to its end before its request was acknowledged."""

    def set(self, name: str, value: int) -> None:
        r = self.r
        if name == "ACT":
            if value == 0:
                r.act, r.sta, r.gto, r.flt, r.obj = 0, 0, 0, 0, 0
            elif r.act == 0:
                r.act, r.sta = 1, STA_ACTIVE  # activation completes at once in simulated time
        elif name == "GTO":
            r.gto = value
            if value == 1:
                self._go()
        elif name in ("POS", "SPE", "FOR", "ATR", "ADR"):
            setattr(r, {"POS": "pos_request", "SPE": "spe", "FOR": "force"}.get(name, name.lower()), value)

    def _go(self) -> None:
        r = self.r
        if r.sta != STA_ACTIVE:
            r.flt = FAULT_NOT_ACTIVE
            return
        speed = MIN_SPEED + (MAX_SPEED - MIN_SPEED) * r.spe / 255
        force = MIN_FORCE + (MAX_FORCE - MIN_FORCE) * r.force / 255
        target = width_of(r.pos_request)
        g = self.cell.gripper
        with self.cell.lock:
            closing = target < g.width()
            result = g.move_to_width(target, speed=min(speed, g.specs.max_speed), force=min(force, g.specs.max_force))
        if result.object_detected:
            r.obj = int(ObjectStatus.STOPPED_INNER if closing else ObjectStatus.STOPPED_OUTER)
        else:
            r.obj = int(ObjectStatus.AT_POSITION)

    def get(self, name: str) -> int:
        r = self.r
        if name == "POS":
            with self.cell.lock:
                return count_of(self.cell.gripper.width())
        values = {
            "ACT": r.act,
            "GTO": r.gto,
            "ATR": r.atr,
            "ADR": r.adr,
            "SPE": r.spe,
            "FOR": r.force,
            "STA": r.sta,
            "FLT": r.flt,
            "PRE": r.pos_request if r.gto else 0,
            "OBJ": r.obj if r.gto else (int(ObjectStatus.AT_POSITION) if r.sta == STA_ACTIVE else 0),
        }
        return values.get(name, 0)
