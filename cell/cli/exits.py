"""Turn expected errors (bad config, bad input files, hardware faults) into one clear line and an
exit code."""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
from collections.abc import Iterator
from types import FrameType

import typer

from cell import stop_request
from cell.stop_request import Terminated

# a service manager, docker, tmux or a closed terminal end a run with these, not with Ctrl-C
ENDING_SIGNALS = (signal.SIGTERM, signal.SIGHUP)


_received: list[int] = []  # the signals that ended this run (typer turns the interrupt into exit 130)


def _on_signal(signum: int, frame: FrameType | None) -> None:
    _received.append(signum)
    stop_request.note(signum)  # for the supervisor's next transition, should this raise be dropped
    if signum == signal.SIGINT:
        signal.default_int_handler(signum, frame)
    raise Terminated(signum)


@contextlib.contextmanager
def _signals_interrupt() -> Iterator[None]:
    """Ctrl-C, SIGTERM and SIGHUP raise where the program is, each noted. A signal set to
    something else before (``nohup``'s ignored SIGHUP) keeps it."""
    if threading.current_thread() is not threading.main_thread():  # handlers live in the main thread
        yield
        return
    _received.clear()  # before the handlers: a signal at once is this run's
    stop_request.clear()
    previous = {}
    try:
        for s in (signal.SIGINT, *ENDING_SIGNALS):
            current = signal.getsignal(s)
            if current in (signal.SIG_DFL, signal.default_int_handler):
                previous[s] = signal.signal(s, _on_signal)
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        stop_request.clear()  # after the handlers are gone: a later run in this process starts without it


def _interrupted(signum: int) -> int:
    if signum == signal.SIGINT:
        print("interrupted", file=sys.stderr)
        return 130
    print(f"terminated ({signal.Signals(signum).name})", file=sys.stderr)
    return 128 + signum  # what the shell reports for a process the signal ended


def run_cli(app: typer.Typer) -> int:
    from cell.config import ConfigError
    from cell.errors import UserError
    from robots.errors import HardwareError, SetupError

    try:
        with _signals_interrupt():
            # without standalone mode, click returns the code of a ``typer.Exit(code)`` instead of exiting
            code = app(standalone_mode=False)
        if _received:  # typer turned the interrupt into a plain exit 130
            return _interrupted(_received[0])
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except (UserError, ConfigError, HardwareError, SetupError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a full disk, a read-only folder, a file where a folder should be
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"error: {where}{exc.strerror or exc} (a run's rows written so far are kept)", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        return _interrupted(exc.signum if isinstance(exc, Terminated) else signal.SIGINT)
    except Exception as exc:
        # Usage errors of the command-line parser (typer vendors its own click, so match by
        # behaviour rather than by class): print click's message, keep its exit code.
        if callable(getattr(exc, "show", None)) and isinstance(getattr(exc, "exit_code", None), int):
            exc.show()
            return int(exc.exit_code)
        if type(exc).__name__ == "Abort":  # click turns Ctrl-C into Abort: 130, as the shell would
            ctx = exc.__context__
            if isinstance(ctx, KeyboardInterrupt):
                return _interrupted(ctx.signum if isinstance(ctx, Terminated) else signal.SIGINT)
            print("aborted", file=sys.stderr)
            return 1
        raise
    return code if isinstance(code, int) else 0
