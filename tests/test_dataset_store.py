"""Shard store and reader: atomic content-addressed shards, version checks, load_crops, labels."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cell.config.dataset import LabelThresholds
from cell.dataset.labels import labels
from cell.dataset.store import (
    FORMAT_VERSION,
    DatasetError,
    content_hash,
    load_crops,
    read_shard,
    write_json_atomic,
    write_shard,
)


def _arrays(m: int, seed: int, obj: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    q_fc = rng.choice([0.0, 1 / 2.0, 1 / 0.4], size=m).astype(np.float32)
    q_gws = rng.random(m).astype(np.float32)
    return {
        "crops": rng.random((m, 16, 3)).astype(np.float32),
        "q_fc": q_fc,
        "q_gws": q_gws,
        "quality": (q_fc + 0.01 * q_gws).astype(np.float32),
        "gamma": np.where(q_fc > 0, 1 / np.maximum(q_fc, 1e-9), np.inf).astype(np.float32),
        "object_index": np.full(m, obj, np.int32),
        "grasp_index": np.arange(m, dtype=np.int32),
        "view_index": (np.arange(m) % 3).astype(np.int16),
        "view_kind": (np.arange(m) % 3 == 2).astype(np.uint8),
        "grasp_pose": np.tile(np.eye(4, dtype=np.float32), (m, 1, 1)),
        "width": np.full(m, 0.05, np.float32),
    }


def _dataset(root: Path) -> tuple[dict, dict]:
    a, b = _arrays(9, 1, 0), _arrays(6, 2, 1)
    sa, sb = write_shard(root, a), write_shard(root, b)
    man = {
        "format_version": FORMAT_VERSION,
        "config": {"n_points": 16},
        "objects": [{"name": "box", "split": "train"}, {"name": "ball", "split": "test"}],
        "shards": [{**sa.as_dict(), "split": "train"}, {**sb.as_dict(), "split": "test"}],
        "thresholds": LabelThresholds().model_dump(),
    }
    write_json_atomic(root / "manifest.json", man)
    return a, b


def test_shard_name_is_content_hash_and_rewrite_is_idempotent(tmp_path: Path) -> None:
    a = _arrays(5, 0, 0)
    s1 = write_shard(tmp_path, a)
    s2 = write_shard(tmp_path, a)
    assert s1.file == s2.file and s1.file.endswith(content_hash(a)[:24] + ".npz")
    assert len(list((tmp_path / "shards").iterdir())) == 1  # no temp file left, no duplicate
    back = read_shard(tmp_path / s1.file, s1.sha256)
    for k, v in a.items():
        np.testing.assert_array_equal(back[k], v)
    b = dict(a, width=a["width"] + 0.001)
    assert write_shard(tmp_path, b).file != s1.file


def test_write_shard_rejects_bad_arrays(tmp_path: Path) -> None:
    a = _arrays(5, 0, 0)
    with pytest.raises(ValueError, match="dtype"):
        write_shard(tmp_path, dict(a, q_fc=a["q_fc"].astype(np.float64)))
    with pytest.raises(ValueError, match="missing"):
        write_shard(tmp_path, {k: v for k, v in a.items() if k != "crops"})


def test_load_crops_filters_split_and_view(tmp_path: Path) -> None:
    a, b = _dataset(tmp_path)
    tr = load_crops(tmp_path, "train", "single")
    assert len(tr) == int((a["view_kind"] == 0).sum())
    assert tr.crops.dtype == np.float32 and tr.crops.shape[1:] == (16, 3)
    np.testing.assert_array_equal(tr.crops, a["crops"][a["view_kind"] == 0])
    assert len(load_crops(tmp_path, "test", "full")) == int((b["view_kind"] == 1).sum())
    assert len(load_crops(tmp_path, "all", "all")) == 15
    assert tr.objects == ["box", "ball"]
    np.testing.assert_array_equal(tr.labels(2), labels(tr.quality, 2))


def test_load_crops_errors_are_clear(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="does not exist"):
        load_crops(tmp_path / "nope")
    with pytest.raises(DatasetError, match="no manifest"):
        load_crops(tmp_path)
    _dataset(tmp_path)
    man = json.loads((tmp_path / "manifest.json").read_text())
    shard = tmp_path / man["shards"][0]["file"]
    shard.write_bytes(shard.read_bytes()[:-10])  # truncated / corrupted
    with pytest.raises(DatasetError, match="corrupt"):
        load_crops(tmp_path)
    with pytest.raises(DatasetError, match="cannot be read"):
        load_crops(tmp_path, verify=False)
    man["format_version"] = 99
    (tmp_path / "manifest.json").write_text(json.dumps(man))
    with pytest.raises(DatasetError, match="format version 99"):
        load_crops(tmp_path)


def test_labels_use_paper_thresholds() -> None:
    q_fc = np.array([1 / 0.4, 1 / 0.45, 1 / 0.5, 1 / 0.8, 1 / 1.2, 1 / 1.6, 1 / 2.0, 0.0])
    q = q_fc + 0.01 * 0.2
    np.testing.assert_array_equal(labels(q, 2), [1, 1, 1, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(labels(q, 3), [2, 2, 2, 1, 1, 0, 0, 0])
    # without the GWS share the threshold levels themselves do not cross (strict comparison)
    np.testing.assert_array_equal(labels(q_fc, 3), [2, 2, 1, 1, 0, 0, 0, 0])
    custom = LabelThresholds(two_class=1.0, three_class=(0.1, 2.3))
    np.testing.assert_array_equal(labels(q, 2, custom), [1, 1, 1, 1, 0, 0, 0, 0])
    with pytest.raises(ValueError, match="classes"):
        labels(q, 4)


def test_a_hand_edited_manifest_is_checked_against_itself_and_its_shards(tmp_path: Path) -> None:
    """A shard listed twice was read twice, a test object's shard relabelled train trained on, a
    wrong count trusted, and a manifest without 'shards' a KeyError traceback."""
    _dataset(tmp_path)
    good = json.loads((tmp_path / "manifest.json").read_text())

    def refused(edit, says: str) -> None:
        man = json.loads(json.dumps(good))
        edit(man)
        (tmp_path / "manifest.json").write_text(json.dumps(man))
        with pytest.raises(DatasetError, match=says):
            load_crops(tmp_path, "all", "all")

    refused(lambda m: m["shards"].append(dict(m["shards"][0])), "listed twice")
    refused(
        lambda m: m["shards"][1].update(split="train", object_index=1), "in split 'train' but its object 1 is in 'test'"
    )
    refused(lambda m: m["shards"][0].update(count=5), "holds 9 rows, the manifest says 5")
    refused(lambda m: m.pop("shards"), "'shards' and 'objects' must be lists")
    refused(lambda m: m["shards"][0].pop("sha256"), r"shards\[0\] needs file, sha256")
    (tmp_path / "manifest.json").write_text(json.dumps(good))
    assert len(load_crops(tmp_path, "all", "all")) == 15
