"""`cell backends` and `cell config`: what is installed, what the config resolves to."""

from __future__ import annotations

import typer

from cell.cli.options import ConfigOpt, SetOpt, build_config


def register(app: typer.Typer) -> None:
    @app.command("backends")
    def backends() -> None:
        """List the installed cell backends (entry-point group cell.backends)."""
        from robots.registry import installed_backends

        rows = installed_backends()
        if not rows:
            typer.echo("no backends installed")
        for b in rows:
            width = max(len(r.name) for r in rows)
            typer.echo(f"{b.name:{width}s}  {b.package} {b.version}  ({b.target})")

    @app.command("config")
    def config(config: ConfigOpt = None, set_: SetOpt = None) -> None:
        """Print the resolved configuration as TOML."""
        from cell.config import config_to_toml

        typer.echo(config_to_toml(build_config(config, set_)))
