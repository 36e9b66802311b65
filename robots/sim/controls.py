"""What only a simulated cell can do, as one explicit protocol (``SimCell.controls``).

The experiment layer uses it to set up scenes and to say which bodies the fingers may touch; the
supervisor, planning and execution never see it (they drive the HAL devices only, as on hardware).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Protocol

from robots.types import FloatArray


class SimControls(Protocol):
    def allow_contact(self, body_ids: Iterable[int]) -> None:
        """Bodies the fingers may touch (the objects) without a protective stop."""

    def clear_allowed_contacts(self) -> None:
        """Every contact above the force limit stops the arm again."""

    def reset_safety(self) -> None:
        """Unlock a protective stop (the operator's 'unlock' on a teach pendant)."""

    def move_to(self, q: FloatArray) -> None:
        """Teleport the arm to joint positions ``q`` (scene set-up only: no dynamics, no checks)."""
