from __future__ import annotations

from pathlib import Path

import pytest

from cell.config import CellConfig, ConfigError, config_to_toml, load_config
from robots.fileio import write_text_atomic


def test_defaults_validate_and_round_trip(tmp_path: Path) -> None:
    cfg = load_config()
    assert isinstance(cfg, CellConfig)
    p = tmp_path / "c.toml"
    write_text_atomic(p, config_to_toml(cfg))
    assert load_config(p) == cfg


def test_overrides_apply_with_types() -> None:
    cfg = load_config(overrides=["scene.objects=7", "camera.depth_noise=true", "scene.object_set=ycb"])
    assert cfg.scene.objects == 7 and cfg.camera.depth_noise is True and cfg.scene.object_set == "ycb"


@pytest.mark.parametrize(
    ("override", "needle"),
    [
        ("camera.width=-3", "camera.width = -3"),
        ("scene.object_set=lego", "scene.object_set = 'lego'"),
        ("scene.nonsense=1", "scene.nonsense"),
        ("camera.far=0.05", "camera.far"),
    ],
)
def test_bad_values_name_field_and_value(override: str, needle: str) -> None:
    with pytest.raises(ConfigError) as err:
        load_config(overrides=[override])
    assert needle in str(err.value)


def test_bad_file_is_named(tmp_path: Path) -> None:
    p = tmp_path / "broken.toml"
    p.write_text("[scene\nobjects = 3")
    with pytest.raises(ConfigError, match="broken.toml"):
        load_config(p)
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "missing.toml")


def test_override_without_equals() -> None:
    with pytest.raises(ConfigError, match="section.field=value"):
        load_config(overrides=["scene.objects"])


def test_atomic_write_keeps_old_file_on_failure(tmp_path: Path) -> None:
    p = tmp_path / "out.txt"
    write_text_atomic(p, "first")

    class Boom:
        def __str__(self) -> str:
            raise RuntimeError("boom")

    with pytest.raises(TypeError):
        write_text_atomic(p, Boom())  # type: ignore[arg-type]
    assert p.read_text() == "first"
    assert [f.name for f in tmp_path.iterdir()] == ["out.txt"]


@pytest.mark.parametrize("value", ["true", '"0.3"'])
def test_a_number_field_refuses_a_bool_or_a_string(value: str) -> None:
    """A review's case: ``velocity_scale = true`` loaded as 1.0 (full speed), ``"0.3"`` as 0.3."""
    from cell.config import ConfigError

    with pytest.raises(ConfigError, match=r"robot.velocity_scale = .*: a number is wanted here"):
        load_config(None, [f"robot.velocity_scale={value}"])
    assert load_config(None, ["robot.velocity_scale=1"]).robot.velocity_scale == 1.0  # an int is a number


def test_relative_paths_in_a_config_file_are_its_folders(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Review 32a, finding 2: a relative ``extrinsics_file`` was opened against the working
    directory, so a run started elsewhere read another cell's calibration. A path in a file is now
    relative to the file's folder, one given with --set to the working directory; both absolute."""
    lab, elsewhere = tmp_path / "lab", tmp_path / "elsewhere"
    lab.mkdir()
    elsewhere.mkdir()
    (lab / "cell.toml").write_text(
        '[hardware]\nshadow_log = "logs/shadow.jsonl"\n'
        + '[hardware.realsense]\nextrinsics_file = "calib/T_world_camera.json"\n'
        + '[scoring]\nweights = "/abs/w.pt"\n'
        + '[scene]\nobjects_dir = "~/ycb"\n'
    )
    monkeypatch.chdir(elsewhere)
    cfg = load_config(Path("../lab/cell.toml"), ['sim.collision_cache="../cache"'])
    assert cfg.hardware.realsense.extrinsics_file == str(lab / "calib" / "T_world_camera.json")
    assert cfg.hardware.shadow_log == str(lab / "logs" / "shadow.jsonl")
    assert cfg.sim.collision_cache == str(tmp_path / "cache")  # --set: the working directory's
    assert cfg.scoring.weights == "/abs/w.pt"
    assert cfg.scene.objects_dir == str(Path("~/ycb").expanduser())
    assert load_config().sim.collision_cache == ""  # '' is a temporary folder, not a path
    # the dump (a run folder's config.toml) reads the same from anywhere
    write_text_atomic(tmp_path / "run" / "config.toml", config_to_toml(cfg))
    monkeypatch.chdir(tmp_path)
    assert load_config(tmp_path / "run" / "config.toml") == cfg
