"""Dataset generation end to end on tiny meshes: manifest, skips with reasons, determinism,
resume after an interruption, refusal to mix settings or versions, workers, CLI."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import trimesh

from cell.config.dataset import DatasetConfig
from cell.dataset.generate import generate
from cell.dataset.store import DatasetError, load_crops
from cell.grasping.crop import closing_area_mask
from cell.grasping.hand import ROBOTIQ_2F85
from robots.settings.devices import CameraConfig

URDF = """<?xml version="1.0"?>
<robot name="{name}"><link name="base_link">
<inertial><mass value="0.1"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>
<visual><geometry><mesh filename="{name}/mesh.obj"/></geometry></visual>
<collision><geometry><mesh filename="{name}/mesh.obj"/></geometry></collision>
</link></robot>
"""


def _library(root: Path) -> Path:
    """A YCB-layout folder: two good objects, an open bowl and a box too big for the hand."""
    bowl = trimesh.creation.icosphere(subdivisions=3, radius=0.03)
    bowl.update_faces(bowl.triangles_center[:, 2] < 0)
    meshes = {
        "box_a": trimesh.creation.box(extents=[0.04, 0.05, 0.03]),
        "can_b": trimesh.creation.cylinder(radius=0.02, height=0.06, sections=48),
        "bowl_c": bowl,
        "crate_d": trimesh.creation.box(extents=[0.2, 0.2, 0.2]),
    }
    for name, m in meshes.items():
        (root / name).mkdir(parents=True)
        m.export(root / name / "mesh.obj")
        (root / f"{name}.urdf").write_text(URDF.format(name=name))
    return root


@pytest.fixture(scope="module")
def lib(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _library(tmp_path_factory.mktemp("objects"))


def _cfg(lib: Path, **kw: object) -> DatasetConfig:
    base = dict(
        object_sets=["ycb"],
        objects_dir=str(lib),
        grasps_per_object=16,
        views=2,
        view_distance=(0.25, 0.3),
        camera=CameraConfig(width=200, height=150, depth_noise=True),
        n_points=128,
        min_points=20,
        test_fraction=0.4,
    )
    base.update(kw)
    return DatasetConfig(**base)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def first(lib: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("ds") / "a"
    return out, generate(_cfg(lib), out, seed=3, progress=False)


def test_manifest_counts_skips_and_rows(first: tuple[Path, dict]) -> None:
    out, man = first
    status = {o["name"]: o for o in man["objects"]}
    assert status["box_a"]["status"] == "ok" and status["can_b"]["status"] == "ok"
    assert "watertight" in status["bowl_c"]["reason"]
    assert "too large" in status["crate_d"]["reason"]
    assert {s["name"] for s in man["skipped"]} == {"bowl_c", "crate_d"}
    assert man["skipped_counts"] == {"skipped": 2}
    assert {o["split"] for o in man["objects"]} == {"train", "test"}  # split by object
    rows = load_crops(out, "all", "all")
    assert len(rows) == sum(man["counts"][s]["rows"] for s in ("train", "test")) > 0
    np.testing.assert_allclose(rows.quality, rows.q_fc + 0.01 * rows.q_gws, rtol=1e-6)
    assert set(np.unique(rows.view_kind)) == {0, 1}
    assert rows.crops.shape[1:] == (128, 3)
    for c in rows.crops[:50]:
        assert closing_area_mask(c.astype(float), ROBOTIQ_2F85).all()
    assert len(np.unique(rows.gamma)) >= 4  # balanced over friction levels, not all perfect
    # per-split rows land in their split only
    for split in ("train", "test"):
        part = load_crops(out, split, "all")
        names = {part.objects[i] for i in np.unique(part.object_index)}
        assert all(status[n]["split"] == split for n in names)
    assert man["software"]["numpy"] == np.__version__


def test_same_seed_same_shards_and_resume_after_interruption(
    lib: Path, first: tuple[Path, dict], tmp_path: Path
) -> None:
    _, man = first
    out = tmp_path / "b"
    generate(_cfg(lib), out, seed=3, progress=False)
    again = json.loads((out / "manifest.json").read_text())
    assert [s["file"] for s in again["shards"]] == [s["file"] for s in man["shards"]]
    # simulate a crash: manifest not yet written, one unit unrecorded, a half-written shard,
    # an orphan shard (renamed before its record)
    (out / "manifest.json").unlink()
    rec = next(p for p in sorted((out / "units").glob("*.json")) if json.loads(p.read_text())["shard"])
    done = json.loads(rec.read_text())
    rec.unlink()
    (out / "shards" / ".tmp-half.npz").write_bytes(b"PK\x03\x04 truncated")
    (out / ".manifest.json.k3j2h1gf.json").write_text("{")  # write_atomic's temporary, cut short
    shutil.copy(out / done["shard"]["file"], out / "shards" / "0123456789abcdef01234567.npz")
    # a lab's own files in the folder are not this writer's to delete (a rerun deleted every dot-file)
    (out / ".gitignore").write_text("*.npz\n")
    (out / "units" / ".README").write_text("notes")
    (out / ".dvc").mkdir()
    with pytest.raises(DatasetError, match="resume"):
        load_crops(out)
    resumed = generate(_cfg(lib), out, seed=3, progress=False)
    assert [s["file"] for s in resumed["shards"]] == [s["file"] for s in man["shards"]]
    assert sorted(p.name for p in (out / "shards").iterdir()) == sorted(Path(s["file"]).name for s in man["shards"])
    assert not (out / ".manifest.json.k3j2h1gf.json").exists()
    assert (out / ".gitignore").is_file() and (out / "units" / ".README").is_file() and (out / ".dvc").is_dir()
    # a damaged shard is noticed and its object redone
    shard = out / man["shards"][0]["file"]
    shard.write_bytes(b"garbage")
    fixed = generate(_cfg(lib), out, seed=3, progress=False)
    assert fixed["shards"] == resumed["shards"]
    load_crops(out, "all", "all")
    # another seed gives other shards
    other = generate(_cfg(lib), tmp_path / "c", seed=4, progress=False)
    assert [s["file"] for s in other["shards"]] != [s["file"] for s in man["shards"]]


def test_refuses_to_mix_settings_or_versions(lib: Path, first: tuple[Path, dict], tmp_path: Path) -> None:
    out, _ = first
    with pytest.raises(DatasetError, match="other settings.*views"):
        generate(_cfg(lib, views=3), out, seed=3, progress=False)
    with pytest.raises(DatasetError, match="other settings.*seed"):
        generate(_cfg(lib), out, seed=4, progress=False)
    changed = tmp_path / "changed"
    shutil.copytree(out, changed)
    head = json.loads((changed / "dataset.json").read_text())
    (changed / "dataset.json").write_text(json.dumps({**head, "code": "another-generator"}))
    with pytest.raises(DatasetError, match="other settings.*code"):
        generate(_cfg(lib), changed, seed=3, progress=False)
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("hello")
    with pytest.raises(DatasetError, match="not a cell dataset"):
        generate(_cfg(lib), foreign, seed=3, progress=False)
    old = tmp_path / "old"
    old.mkdir()
    (old / "dataset.json").write_text(json.dumps({"format_version": 0}))
    with pytest.raises(DatasetError, match="format version 0"):
        generate(_cfg(lib), old, seed=3, progress=False)


@pytest.mark.slow
def test_two_workers_give_the_same_shards_and_a_killed_worker_is_retried(
    lib: Path, first: tuple[Path, dict], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from cell.dataset.generate import RETRIES
    from cell.executor.probe import DIE_ONCE_ENV

    _, man = first
    # the unit of can_b SIGKILLs its worker process the first time it runs
    key = "unit-{:06d}-ycb-can_b".format([o["name"] for o in man["objects"]].index("can_b"))
    monkeypatch.setenv(DIE_ONCE_ENV, f"{tmp_path}|{key}")
    seen: list[int] = []
    out = tmp_path / "w2"
    m2 = generate(_cfg(lib), out, seed=3, workers=2, progress=False, on_unit=lambda r: seen.append(r["unit"]))
    assert (tmp_path / f"{key}.started").exists()  # the worker really died
    assert m2["shards"] == man["shards"] and m2["counts"] == man["counts"]
    assert sorted(seen) == [0, 1, 2, 3]  # every unit delivered exactly once
    retried = [json.loads(ln) for ln in (out / RETRIES).read_text().splitlines()]
    assert key in {r["unit"] for r in retried}
    assert all(r["reason"] == "worker process died" for r in retried)
    assert sorted(p.name for p in (out / "shards").iterdir()) == sorted(Path(s["file"]).name for s in man["shards"])
    assert len(list((out / "units").glob("*.json"))) == 4


def test_cli_generate_and_stats(lib: Path, tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from cell.cli import app

    out = tmp_path / "cli"
    runner = CliRunner()
    args = [
        "dataset",
        "generate",
        "--objects-dir",
        str(lib),
        "--grasps-per-object",
        "6",
        "--views",
        "1",
        "--out",
        str(out),
        "--seed",
        "1",
        "--quiet",
        "--set",
        "camera.width=160",
        "--set",
        "camera.height=120",
        "--set",
        "min_points=10",
        "--set",
        "view_distance=[0.25, 0.3]",
    ]
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    assert "train rows" in r.output
    r = runner.invoke(app, ["dataset", "stats", str(out), "--json"])
    assert r.exit_code == 0, r.output
    stats = json.loads(r.output)
    assert stats["format_version"] == 1 and len(stats["skipped"]) == 2
    r = runner.invoke(app, ["dataset", "stats", str(out)])
    assert "skipped ycb/bowl_c" in r.output


@pytest.mark.ycb
def test_ycb_scan_gives_balanced_scored_rows(ycb_path: Path, tmp_path: Path) -> None:
    cfg = DatasetConfig(
        object_sets=["ycb"],
        objects_dir=str(ycb_path),
        object_names=["banana"],
        grasps_per_object=24,
        views=1,
        camera=CameraConfig(width=320, height=240, depth_noise=True),
        view_distance=(0.4, 0.5),
        cloud_voxel=0.002,
        n_points=256,
        test_fraction=0.0,
    )
    man = generate(cfg, tmp_path / "ycb", seed=0, progress=False)
    assert man["objects"][0]["status"] == "ok", man["objects"][0]
    rows = load_crops(tmp_path / "ycb", "train", "all")
    levels = man["counts"]["train"]["full"]["q_fc_level"]
    assert sum(v > 0 for v in levels.values()) >= 6, levels  # the sweep's levels are populated
    assert len(rows) > 24 and np.all(rows.q_gws >= 0) and np.all(np.isfinite(rows.quality))


def test_object_selection_and_split(lib: Path) -> None:
    from cell.dataset.generate import list_dataset_objects

    objs = list_dataset_objects(_cfg(lib, test_objects=["can_b"]), seed=0)
    assert [o.name for o in objs] == ["bowl_c", "box_a", "can_b", "crate_d"]
    assert [o.split for o in objs] == ["train", "train", "test", "train"]
    a = list_dataset_objects(_cfg(lib), seed=1)
    assert a == list_dataset_objects(_cfg(lib), seed=1)  # deterministic
    assert sum(o.split == "test" for o in a) == 2  # round(0.4 * 4)
    procedural = list_dataset_objects(DatasetConfig(object_sets=["procedural"], procedural_count=5), seed=0)
    assert len(procedural) == 5 and {o.library for o in procedural} == {"procedural"}
    with pytest.raises(DatasetError, match="not found"):
        list_dataset_objects(_cfg(lib, object_names=["nope"]), seed=0)


def test_worker_finds_builtin_objects_by_name_and_refuses_a_missing_file(tmp_path: Path) -> None:
    """On another node the header's URDF path may not exist: built-in sets are found again by
    name; a missing YCB-layout file fails the unit instead of recording a skip."""
    from cell.dataset.generate import ObjectEntry, _local_entry
    from robots.sim.objects import list_objects

    spec = list_objects("primitives")[0]
    moved = _local_entry(ObjectEntry(spec.name, "primitives", str(tmp_path / "gone.urdf"), 1.0, "train"))
    assert Path(moved.urdf) == Path(spec.urdf) and moved.name == spec.name
    with pytest.raises(DatasetError, match="same path"):
        _local_entry(ObjectEntry("mug", "ycb", str(tmp_path / "mug.urdf"), 1.0, "train"))


def test_cli_refuses_bad_executor_options(lib: Path, tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from cell.cli import app

    base = ["dataset", "generate", "--objects-dir", str(lib), "--out", str(tmp_path / "d"), "--quiet"]
    for extra, msg in (
        (["--executor", "slurm"], "--executor 'slurm'"),
        (["--workers", "2", "--address", "h:6379"], "with --executor ray"),
    ):
        r = CliRunner().invoke(app, base + extra)
        assert r.exit_code != 0 and msg in str(r.exception or r.output)
    assert not (tmp_path / "d").exists()


def _object(root: Path, name: str, mesh: trimesh.Trimesh, visual: str | None = None) -> None:
    """One YCB-layout object; ``visual``: the text of a separate visual mesh file."""
    (root / name).mkdir(parents=True, exist_ok=True)
    mesh.export(root / name / "mesh.obj")
    urdf = URDF.format(name=name)
    if visual is not None:
        (root / name / "visual.obj").write_text(visual)
        urdf = urdf.replace(
            f'<visual><geometry><mesh filename="{name}/mesh.obj"',
            f'<visual><geometry><mesh filename="{name}/visual.obj"',
        )
    (root / f"{name}.urdf").write_text(urdf)


def test_a_rerun_regenerates_the_objects_whose_files_changed(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    """A rerun into the same --out kept every unit with a record: an edited mesh's old rows, and
    the skip of a mesh since repaired, in a manifest that called the dataset complete."""
    root = tmp_path / "objects"
    _object(root, "box_a", trimesh.creation.box(extents=[0.04, 0.05, 0.03]))
    _object(root, "can_b", trimesh.creation.cylinder(radius=0.02, height=0.06, sections=32))
    _object(
        root, "worn_c", trimesh.creation.box(extents=[0.03, 0.04, 0.05]), visual="v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n"
    )
    cfg = _cfg(root, grasps_per_object=6, views=1, test_fraction=0.0)
    out = tmp_path / "ds"
    m1 = generate(cfg, out, seed=1, progress=False)
    first = {o["name"]: o for o in m1["objects"]}
    assert first["worn_c"]["status"] == "skipped" and "cannot be read" in first["worn_c"]["reason"]
    old_shards = {s["object_index"]: s["file"] for s in m1["shards"]}
    # the lab re-exports box_a and repairs worn_c's visual mesh; can_b is left alone
    _object(root, "box_a", trimesh.creation.box(extents=[0.03, 0.05, 0.04]))
    trimesh.creation.box(extents=[0.03, 0.04, 0.05]).export(root / "worn_c" / "visual.obj")
    redone: list[str] = []
    caplog.set_level("WARNING", logger="cell.dataset.generate")
    m2 = generate(cfg, out, seed=1, progress=False, on_unit=lambda r: redone.append(r["name"]))
    assert sorted(redone) == ["box_a", "worn_c"]
    said = [r.getMessage() for r in caplog.records if r.getMessage().startswith("regenerating")]
    assert any("ycb/box_a: box_a/mesh.obj changed" in s for s in said), said
    assert any("ycb/worn_c: worn_c/visual.obj changed" in s and "it was skipped" in s for s in said), said
    assert [o["status"] for o in m2["objects"]] == ["ok", "ok", "ok"]
    # the same shards as a fresh generation from today's files; the edited object's old one is gone
    assert m2["shards"] == generate(cfg, tmp_path / "fresh", seed=1, progress=False)["shards"]
    names = [o["name"] for o in m2["objects"]]
    box = names.index("box_a")
    assert not (out / old_shards[box]).exists() and len(list((out / "shards").iterdir())) == 3
    assert {s["file"] for s in m2["shards"]} >= {old_shards[names.index("can_b")]}
    load_crops(out, "all", "all")
    # unchanged files: nothing redone; a unit that records no digest (what was it made from?) is redone
    caplog.clear()
    redone.clear()
    assert generate(cfg, out, seed=1, progress=False, on_unit=lambda r: redone.append(r["name"])) == m2
    assert redone == [] and not [r for r in caplog.records if "regenerating" in r.getMessage()]
    rec_path = out / "units" / f"{names.index('can_b'):06d}.json"
    rec = json.loads(rec_path.read_text())
    assert set(rec["sources_sha256"]) == {"can_b.urdf", "can_b/mesh.obj"}
    del rec["sources_sha256"]
    rec_path.write_text(json.dumps(rec))
    assert (
        generate(cfg, out, seed=1, progress=False, on_unit=lambda r: redone.append(r["name"]))["shards"] == m2["shards"]
    )
    assert redone == ["can_b"] and any(
        "ycb/can_b: its unit records no digest" in r.getMessage() for r in caplog.records
    )
