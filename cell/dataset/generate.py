"""Dataset generation: objects -> balanced, scored grasps -> rendered clouds -> crops -> shards.

One unit of work = one object (one shard, one record). Deterministic for a seed: each object
draws from its own generator seeded by (seed, library/name), so results do not depend on the
worker count or on which objects were done before an interruption. Resume: the folder's
header (format version, config, seed, hand, object list) must match; finished units (record +
intact shard) made from the same object files (their SHA-256s) are kept, temporary and orphan
files are removed, the rest is redone.
"""

from __future__ import annotations

import logging
import os
import platform
import time
import zlib
from collections.abc import Callable
from dataclasses import asdict, dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from cell.config.dataset import DatasetConfig
from cell.dataset.labels import labels
from cell.dataset.store import (
    FORMAT_VERSION,
    HEADER,
    MANIFEST,
    VIEW_FULL,
    VIEW_SINGLE,
    DatasetError,
    clean_partial_files,
    file_sha256,
    read_header,
    read_unit_records,
    write_json_atomic,
    write_shard,
    write_unit_record,
)
from cell.executor.base import limit_threads
from cell.grasping.hand import ROBOTIQ_2F85, HandGeometry

log = logging.getLogger(__name__)

GWS_MODEL = (
    "Ferrari-Canny epsilon in R^3 of friction-less unit normal forces over two contact patches "
    "(contact point + ring of gws_patch_points at gws_patch_radius projected on the mesh)"
)


@dataclass(frozen=True)
class ObjectEntry:
    name: str
    library: str
    urdf: str
    scale: float
    split: str  # "train" | "test"


def _object_key(library: str, name: str) -> int:
    return zlib.crc32(f"{library}/{name}".encode())


def list_dataset_objects(cfg: DatasetConfig, seed: int) -> list[ObjectEntry]:
    """The configured objects (sorted per set), each assigned to the train or test split."""
    from robots.sim.objects import list_objects

    found: list[tuple[str, str, str, float]] = []
    for lib in cfg.object_sets:
        specs = list_objects(lib, cfg.objects_dir if lib == "ycb" else None)
        if lib == "procedural":
            specs = specs[: cfg.procedural_count]
        if cfg.object_names is not None:
            specs = [s for s in specs if s.name in set(cfg.object_names)]
        if cfg.max_objects is not None:
            specs = specs[: cfg.max_objects]
        found += [(s.name, s.library, str(s.urdf), float(s.scale)) for s in specs]
    if cfg.object_names is not None:
        missing = set(cfg.object_names) - {f[0] for f in found}
        if missing:
            raise DatasetError(f"object_names not found in {cfg.object_sets}: {sorted(missing)}")
    if not found:
        raise DatasetError(f"no objects selected from {cfg.object_sets}")
    names = [f"{lib}/{n}" for n, lib, _, _ in found]
    if len(set(names)) != len(names):
        raise DatasetError("duplicate object names across the selected sets")
    if cfg.test_objects is not None:
        test = {n for n, lib, _, _ in found if n in cfg.test_objects or f"{lib}/{n}" in cfg.test_objects}
    else:
        n_test = int(round(cfg.test_fraction * len(found)))
        if cfg.test_fraction > 0 and len(found) >= 2:
            n_test = max(n_test, 1)
        order = np.random.default_rng(seed).permutation(len(found))
        test = {found[i][0] for i in order[:n_test]}
    return [ObjectEntry(n, lib, u, sc, "test" if n in test else "train") for n, lib, u, sc in found]


# ---------------------------------------------------------------- one object


def level_names(cfg: DatasetConfig) -> list[str]:
    return [f"{g:g}" for g in cfg.gammas] + ["none"]


def process_object(
    entry: ObjectEntry, index: int, cfg: DatasetConfig, seed: int, hand: HandGeometry, renderer: Any
) -> tuple[dict[str, np.ndarray] | None, dict[str, Any]]:
    """Arrays of one object's shard (None when nothing usable) and its record."""
    from cell.dataset.mesh import MeshQuery, MeshRejected, load_object_mesh, prepare_mesh
    from cell.dataset.quality import q_fc_level, score_contacts

    t0 = time.perf_counter()
    rec: dict[str, Any] = {"unit": index, "name": entry.name, "library": entry.library, "split": entry.split}
    rng = np.random.default_rng([seed, _object_key(entry.library, entry.name)])
    try:
        mesh = prepare_mesh(
            load_object_mesh(Path(entry.urdf), entry.scale),
            hand,
            require_watertight=cfg.require_watertight,
            max_extent=cfg.max_object_extent,
            min_extent=cfg.min_object_extent,
        )
    except (MeshRejected, ValueError, OSError) as exc:
        log.warning("skipping %s/%s: %s", entry.library, entry.name, exc)
        return None, {**rec, "status": "skipped", "reason": str(exc)}
    query = MeshQuery.build(mesh, cfg.normal_smoothing_radius)
    sel = _collision_free_grasps(query, hand, cfg, rng, rec)
    t_grasps = time.perf_counter() - t0
    if sel is None:
        return None, {**rec, "status": "no_grasps", "reason": "no collision-free grasp found", "rows": 0}
    score = score_contacts(
        query,
        sel.p1,
        sel.p2,
        sel.n1,
        sel.n2,
        gammas=cfg.gammas,
        gws_weight=cfg.gws_weight,
        patch_radius=cfg.gws_patch_radius,
        patch_points=cfg.gws_patch_points,
    )
    t1 = time.perf_counter()
    clouds = _rendered_clouds(mesh, renderer, cfg, rng)
    t_render = time.perf_counter() - t1
    rows = _crop_rows(sel, clouds, hand, cfg, rng)
    rec.update(
        grasps=len(sel),
        grasp_levels=np.bincount(q_fc_level(score.gamma, cfg.gammas), minlength=len(cfg.gammas) + 1).tolist(),
        seconds_grasps=round(t_grasps, 3),
        seconds_render=round(t_render, 3),
        points_per_view=[len(c[2]) for c in clouds],
    )
    if not rows["g"]:
        return None, {**rec, "status": "no_rows", "reason": f"no crop reached {cfg.min_points} points", "rows": 0}
    g = np.asarray(rows["g"], np.int64)
    arrays = {
        "crops": np.stack(rows["crops"]).astype(np.float32),
        "q_fc": score.q_fc[g].astype(np.float32),
        "q_gws": score.q_gws[g].astype(np.float32),
        "quality": score.quality[g].astype(np.float32),
        "gamma": score.gamma[g].astype(np.float32),
        "object_index": np.full(len(g), index, np.int32),
        "grasp_index": g.astype(np.int32),
        "view_index": np.asarray(rows["view_index"], np.int16),
        "view_kind": np.asarray(rows["view_kind"], np.uint8),
        "grasp_pose": sel.T[g].astype(np.float32),
        "width": sel.width[g].astype(np.float32),
    }
    rec.update(status="ok", reason=None, rows=len(g), row_counts=_row_counts(arrays, cfg))
    rec["seconds"] = round(time.perf_counter() - t0, 3)
    return arrays, rec


def _collision_free_grasps(
    query: Any, hand: HandGeometry, cfg: DatasetConfig, rng: np.random.Generator, rec: dict[str, Any]
) -> Any:
    """Antipodal candidates on the mesh, ``grasps_per_object`` of them collision-free (balanced over
    the friction levels when ``balance``); None when none is free. Counts go into ``rec``."""
    from cell.dataset.quality import antipodal_gamma, q_fc_level
    from cell.dataset.sampling import HandCollision, sample_candidates, select_balanced

    coll = HandCollision(query, hand)
    k = cfg.grasps_per_object
    n_pairs = int(np.ceil(k * cfg.candidates_per_grasp / cfg.approach_angles_per_pair))
    cand = sample_candidates(
        query,
        n_pairs,
        cfg.approach_angles_per_pair,
        rng,
        hand,
        cone_deg=cfg.contact_cone_deg,
        contact_depth=cfg.contact_depth,
        gammas=cfg.gammas if cfg.balance else None,
    )
    gamma_all = np.atleast_1d(antipodal_gamma(cand.p1, cand.p2, cand.n1, cand.n2, cfg.gammas))
    levels = q_fc_level(gamma_all, cfg.gammas)
    tried = [0]

    def accept(i: int) -> bool:
        tried[0] += 1
        centre = 0.5 * (cand.p1[i] + cand.p2[i])
        depth = float((centre - cand.T[i, :3, 3]) @ cand.T[i, :3, 0])
        return not coll.collides(
            cand.T[i],
            float(cand.width[i]),
            cfg.approach_distance,
            cfg.approach_steps,
            cfg.closing_clearance,
            depth=depth,
            line_radius=0.001 if cfg.closing_sweep == "line" else None,
        )

    if cfg.balance:
        chosen = select_balanced(levels, len(cfg.gammas) + 1, k, accept, rng)
    else:
        chosen = []
        for i in rng.permutation(len(cand)):
            if len(chosen) >= k:
                break
            if accept(int(i)):
                chosen.append(int(i))
    rec.update(candidates=len(cand), collision_checked=tried[0], collision_free=len(chosen))
    return cand.take(np.array(chosen)) if chosen else None


def _rendered_clouds(
    mesh: Any, renderer: Any, cfg: DatasetConfig, rng: np.random.Generator
) -> list[tuple[int, int, np.ndarray]]:
    """(view kind, view index, points) of every rendered single view, and the fused full cloud."""
    from cell.dataset.render import fuse, voxel_downsample

    views = renderer.views(mesh, cfg.views, rng, cfg.view_distance, cfg.view_elevation_deg)
    clouds: list[tuple[int, int, np.ndarray]] = [
        (VIEW_SINGLE, i, voxel_downsample(v.points, cfg.cloud_voxel)) for i, v in enumerate(views)
    ]
    if cfg.full_cloud:
        clouds.append((VIEW_FULL, -1, fuse(views, cfg.cloud_voxel)))
    return clouds


def _crop_rows(
    sel: Any,
    clouds: list[tuple[int, int, np.ndarray]],
    hand: HandGeometry,
    cfg: DatasetConfig,
    rng: np.random.Generator,
) -> dict[str, list[Any]]:
    """One row per grasp and cloud whose crop holds at least ``min_points`` points."""
    from cell.grasping.crop import grasp_crop

    rows: dict[str, list[Any]] = {k_: [] for k_ in ("crops", "g", "view_index", "view_kind")}
    for gi in range(len(sel)):
        for kind, vi, pts in clouds:
            crop = grasp_crop(pts, sel.T[gi], hand, cfg.n_points, rng, min_points=cfg.min_points)
            if crop is None:
                continue
            rows["crops"].append(crop)
            rows["g"].append(gi)
            rows["view_index"].append(vi)
            rows["view_kind"].append(kind)
    return rows


def _row_counts(a: dict[str, np.ndarray], cfg: DatasetConfig) -> dict[str, dict[str, list[int]]]:
    """Per view kind: rows per Q_fc level, per 2-class and per 3-class label."""
    n_levels = len(cfg.gammas) + 1
    from cell.dataset.quality import q_fc_level

    out = {}
    for kind_name, kind in (("single", VIEW_SINGLE), ("full", VIEW_FULL)):
        m = a["view_kind"] == kind
        out[kind_name] = {
            "q_fc_level": np.bincount(q_fc_level(a["gamma"][m], cfg.gammas), minlength=n_levels).tolist(),
            "class2": np.bincount(labels(a["quality"][m], 2, cfg.thresholds), minlength=2).tolist(),
            "class3": np.bincount(labels(a["quality"][m], 3, cfg.thresholds), minlength=3).tolist(),
        }
    return out


# ---------------------------------------------------------------- units of work

RETRIES = "retries.jsonl"  # one line per unit retried because its worker died

# per worker process: one ObjectRenderer (its own PyBullet client) per camera config
_RENDERERS: dict[str, Any] = {}


def _renderer(cfg: DatasetConfig) -> Any:
    key = cfg.camera.model_dump_json()
    if key not in _RENDERERS:
        from cell.dataset.render import ObjectRenderer

        _RENDERERS[key] = ObjectRenderer(cfg.camera)
    return _RENDERERS[key]


def _close_renderers() -> None:
    while _RENDERERS:
        _RENDERERS.popitem()[1].close()


def unit_key(index: int, entry: ObjectEntry) -> str:
    """A unit is named by what it holds (object and its place in the header), never by a worker."""
    return f"unit-{index:06d}-{entry.library}-{entry.name}"


def _local_entry(entry: ObjectEntry) -> ObjectEntry:
    """The entry with a URDF path valid on this node. The built-in sets live in per-machine
    folders (a cache, site-packages), found again by name; a missing YCB-layout file is an error
    (a unit that silently skipped it would give another dataset)."""
    if Path(entry.urdf).is_file():
        return entry
    if entry.library in ("primitives", "procedural"):
        from robots.sim.objects import find_object, list_objects

        return ObjectEntry(**{**asdict(entry), "urdf": str(find_object(list_objects(entry.library), entry.name).urdf)})
    raise DatasetError(
        f"object {entry.library}/{entry.name}: {entry.urdf} does not exist on {platform.node()}; "
        "every worker needs the objects dir at the same path"
    )


def shard_task(
    cfg_json: str, seed: int, hand: dict[str, float], index: int, entry: dict[str, Any]
) -> tuple[dict[str, np.ndarray] | None, dict[str, Any]]:
    """One unit (one object's shard), run in a worker (``cell.executor``) or in this process:
    its arrays and record. The worker writes nothing: the parent stores each result once (a Ray
    node needs no access to the dataset folder, and a killed worker leaves nothing behind)."""
    from cell.executor.probe import die_if_asked

    obj = _local_entry(ObjectEntry(**entry))
    die_if_asked(unit_key(index, obj))
    cfg = DatasetConfig.model_validate_json(cfg_json)
    cpu = time.process_time()
    arrays, rec = process_object(obj, index, cfg, seed, HandGeometry(**hand), _renderer(cfg))
    rec["cpu_seconds"] = round(time.process_time() - cpu, 3)  # the unit's cost on a core of its own
    return arrays, rec


SOURCES = "sources_sha256"  # in each unit record: {file, from the URDF's folder: its SHA-256}


def source_digests(entry: ObjectEntry) -> dict[str, str]:
    """SHA-256 of each file that defines the object (its URDF and meshes), keyed by its path from
    the URDF's folder: a unit holds for the bytes it was made from. A file that cannot be read is
    recorded as such, so that its repair differs too."""
    from cell.dataset.mesh import source_files

    urdf = Path(entry.urdf)
    out: dict[str, str] = {}
    for p in source_files(urdf):
        key = Path(os.path.relpath(p, urdf.parent)).as_posix()
        try:
            out[key] = file_sha256(p)
        except OSError as exc:
            out[key] = f"unreadable ({type(exc).__name__})"
    return out


def _stale_units(records: dict[int, dict[str, Any]], digests: list[dict[str, str]]) -> dict[int, str]:
    """Finished units made from other object files than today's: index -> why. A unit without
    digests (hand-written, or an older cell's with its header's code patched) is redone too: what
    it was made from is unknown, and keeping it could mix old and new meshes."""
    stale: dict[int, str] = {}
    for i, rec in records.items():
        old = rec.get(SOURCES)
        if i >= len(digests) or old == digests[i]:
            continue
        if old is None:
            why = "its unit records no digest of the object's files"
        else:
            changed = sorted(k for k in old.keys() | digests[i].keys() if old.get(k) != digests[i].get(k))
            why = f"{', '.join(changed)} changed since its unit was written"
        was = f"{rec.get('rows', 0)} rows" if rec.get("status") == "ok" else f"{rec.get('status')}: {rec.get('reason')}"
        stale[i] = f"{why} (it was {was})"
    return stale


def _drop_stale(
    out: Path, objects: list[ObjectEntry], records: dict[int, dict[str, Any]], digests: list[dict[str, str]]
) -> None:
    """Say which units are redone and why, and forget them (their shards then count as orphans)."""
    stale = _stale_units(records, digests)
    if stale:
        # the manifest describes the old files: gone first, so that a cut rerun reads as unfinished
        (out / MANIFEST).unlink(missing_ok=True)
    for i, why in sorted(stale.items()):
        log.warning("regenerating %s/%s: %s", objects[i].library, objects[i].name, why)
        del records[i]


def _store(out: Path, index: int, arrays: dict[str, np.ndarray] | None, rec: dict[str, Any]) -> dict[str, Any]:
    """The content-named shard (temp name, then rename), then the unit record that names it."""
    rec = {**rec, "shard": write_shard(out, arrays).as_dict() if arrays is not None else None}
    write_unit_record(out, index, rec)
    return rec


def _record_retry(out: Path, key: str, attempt: int, reason: str) -> None:
    import datetime as _dt
    import json

    line = {"unit": key, "failed_attempt": attempt, "reason": reason, "time": _dt.datetime.now(_dt.UTC).isoformat()}
    with open(out / RETRIES, "a", encoding="utf-8") as f:
        f.write(json.dumps(line, sort_keys=True) + "\n")
        f.flush()
        os.fsync(f.fileno())
    log.warning("unit %s: %s (attempt %d); retrying", key, reason, attempt)


# ---------------------------------------------------------------- the run


_CODE_MODULES = (
    "cell.dataset.generate",
    "cell.dataset.sampling",
    "cell.dataset.quality",
    "cell.dataset.mesh",
    "cell.dataset.render",
    "cell.grasping.crop",
)


def code_hash() -> str:
    """Hash of the generator's source: a resume with changed code would mix two generators."""
    import hashlib
    import importlib.util

    h = hashlib.sha256()
    for name in _CODE_MODULES:
        spec = importlib.util.find_spec(name)
        if spec is not None and spec.origin:
            h.update(Path(spec.origin).read_bytes())
    return h.hexdigest()[:16]


def _header(cfg: DatasetConfig, seed: int, hand: HandGeometry, objects: list[ObjectEntry]) -> dict[str, Any]:
    return {
        "format_version": FORMAT_VERSION,
        "code": code_hash(),
        "seed": seed,
        "config": cfg.model_dump(mode="json"),
        "hand": asdict(hand),
        "objects": [asdict(o) for o in objects],
    }


def _software() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for pkg in ("cell", "numpy", "scipy", "trimesh", "open3d", "pybullet", "python-fcl", "pydantic"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "absent"
    return out


def _diff_keys(a: dict[str, Any], b: dict[str, Any]) -> list[str]:
    keys = []
    for k in sorted(set(a) | set(b)):
        if a.get(k) != b.get(k):
            if isinstance(a.get(k), dict) and isinstance(b.get(k), dict):
                keys += [f"{k}.{s}" for s in _diff_keys(a[k], b[k])]
            else:
                keys.append(k)
    return keys


def prepare_output(out: Path, header: dict[str, Any]) -> None:
    """Create the folder or check that it is a resumable run of the same generation."""
    if out.exists() and not out.is_dir():
        raise DatasetError(f"output {out} exists and is not a folder")
    old = read_header(out) if out.is_dir() else None
    if old is None:
        if out.is_dir() and any(out.iterdir()):
            raise DatasetError(f"output folder {out} is not empty and holds no {HEADER}: not a cell dataset")
        out.mkdir(parents=True, exist_ok=True)
        write_json_atomic(out / HEADER, header)
        return
    diff = _diff_keys(old, header)
    if diff:
        raise DatasetError(
            f"{out} was generated with other settings ({', '.join(diff[:6])} differ): "
            "resume with the same options or write to a new --out"
        )


def build_manifest(header: dict[str, Any], records: dict[int, dict[str, Any]], cfg: DatasetConfig) -> dict[str, Any]:
    objects, shards, skipped = [], [], []
    names = level_names(cfg)
    counts: dict[str, Any] = {}
    for split in ("train", "test"):
        counts[split] = {
            "objects": 0,
            "grasps": 0,
            "rows": 0,
            **{
                kind: {"q_fc_level": dict.fromkeys(names, 0), "class2": [0, 0], "class3": [0, 0, 0]}
                for kind in ("single", "full")
            },
        }
    for i, o in enumerate(header["objects"]):
        r = records[i]
        objects.append(
            {
                "name": o["name"],
                "library": o["library"],
                "split": o["split"],
                "status": r["status"],
                "reason": r.get("reason"),
                "grasps": r.get("grasps", 0),
                "rows": r.get("rows", 0),
            }
        )
        if r["status"] != "ok":
            skipped.append(
                {"name": o["name"], "library": o["library"], "status": r["status"], "reason": r.get("reason")}
            )
            continue
        shards.append({**r["shard"], "split": o["split"], "object_index": i})
        c = counts[o["split"]]
        c["objects"] += 1
        c["grasps"] += r["grasps"]
        c["rows"] += r["rows"]
        for kind, rc in r["row_counts"].items():
            for name, v in zip(names, rc["q_fc_level"], strict=True):
                c[kind]["q_fc_level"][name] += v
            c[kind]["class2"] = [a + b for a, b in zip(c[kind]["class2"], rc["class2"], strict=True)]
            c[kind]["class3"] = [a + b for a, b in zip(c[kind]["class3"], rc["class3"], strict=True)]
    return {
        "format_version": FORMAT_VERSION,
        "seed": header["seed"],
        "config": header["config"],
        "hand": header["hand"],
        "code": header["code"],
        "objects": objects,
        "shards": shards,
        "counts": counts,
        "thresholds": cfg.thresholds.model_dump(mode="json"),
        "q_fc_levels": names,
        "gws_model": GWS_MODEL,
        "skipped": skipped,
        "skipped_counts": {
            st: sum(1 for x in skipped if x["status"] == st) for st in sorted({x["status"] for x in skipped})
        },
        "software": _software(),
    }


def generate(
    cfg: DatasetConfig,
    out: Path | str,
    seed: int = 0,
    workers: int = 1,
    *,
    executor: str | None = None,
    address: str | None = None,
    threads_per_worker: int | None = None,
    hand: HandGeometry = ROBOTIQ_2F85,
    progress: bool = True,
    on_unit: Callable[[dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """Generate (or resume) a dataset in ``out``; return its manifest.

    ``workers`` > 1 or an ``executor`` ("local" processes or "ray", at ``address``) runs the
    objects as ``cell.executor`` units; with Ray on several machines ``out`` and the objects must
    be at the same path on every node (a shared file system)."""
    out = Path(out)
    objects = list_dataset_objects(cfg, seed)
    header = _header(cfg, seed, hand, objects)
    prepare_output(out, header)
    records = read_unit_records(out)
    digests = [source_digests(o) for o in objects]  # before any unit reads them: a later edit is redone next time
    _drop_stale(out, objects, records, digests)
    keep = {r["shard"]["file"] for r in records.values() if r.get("shard")}
    removed = clean_partial_files(out, keep)
    if removed:
        log.info("removed %d partial files from an interrupted run", len(removed))
    todo = [(i, o) for i, o in enumerate(objects) if i not in records]
    if todo:
        from tqdm import tqdm

        bar = tqdm(total=len(objects), initial=len(objects) - len(todo), desc="objects", disable=not progress)
        common = {"cfg_json": cfg.model_dump_json(), "seed": seed, "hand": asdict(hand)}

        def done(value: tuple[dict[str, np.ndarray] | None, dict[str, Any]]) -> None:
            # in the parent, as each unit finishes: stored once, one progress bar for all workers
            arrays, rec = value
            rec = _store(out, rec["unit"], arrays, {**rec, SOURCES: digests[rec["unit"]]})
            records[rec["unit"]] = rec
            bar.update(1)
            if on_unit:
                on_unit(rec)

        try:
            if executor is None and workers <= 1:
                limit_threads(1)
                try:
                    for i, o in todo:
                        done(shard_task(index=i, entry=asdict(o), **common))
                finally:
                    _close_renderers()
            else:
                from cell.executor import WorkUnit, make_executor

                units = [
                    WorkUnit(
                        unit_key(i, o), "cell.dataset.generate:shard_task", {**common, "index": i, "entry": asdict(o)}
                    )
                    for i, o in todo
                ]
                with make_executor(
                    executor or "local", workers=workers, threads_per_worker=threads_per_worker, address=address
                ) as ex:
                    ex.map(
                        units,
                        on_result=lambda r: done(r.value),
                        on_retry=lambda key, attempt, why: _record_retry(out, key, attempt, why),
                    )
        finally:
            bar.close()
    manifest = build_manifest(header, records, cfg)
    write_json_atomic(out / MANIFEST, manifest)
    return manifest
