"""What the arm may touch while a grasp runs, as an explicit step of the plan's execution.

From the start of the approach until the release the fingers touch the target on purpose (the
planner allowed it in its scene for those stages); execution says so through a ``ContactPolicy``
at those points and whenever a stage fails. On hardware nothing needs toggling (the controller's
own force limits hold throughout), so the default policy does nothing; the simulated cell's policy
(``cell.experiment.sim.contact``) lets the fingers touch the objects then.
"""

from __future__ import annotations

from typing import Protocol


class ContactPolicy(Protocol):
    def target_contact(self, allowed: bool) -> None:
        """``True`` when the approach to the target begins; ``False`` at its release, after a
        retreat and whenever a stage fails."""


class NoContactPolicy:
    """Hardware: the arm's own force limits decide; nothing to toggle."""

    def target_contact(self, allowed: bool) -> None:
        pass
