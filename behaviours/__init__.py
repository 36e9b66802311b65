"""One behaviour per FSM state; each module has one entry point ``run(ctx) -> Outcome``.

Behaviours reach hardware only through the ``robots.hal`` devices in ``ctx.hw`` and the
algorithms only through ``ctx.stages``. ``cell.supervisor.runner.default_behaviours()`` collects them.
"""
