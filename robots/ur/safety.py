"""The controller's safety and robot modes (RTDE ``safety_mode`` / ``robot_mode``) in HAL terms."""

from __future__ import annotations

from robots.types import SafetyState

SAFETY_MODES = {
    1: "NORMAL",
    2: "REDUCED",
    3: "PROTECTIVE_STOP",
    4: "RECOVERY",
    5: "SAFEGUARD_STOP",
    6: "SYSTEM_EMERGENCY_STOP",
    7: "ROBOT_EMERGENCY_STOP",
    8: "VIOLATION",
    9: "FAULT",
    10: "VALIDATE_JOINT_ID",
    11: "UNDEFINED_SAFETY_MODE",
    12: "AUTOMATIC_MODE_SAFEGUARD_STOP",
    13: "SYSTEM_THREE_POSITION_ENABLING_STOP",
}
ROBOT_MODES = {
    -1: "NO_CONTROLLER",
    0: "DISCONNECTED",
    1: "CONFIRM_SAFETY",
    2: "BOOTING",
    3: "POWER_OFF",
    4: "POWER_ON",
    5: "IDLE",
    6: "BACKDRIVE",
    7: "RUNNING",
    8: "UPDATING_FIRMWARE",
}
ROBOT_MODE_RUNNING = 7
SAFETY_PROTECTIVE_STOP = 3
_MOVING_OK = {1, 2}  # reduced mode still moves (slower)
_EMERGENCY = {6, 7}


def safety_state_of(mode: int, protective: bool, emergency: bool) -> SafetyState:
    """Every mode in which the arm may not move is a stop; e-stops are kept apart."""
    if emergency or mode in _EMERGENCY:
        return SafetyState.EMERGENCY_STOP
    if protective or mode not in _MOVING_OK:
        return SafetyState.PROTECTIVE_STOP
    return SafetyState.NORMAL


def stop_kind(mode: int, protective: bool, emergency: bool) -> str:
    """What a stop in this mode is, for ``SafetyStopError.kind``: ``emergency`` (a person must
    release it), ``protective`` (a protective stop: the dashboard may unlock it) or ``safeguard``
    (a safeguard stop, a violation, a fault, ...: a person must look; nothing unlocks it remotely)."""
    state = safety_state_of(mode, protective, emergency)
    if state is SafetyState.EMERGENCY_STOP:
        return "emergency"
    return "protective" if mode == SAFETY_PROTECTIVE_STOP else "safeguard"


def safety_mode_name(mode: int) -> str:
    return SAFETY_MODES.get(mode, f"unknown safety mode {mode}")


def robot_mode_name(mode: int) -> str:
    return ROBOT_MODES.get(mode, f"unknown robot mode {mode}")
