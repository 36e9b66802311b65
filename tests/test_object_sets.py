"""Named object sets: consistent with the shipped dataset manifest, drawn from by the scene, bad names
rejected with the field named."""

from __future__ import annotations

import json
import sys
from importlib import resources

import numpy as np
import pytest

from cell.cli import app
from cell.cli.exits import run_cli
from cell.config import ConfigError, load_config
from cell.config.object_sets import OBJECT_SETS, get_object_set


def _manifest_ycb(split: str) -> set[str]:
    text = resources.files("cell.scoring").joinpath("weights/dataset-manifest.json").read_text()
    objs = json.loads(text)["objects"]
    return {o["name"] for o in objs if o["library"] == "ycb" and o["split"] == split and o["status"] == "ok"}


def test_ycb_sets_lie_in_the_shipped_training_split():
    # trained on (ycb-train) and never seen (ycb-novel) by the shipped weights; fixed lists, so a
    # dataset that repairs more meshes may add objects to a split but the sets stay as they were
    train, novel = set(get_object_set("ycb-train").names), set(get_object_set("ycb-novel").names)
    assert len(train) == 32 and len(novel) == 9
    assert train <= _manifest_ycb("train")
    assert novel <= _manifest_ycb("test")
    assert not train & novel


@pytest.mark.ycb
def test_every_named_set_exists_in_the_ycb_folder(ycb_path):
    from robots.sim.objects import find_object, list_objects

    specs = list_objects("ycb", ycb_path)
    for s in OBJECT_SETS.values():
        assert s.library == "ycb"
        for n in s.names:
            find_object(specs, n)  # raises, naming the object, if missing


@pytest.mark.ycb
def test_pile_draws_only_from_the_named_set(ycb_path):
    from cell.experiment.sim.scenes import choose_specs

    cfg = load_config(None, ["scene.named_set=ycb-novel", f"scene.objects_dir={ycb_path}", "scene.objects=5"])
    assert cfg.scene.object_set == "ycb" and cfg.scene.object_names is None
    drawn = [s.name for seed in range(6) for s in choose_specs(cfg.scene, np.random.default_rng(seed))]
    assert set(drawn) <= set(get_object_set("ycb-novel").names) and len(set(drawn)) > 3


def test_single_protocol_takes_the_set_in_turn():
    cfg = load_config(None, ["scene.named_set=ycb-novel", "scene.protocol=single"])
    assert cfg.scene.object_names == list(get_object_set("ycb-novel").names)


def test_bad_named_set_names_the_field_and_the_known_sets(monkeypatch, capsys, tmp_path):
    with pytest.raises(ConfigError, match=r"named_set.*'nope'.*ycb-train"):
        load_config(None, ["scene.named_set=nope"])
    with pytest.raises(ConfigError, match="not object_set 'procedural'"):
        load_config(None, ["scene.named_set=ycb-train", "scene.object_set=procedural"])
    argv = ["cell", "run", "--object-set", "nope", "--rounds", "1", "--no-rerun", "--out", str(tmp_path / "r")]
    monkeypatch.setattr(sys, "argv", argv)
    assert run_cli(app) == 2
    err = capsys.readouterr().err
    assert "unknown named object set 'nope'" in err and "Traceback" not in err
    assert not (tmp_path / "r").exists()
