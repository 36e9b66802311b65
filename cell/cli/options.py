"""Options shared by several commands, and the config they build."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cell.config import CellConfig, load_config

ConfigOpt = Annotated[Path | None, typer.Option("--config", "-c", help="TOML config file")]
SetOpt = Annotated[
    list[str] | None, typer.Option("--set", help="override a config field, e.g. --set camera.depth_noise=true")
]


def build_config(config: Path | None, overrides: list[str] | None, **fields: object) -> CellConfig:
    """Config from file + --set overrides + explicit command-line options (which win)."""
    extra = [f"{k}={_toml_literal(v)}" for k, v in fields.items() if v is not None]
    return load_config(config, list(overrides or []) + extra)


def _toml_literal(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, Path):
        v = str(v)
    return '"' + str(v).replace("\\", "\\\\").replace('"', '\\"') + '"'
