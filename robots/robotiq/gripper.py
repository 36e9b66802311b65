"""``robots.hal.Gripper`` for a Robotiq 2F-85 driven through the URCap socket."""

from __future__ import annotations

import time
from collections.abc import Callable

from robots.errors import DeviceTimeoutError, HardwareError, SensorError
from robots.hal import Gripper
from robots.robotiq.calibration import RobotiqCalibration
from robots.robotiq.client import RobotiqSocket
from robots.robotiq.protocol import STA_ACTIVE, ObjectStatus
from robots.settings.hardware import RobotiqConfig
from robots.types import GripperResult, GripperSpecs


class RobotiqGripper(Gripper):
    def __init__(
        self,
        cfg: RobotiqConfig,
        *,
        default_speed: float = 0.1,
        default_force: float = 60.0,
        connect: bool = True,
    ) -> None:
        self.cfg = cfg
        self.calibration = RobotiqCalibration.from_config(cfg)
        self.default_speed, self.default_force = default_speed, default_force
        self.socket = RobotiqSocket(cfg.host, cfg.port, timeout=cfg.reply_timeout_s)
        self.specs = GripperSpecs(
            min_width=cfg.closed_width, max_width=cfg.open_width, max_force=cfg.max_force, max_speed=cfg.max_speed
        )
        self.last_object_status: ObjectStatus | None = None
        if connect:
            self.connect()

    # --- connection -------------------------------------------------------------------------
    def connect(self, *, activate: bool = True) -> None:
        self.socket.connect()
        if activate and not self.is_active():
            self.activate()

    def disconnect(self) -> None:
        self.socket.close()

    def is_active(self) -> bool:
        return self.socket.get("STA") == STA_ACTIVE

    def activate(self) -> None:
        """Reset, then activate and wait for STA = 3 (the fingers travel their stroke once)."""
        self.socket.set(ACT=0, ATR=0)
        self.socket.set(ACT=1, ATR=0)
        self._wait(lambda: self.socket.get("STA") == STA_ACTIVE, self.cfg.activation_timeout_s, "activation")
        fault = self.socket.get("FLT")
        if fault:
            raise HardwareError(f"Robotiq gripper at {self.socket.address} reports fault {fault} after activation")

    def calibrate(self) -> RobotiqCalibration:
        """Measure the end counts: open fully, then close fully with nothing between the jaws."""
        opened, _ = self.move_counts(0, 255, 0)
        closed, status = self.move_counts(255, 255, 0)
        if status == ObjectStatus.STOPPED_INNER:
            raise HardwareError("calibration needs empty jaws, but the gripper stopped on an object")
        c = self.calibration
        self.calibration = RobotiqCalibration(
            opened, closed, c.open_width, c.closed_width, c.min_speed, c.max_speed, c.min_force, c.max_force
        )
        return self.calibration

    # --- HAL ----------------------------------------------------------------------------------
    def open(self, width: float | None = None, speed: float | None = None) -> GripperResult:
        pos, status = self.move_counts(*self.open_registers(width, speed))
        return GripperResult(width=self.calibration.width(pos), object_detected=status == ObjectStatus.STOPPED_OUTER)

    def close(self, speed: float | None = None, force: float | None = None) -> GripperResult:
        # the HAL's close() closes the jaws; disconnect() closes the connection
        pos, status = self.move_counts(*self.close_registers(speed, force))
        return GripperResult(width=self.calibration.width(pos), object_detected=status == ObjectStatus.STOPPED_INNER)

    def width(self) -> float:
        return self.calibration.width(self.socket.get("POS"))

    def open_registers(self, width: float | None = None, speed: float | None = None) -> tuple[int, int, int]:
        """(POS, SPE, FOR) that open() sends; ValueError when out of range (nothing sent)."""
        return registers_for_open(self.calibration, width, speed or self.default_speed, self.default_force)

    def close_registers(self, speed: float | None = None, force: float | None = None) -> tuple[int, int, int]:
        return registers_for_close(self.calibration, speed or self.default_speed, force or self.default_force)

    def object_status(self) -> ObjectStatus:
        return self._obj()

    def _obj(self) -> ObjectStatus:
        value = self.socket.get("OBJ")
        try:
            return ObjectStatus(value)
        except ValueError:  # a byte, but no object status: the reply cannot be trusted
            raise SensorError(f"Robotiq gripper at {self.socket.address}: OBJ {value} is not a status (0-3)") from None

    # --- motion ---------------------------------------------------------------------------------
    def move_counts(self, position: int, speed: int, force: int) -> tuple[int, ObjectStatus]:
        """Command a move in register units and wait until it ends; returns (POS, OBJ)."""
        self.socket.set(POS=position, SPE=speed, FOR=force, GTO=1)
        # PRE echoes the request once the gripper has taken it; before that OBJ may still
        # describe the previous move
        self._wait(lambda: self.socket.get("PRE") == position, self.cfg.move_timeout_s, f"POS {position} request")
        status_box: list[ObjectStatus] = []

        def _done() -> bool:
            s = self._obj()
            status_box[:] = [s]
            return s != ObjectStatus.MOVING

        try:
            self._wait(_done, self.cfg.move_timeout_s, f"move to POS {position}")
        except DeviceTimeoutError as exc:
            fault = self.socket.get("FLT")
            if fault:  # e.g. 7: moved before activation
                raise DeviceTimeoutError(f"{exc} (gripper fault FLT={fault})") from None
            raise
        fault = self.socket.get("FLT")
        if fault:
            raise HardwareError(f"Robotiq gripper at {self.socket.address} reports fault {fault} after a move")
        self.last_object_status = status_box[0]
        return self.socket.get("POS"), status_box[0]

    def _wait(self, done: Callable[[], bool], timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while True:
            if done():
                return
            if time.monotonic() > deadline:
                raise DeviceTimeoutError(f"Robotiq gripper at {self.socket.address}: {what} not done in {timeout} s")
            time.sleep(self.cfg.poll_interval_s)


def registers_for_open(
    cal: RobotiqCalibration, width: float | None, speed: float, force: float
) -> tuple[int, int, int]:
    return (
        cal.count(cal.open_width if width is None else width),
        cal.speed_count(speed),
        cal.force_count(force),
    )


def registers_for_close(cal: RobotiqCalibration, speed: float, force: float) -> tuple[int, int, int]:
    # 255 closes as far as the jaws go; the gripper stops on an object before that (OBJ 2)
    return 255, cal.speed_count(speed), cal.force_count(force)
