"""In the simulated cell the arm stops (a protective stop) on any contact above the force limit,
as a UR's force monitoring would; from the approach until the release the fingers may touch the
objects (which bodies are objects is the simulator's knowledge, so the policy lives here)."""

from __future__ import annotations

from collections.abc import Callable, Iterable

from robots.sim.controls import SimControls


class SimContactPolicy:
    def __init__(self, controls: SimControls, bodies: Callable[[], Iterable[int]]) -> None:
        self.controls, self.bodies = controls, bodies

    def target_contact(self, allowed: bool) -> None:
        if allowed:
            self.controls.allow_contact(self.bodies())
        else:
            self.controls.clear_allowed_contacts()
