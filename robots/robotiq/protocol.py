"""The URCap socket protocol: one ASCII line per request, one line per reply.

``SET VAR value [VAR value ...]`` is answered ``ack``; ``GET VAR`` is answered ``VAR value``.
Registers (0-255 unless noted): ACT activate (0/1), GTO go-to (0/1), ATR auto-release, ADR its
direction, POS requested position (0 open .. 255 closed), SPE speed, FOR force; read-only: STA
gripper status (0 reset, 1 activating, 3 active), PRE echo of the requested position, OBJ object
status (below), FLT fault code. Reading POS returns the actual position.
"""

from __future__ import annotations

import enum

WRITABLE = ("ACT", "GTO", "ATR", "ADR", "POS", "SPE", "FOR")
READABLE = (*WRITABLE, "STA", "PRE", "OBJ", "FLT")
ACK = "ack"
STA_ACTIVE = 3


class ObjectStatus(enum.IntEnum):
    MOVING = 0  # fingers are moving toward the requested position
    STOPPED_OUTER = 1  # stopped by a contact while opening
    STOPPED_INNER = 2  # stopped by a contact while closing: an object is held
    AT_POSITION = 3  # reached the requested position, no object


class ProtocolError(ValueError):
    """A reply that does not follow the protocol (the message quotes it)."""


def set_command(values: dict[str, int]) -> bytes:
    """``SET POS 100 SPE 255 FOR 50 GTO 1`` -- values in the given order, each checked 0-255."""
    if not values:
        raise ValueError("SET needs at least one register")
    parts = ["SET"]
    for name, value in values.items():
        if name not in WRITABLE:
            raise ValueError(f"register {name!r} is not writable (writable: {', '.join(WRITABLE)})")
        v = int(value)
        if not 0 <= v <= 255:
            raise ValueError(f"register {name} value {value!r} is outside 0-255")
        parts += [name, str(v)]
    return (" ".join(parts) + "\n").encode("ascii")


def get_command(name: str) -> bytes:
    if name not in READABLE:
        raise ValueError(f"register {name!r} is not readable (readable: {', '.join(READABLE)})")
    return f"GET {name}\n".encode("ascii")


def parse_get_reply(name: str, line: str) -> int:
    """``"POS 128"`` -> 128; anything else is a ProtocolError naming the reply."""
    parts = line.split()
    if len(parts) != 2 or parts[0] != name:
        raise ProtocolError(f"expected '{name} <value>' in reply to GET {name}, got {line!r}")
    try:
        value = int(parts[1])
    except ValueError:
        raise ProtocolError(f"non-integer value in reply to GET {name}: {line!r}") from None
    if not 0 <= value <= 255:  # every register is one byte: a clamped reading would be trusted
        raise ProtocolError(f"value outside 0-255 in reply to GET {name}: {line!r}")
    return value
