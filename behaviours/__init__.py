"""One behaviour per FSM state; each module has one entry point ``run(ctx) -> Outcome``.

Behaviours reach hardware only through the ``robots.hal`` devices in ``ctx.hw`` and the
algorithms only through ``ctx.stages``.
"""

from __future__ import annotations

from collections.abc import Callable
from importlib import import_module
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from cell.supervisor.context import Context
    from cell.supervisor.fsm import Outcome, State


def default_behaviours() -> dict[State, Callable[[Context], Outcome]]:
    from cell.supervisor.fsm import State

    out = {}
    for s in State:
        if not s.terminal:
            out[s] = import_module(f"behaviours.{s.value.lower()}").run
    return out
