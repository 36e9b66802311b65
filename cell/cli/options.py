"""Options shared by several commands (the config they build: ``cell.config.build_config``)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cell.config import build_config

__all__ = ["ConfigOpt", "SetOpt", "build_config"]

ConfigOpt = Annotated[Path | None, typer.Option("--config", "-c", help="TOML config file")]
SetOpt = Annotated[
    list[str] | None, typer.Option("--set", help="override a config field, e.g. --set camera.depth_noise=true")
]
