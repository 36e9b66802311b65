"""Guarded import of ur-rtde (the optional extra ``cell[ur]``), and the default interface factory."""

from __future__ import annotations

from collections.abc import Callable
from types import ModuleType
from typing import Any

from robots.errors import HardwareError, NotConnectedError

# (host, frequency) -> (RTDEControlInterface, RTDEReceiveInterface); tests pass fakes of the same API
RTDEFactory = Callable[[str, float], tuple[Any, Any]]
# host -> a DashboardClient (not yet connected); to release protective stops
DashboardFactory = Callable[[str], Any]


class MissingDriverError(HardwareError):
    """An optional driver package is not installed (the message says what to install)."""


def import_rtde() -> tuple[ModuleType, ModuleType]:
    try:
        import rtde_control
        import rtde_receive
    except ImportError as exc:
        raise MissingDriverError(
            f"the UR backend needs the ur-rtde package ({exc}); install it with: pip install 'cell[ur]'"
        ) from None
    return rtde_control, rtde_receive


def rtde_interfaces(host: str, frequency: float) -> tuple[Any, Any]:
    """Open both RTDE interfaces to a controller (receive first: control uploads a script)."""
    rtde_control, rtde_receive = import_rtde()
    try:
        rcv = rtde_receive.RTDEReceiveInterface(host, frequency)
        ctrl = rtde_control.RTDEControlInterface(host, frequency)
    except RuntimeError as exc:  # ur-rtde raises RuntimeError on connection failures
        raise NotConnectedError(f"cannot connect to the UR controller at {host}: {exc}") from None
    return ctrl, rcv


def dashboard_client(host: str) -> Any:
    """ur-rtde's DashboardClient for ``host`` (port 29999), not yet connected."""
    try:
        import dashboard_client as dc
    except ImportError as exc:
        raise MissingDriverError(
            f"unlocking a protective stop needs ur-rtde's dashboard client ({exc}); "
            "install it with: pip install 'cell[ur]'"
        ) from None
    return dc.DashboardClient(host)
