"""A stop that a signal asked for (Ctrl-C, SIGTERM, SIGHUP), noted by the command line's handler
(``cell.cli.exits``) beside the exception it raises where the program is.

That exception can be lost: raised inside code whose caller prints and drops what it raises (a
``__del__``, a weakref or garbage-collector callback, a C extension's callback), the run would go
on to its end. The supervisor looks here before each state (``raise_if_requested``) and the
executors once the units that finished together are handed over, so a noted stop ends the round at
its next transition at the latest, as the signal would have."""

from __future__ import annotations

import signal


class Terminated(KeyboardInterrupt):
    """SIGTERM or SIGHUP, raised where the program is, so that it ends as on Ctrl-C: the arm's
    stream stopped (servoStop), the devices closed, the run's files flushed."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


_pending: list[int] = []  # the signals received while the command line's handlers were installed


def note(signum: int) -> None:
    _pending.append(signum)


def clear() -> None:
    _pending.clear()


def stop_for(signum: int) -> KeyboardInterrupt:
    """The exception a signal raises: KeyboardInterrupt for Ctrl-C, else ``Terminated``."""
    return KeyboardInterrupt() if signum == signal.SIGINT else Terminated(signum)


def raise_if_requested() -> None:
    """Raise the first noted signal's exception again: its first raise may have been dropped."""
    if _pending:
        raise stop_for(_pending[0])
