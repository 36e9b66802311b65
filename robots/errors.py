"""Typed errors raised by HAL devices. The supervisor maps them to FAULT / RECOVER outcomes."""

from __future__ import annotations


class HardwareError(Exception):
    """Base class of every error a HAL device raises."""


class SetupError(ValueError):
    """Bad set-up input to the device layer: a missing or malformed model file (URDF, mesh), an
    unknown object library, an impossible setting. The message names the file, field or value."""


class NotConnectedError(HardwareError):
    """The device was used before ``connect()`` or after its connection dropped."""


class DeviceTimeoutError(HardwareError):
    """The device did not answer or finish within the allowed time."""


class SafetyStopError(HardwareError):
    """The arm stopped itself: ``kind`` is ``protective`` (a protective stop, which may be unlocked
    remotely), ``emergency`` (an e-stop) or ``safeguard`` (a safeguard stop, violation, fault: a
    person must look). The supervisor recovers from a protective stop only."""

    def __init__(self, message: str, *, kind: str = "protective") -> None:
        super().__init__(message)
        self.kind = kind


class WatchdogStopError(SafetyStopError):
    """The client's watchdog stopped the arm: the control loop stalled (a fault, never a retry)."""

    def __init__(self, message: str) -> None:
        super().__init__(message, kind="watchdog")


class SensorError(HardwareError):
    """A device reported a value it cannot have (not finite, out of its range, stale): the
    reading is not evidence of anything, so it is a fault, never a contact, a grasp or a retry."""


class InvalidTrajectoryError(HardwareError):
    """A trajectory was refused before motion: wrong joint count, limits exceeded, bad timing."""


class TrackingError(HardwareError):
    """The arm deviated from the commanded trajectory beyond the allowed tolerance."""


class BackendNotFoundError(HardwareError):
    """No backend of that name is installed (the message lists the installed ones)."""
