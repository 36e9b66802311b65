"""One typed, validated configuration for the whole cell: a TOML file plus `a.b=value` overrides.

The device sections (robot, gripper, camera, world, sim, hardware) are the device layer's own
(``robots.settings.CellSettings``); each stage above owns one section model in its own module here,
and ``CellConfig`` assembles them.
"""

from __future__ import annotations

import json
import os
import tomllib
from pathlib import Path
from typing import Any

import tomli_w
from pydantic import ValidationError, model_validator

from cell.config.calibration import CalibrationConfig
from cell.config.perception import PerceptionConfig, SamplingConfig, work_area_crop
from cell.config.planning import PlanningConfig
from cell.config.scene import SceneConfig
from cell.config.scoring import ScoringConfig
from cell.config.supervisor import SupervisorConfig
from robots.settings import CellSettings


class ConfigError(ValueError):
    """A config file or override is malformed; the message names the file, field and value."""


class CellConfig(CellSettings):
    @model_validator(mode="before")
    @classmethod
    def _work_area_moved(cls, data: Any) -> Any:
        """Run folders written before the work area moved from [scene] to [world] still load."""
        if isinstance(data, dict) and isinstance(data.get("scene"), dict):
            scene = dict(data["scene"])
            moved = {k: scene.pop(k) for k in ("work_area_center", "work_area_size") if k in scene}
            if moved:
                world = dict(data.get("world") or {})
                data = {**data, "scene": scene, "world": {**moved, **world}}
        return data

    @model_validator(mode="after")
    def _crop_follows_the_world(self) -> CellConfig:
        """``perception.crop_source = "world"``: the crop is the work area's, wherever [world] puts it
        (a fixed default box left a moved work area's objects out of the cloud)."""
        if self.perception.crop_source == "world":
            lo, hi = work_area_crop(self.world, float(self.world.table_top_z))
            if (lo, hi) != (self.perception.crop_min, self.perception.crop_max):
                self.perception = self.perception.model_copy(update={"crop_min": lo, "crop_max": hi})
        return self

    scene: SceneConfig = SceneConfig()
    supervisor: SupervisorConfig = SupervisorConfig()
    planning: PlanningConfig = PlanningConfig()
    scoring: ScoringConfig = ScoringConfig()
    perception: PerceptionConfig = PerceptionConfig()
    sampling: SamplingConfig = SamplingConfig()
    calibration: CalibrationConfig = CalibrationConfig()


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


# The fields that name a file or folder. A relative one in a config file is relative to that file's
# folder (a lab's calib/ beside its config), one given with --set to the working directory; both are
# made absolute when loaded, so a run folder's config.toml reads the same from anywhere. '' (the
# collision cache's "a temporary folder") is not a path.
PATH_FIELDS: tuple[tuple[str, ...], ...] = (
    ("hardware", "realsense", "extrinsics_file"),
    ("hardware", "shadow_log"),
    ("sim", "collision_cache"),
    ("scoring", "weights"),
    ("scene", "objects_dir"),
)


def relative_paths(data: dict[str, Any]) -> dict[str, str]:
    """The path fields of a config's data that hold a relative path: {"a.b.c": value}."""
    found: dict[str, str] = {}
    for keys in PATH_FIELDS:
        node: Any = data
        for k in keys:
            node = node.get(k) if isinstance(node, dict) else None
        if isinstance(node, str) and node and not Path(node).is_absolute():
            found[".".join(keys)] = node
    return found


def resolve_paths(data: dict[str, Any], base: Path) -> dict[str, Any]:
    """Make the relative path fields of ``data`` absolute against ``base`` (the same dict)."""
    for key, value in relative_paths(data).items():
        *sections, name = key.split(".")
        node = data
        for s in sections:
            node = node[s]
        node[name] = os.path.abspath(base / Path(value).expanduser())  # abspath: no symlinks followed
    return data


def read_config_file(p: Path) -> dict[str, Any]:
    """A config file's TOML as it is written (paths not resolved); ConfigError names the file."""
    if not p.is_file():
        raise ConfigError(f"config file {p} does not exist")
    try:
        return tomllib.loads(p.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise ConfigError(f"config file {p} is not UTF-8 text (byte {exc.start})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {p} is not valid TOML: {exc}") from exc


def load_config(path: str | Path | None = None, overrides: list[str] | None = None) -> CellConfig:
    """Load a config from an optional TOML file and overrides; raise ConfigError on bad input.
    Relative paths are resolved: the file's against its folder, the overrides' against the cwd."""
    data: dict[str, Any] = {}
    source = "defaults"
    if path is not None:
        p = Path(path)
        source = str(p)
        data = resolve_paths(read_config_file(p), p.absolute().parent)
    if overrides:
        data = apply_overrides(data, overrides)
        source += " + overrides"
    data = resolve_paths(data, Path.cwd())  # what is still relative came from an override
    try:
        return CellConfig.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(_format_errors(exc, source)) from None


def config_to_toml(cfg: CellConfig) -> str:
    return tomli_w.dumps(cfg.model_dump(mode="json", exclude_none=True))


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


__all__ = [
    "CellConfig",
    "build_config",
    "ConfigError",
    "SceneConfig",
    "SupervisorConfig",
    "apply_overrides",
    "config_to_toml",
    "load_config",
    "read_config_file",
    "relative_paths",
    "resolve_paths",
]
