"""Turn expected errors (bad config, bad input files, hardware faults) into one clear line and an
exit code."""

from __future__ import annotations

import sys

import typer


def run_cli(app: typer.Typer) -> int:
    from cell.config import ConfigError
    from cell.errors import UserError
    from robots.errors import HardwareError, SetupError

    try:
        # without standalone mode, click returns the code of a ``typer.Exit(code)`` instead of exiting
        code = app(standalone_mode=False)
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except (UserError, ConfigError, HardwareError, SetupError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except Exception as exc:
        # Usage errors of the command-line parser (typer vendors its own click, so match by
        # behaviour rather than by class): print click's message, keep its exit code.
        if callable(getattr(exc, "show", None)) and isinstance(getattr(exc, "exit_code", None), int):
            exc.show()
            return int(exc.exit_code)
        if type(exc).__name__ == "Abort":  # click turns Ctrl-C into Abort: 130, as the shell would
            interrupted = isinstance(exc.__context__, KeyboardInterrupt)
            print("interrupted" if interrupted else "aborted", file=sys.stderr)
            return 130 if interrupted else 1
        raise
    return code if isinstance(code, int) else 0
