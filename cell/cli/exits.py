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
        app(standalone_mode=False)
    except SystemExit as exc:
        return int(exc.code or 0)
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
        if type(exc).__name__ == "Abort":
            return 1
        raise
    return 0
