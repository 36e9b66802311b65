"""The recipe of the shipped training dataset (cell/scoring/weights/dataset.toml) against its
manifest (cell/scoring/weights/dataset-manifest.json): the same generation settings and
thresholds, and, with the YCB objects at hand, the same objects in the same train/test split.
Nothing is generated here (hours): the recipe's command is in cell/scoring/weights/README.md."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pytest

from cell.config.dataset import DatasetConfig

REPO = Path(__file__).resolve().parents[1]
WEIGHTS = REPO / "cell" / "scoring" / "weights"
# Manifest fields the recipe cannot repeat: the path of the machine that made it, and the fused
# cloud's voxel of the code before views were voxel-downsampled (the recipe's header says why).
NOT_REPEATED = {"objects_dir", "full_cloud_voxel"}


def _recipe(objects_dir: Path | None = None) -> DatasetConfig:
    data = tomllib.loads((WEIGHTS / "dataset.toml").read_text())["dataset"]
    if objects_dir is not None:
        data["objects_dir"] = str(objects_dir)
    return DatasetConfig.model_validate(data)


def _manifest() -> dict:
    return json.loads((WEIGHTS / "dataset-manifest.json").read_text())


def test_recipe_repeats_every_setting_of_the_manifest() -> None:
    man = _manifest()
    made = man["config"]
    recipe = json.loads(_recipe().model_dump_json())
    differ = {
        k: (made[k], recipe.get(k, "<absent>")) for k in made if k not in NOT_REPEATED and recipe.get(k) != made[k]
    }
    assert not differ, differ
    assert recipe["thresholds"] == man["thresholds"]
    assert recipe["cloud_voxel"] == 0.003  # today's voxel of every view and the fused cloud
    assert recipe["objects_dir"] == "../shared/ycb"  # relative to the repository root, where the command runs


@pytest.mark.ycb
def test_recipe_lists_the_manifest_objects_and_split(ycb_path: Path) -> None:
    from cell.dataset.generate import list_dataset_objects

    man = _manifest()
    entries = list_dataset_objects(_recipe(ycb_path), seed=int(man["seed"]))
    got = [(e.library, e.name, e.split) for e in entries]
    want = [(o["library"], o["name"], o["split"]) for o in man["objects"]]
    assert got == want
    assert sum(o["split"] == "train" and o["status"] == "ok" for o in man["objects"]) == 83  # the README's count


def test_the_full_dataset_manifest_is_the_recipe_run_with_todays_code() -> None:
    # dataset-manifest-full.json: the recipe run on 2026-12-21, the dataset of the *_full.pt weights
    man = json.loads((WEIGHTS / "dataset-manifest-full.json").read_text())
    recipe = json.loads(_recipe().model_dump_json())
    differ = {k: (v, recipe.get(k, "<absent>")) for k, v in man["config"].items() if recipe.get(k) != v}
    assert not differ, differ
    assert man["thresholds"] == recipe["thresholds"]
    train = {o["name"] for o in man["objects"] if o["split"] == "train" and o["status"] == "ok"}
    assert len(train) == 96 and man["counts"]["train"]["rows"] == 186830
    # the objects of the first dataset keep their split (repaired meshes only add objects)
    first = {(o["library"], o["name"]): o["split"] for o in _manifest()["objects"]}
    assert all(first[(o["library"], o["name"])] == o["split"] for o in man["objects"])
