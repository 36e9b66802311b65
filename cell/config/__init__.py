"""One typed, validated configuration for the whole cell: a TOML file plus `a.b=value` overrides.

Each stage owns one section model in its own module here; ``CellConfig`` assembles them.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Any

import tomli_w
from pydantic import Field, ValidationError

from cell.config.base import Section
from cell.config.hardware import HardwareConfig
from cell.config.perception import PerceptionConfig, SamplingConfig
from cell.config.planning import PlanningConfig
from cell.config.scoring import ScoringConfig
from cell.config.sim import CameraConfig, GripperConfig, RobotConfig, SceneConfig, SimConfig, WorldConfig
from cell.config.supervisor import SupervisorConfig
from cell.fileio import write_text_atomic


class ConfigError(ValueError):
    """A config file or override is malformed; the message names the file, field and value."""


class CellConfig(Section):
    backend: str = Field("pybullet", description="name of the backend entry point (cell.backends)")
    robot: RobotConfig = RobotConfig()
    gripper: GripperConfig = GripperConfig()
    camera: CameraConfig = CameraConfig()
    extra_cameras: list[CameraConfig] = []
    world: WorldConfig = WorldConfig()  # table, floor, pedestal, bin: what the sim builds and the planner avoids
    scene: SceneConfig = SceneConfig()
    sim: SimConfig = SimConfig()
    hardware: HardwareConfig = HardwareConfig()
    supervisor: SupervisorConfig = SupervisorConfig()
    planning: PlanningConfig = PlanningConfig()
    scoring: ScoringConfig = ScoringConfig()
    perception: PerceptionConfig = PerceptionConfig()
    sampling: SamplingConfig = SamplingConfig()


def _format_errors(err: ValidationError, source: str) -> str:
    lines = [f"invalid configuration ({source}):"]
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"])
        value = e.get("input")
        lines.append(f"  {loc} = {value!r}: {e['msg']}")
    return "\n".join(lines)


def _parse_value(text: str) -> Any:
    """Override values are TOML/JSON literals where they parse, plain strings otherwise."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        pass
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def apply_overrides(data: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Apply ``section.field=value`` strings to a nested dict (returns the same dict)."""
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"override {item!r} is not of the form section.field=value")
        key, raw = item.split("=", 1)
        parts = key.strip().split(".")
        node = data
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ConfigError(f"override {item!r}: {p!r} is not a section")
        node[parts[-1]] = _parse_value(raw.strip())
    return data


def load_config(path: str | Path | None = None, overrides: list[str] | None = None) -> CellConfig:
    """Load a config from an optional TOML file and overrides; raise ConfigError on bad input."""
    data: dict[str, Any] = {}
    source = "defaults"
    if path is not None:
        p = Path(path)
        source = str(p)
        if not p.is_file():
            raise ConfigError(f"config file {p} does not exist")
        try:
            data = tomllib.loads(p.read_text())
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"config file {p} is not valid TOML: {exc}") from exc
    if overrides:
        data = apply_overrides(data, overrides)
        source += " + overrides"
    try:
        return CellConfig.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(_format_errors(exc, source)) from None


def config_to_toml(cfg: CellConfig) -> str:
    return tomli_w.dumps(cfg.model_dump(mode="json", exclude_none=True))


def write_atomic(path: str | Path, text: str) -> None:
    """Write a text file atomically (kept here for callers of the config API)."""
    write_text_atomic(path, text)


__all__ = [
    "CameraConfig",
    "CellConfig",
    "ConfigError",
    "GripperConfig",
    "RobotConfig",
    "SceneConfig",
    "SimConfig",
    "SupervisorConfig",
    "apply_overrides",
    "config_to_toml",
    "load_config",
    "write_atomic",
]
