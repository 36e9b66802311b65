"""Storage of a grasp dataset: content-addressed shards, per-object progress records, a manifest,
and THE reader ``load_crops`` (format: docs/dataset-format.md).

Crash safety: every file is written to a temporary name in its folder and renamed; a shard is
named by the hash of its arrays, so a regenerated shard gets the same name and cannot be
duplicated; a unit (object) counts as done only once its record is written after its shard.
"""

from __future__ import annotations

import hashlib
import io
import json
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from cell.config.dataset import LabelThresholds
from cell.errors import UserError
from robots.fileio import write_bytes_atomic, write_text_atomic

FORMAT_VERSION = 1
VIEW_SINGLE = 0
VIEW_FULL = 1
SHARDS = "shards"
UNITS = "units"
HEADER = "dataset.json"
MANIFEST = "manifest.json"
TMP_PREFIX = ".tmp-"

# name -> (dtype, trailing shape); None in a shape = any size (the crop point count P).
SHARD_FIELDS: dict[str, tuple[type, tuple[int | None, ...]]] = {
    "crops": (np.float32, (None, 3)),
    "q_fc": (np.float32, ()),
    "q_gws": (np.float32, ()),
    "quality": (np.float32, ()),
    "gamma": (np.float32, ()),
    "object_index": (np.int32, ()),
    "grasp_index": (np.int32, ()),
    "view_index": (np.int16, ()),
    "view_kind": (np.uint8, ()),
    "grasp_pose": (np.float32, (4, 4)),
    "width": (np.float32, ()),
}


class DatasetError(UserError):
    """A dataset folder is missing, incomplete, corrupt or of another format version."""


@dataclass
class CropSet:
    """Rows of (grasp, view) from one split: network inputs and their scores."""

    crops: NDArray[np.float32]  # (M, P, 3) in the grasp frame
    quality: NDArray[np.float32]
    q_fc: NDArray[np.float32]
    q_gws: NDArray[np.float32]
    gamma: NDArray[np.float32]
    object_index: NDArray[np.int32]
    grasp_index: NDArray[np.int32]
    view_index: NDArray[np.int16]
    view_kind: NDArray[np.uint8]
    width: NDArray[np.float32]
    grasp_pose: NDArray[np.float32]
    objects: list[str]  # manifest object names; object_index indexes this
    thresholds: LabelThresholds

    def __len__(self) -> int:
        return int(self.crops.shape[0])

    def labels(self, classes: int = 2, thresholds: LabelThresholds | None = None) -> NDArray[np.int64]:
        from cell.dataset.labels import labels

        return labels(self.quality, classes, thresholds or self.thresholds)


# ---------------------------------------------------------------- shards


def validate_arrays(arrays: Mapping[str, np.ndarray]) -> int:
    """Check names, dtypes and shapes of one shard's arrays; return its row count."""
    missing = set(SHARD_FIELDS) - set(arrays)
    extra = set(arrays) - set(SHARD_FIELDS)
    if missing or extra:
        raise ValueError(f"shard arrays: missing {sorted(missing)}, unexpected {sorted(extra)}")
    m = int(arrays["q_fc"].shape[0])
    for name, (dtype, tail) in SHARD_FIELDS.items():
        a = arrays[name]
        if a.dtype != np.dtype(dtype):
            raise ValueError(f"shard array {name}: dtype {a.dtype}, expected {np.dtype(dtype)}")
        if a.ndim != 1 + len(tail) or a.shape[0] != m:
            raise ValueError(f"shard array {name}: shape {a.shape}, expected ({m}, {tail})")
        for got, want in zip(a.shape[1:], tail, strict=True):
            if want is not None and got != want:
                raise ValueError(f"shard array {name}: shape {a.shape}, expected ({m}, {tail})")
    return m


def content_hash(arrays: Mapping[str, np.ndarray]) -> str:
    """Hash of the arrays' names, dtypes, shapes and bytes (not of the zip container, whose
    timestamps differ between writes)."""
    h = hashlib.sha256(f"cell-grasp-shard-v{FORMAT_VERSION}".encode())
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def file_sha256(path: Path) -> str:
    """SHA-256 of a file's bytes, read in blocks."""
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


@dataclass(frozen=True)
class ShardInfo:
    file: str  # relative to the dataset folder
    count: int
    sha256: str  # of the file bytes

    def as_dict(self) -> dict[str, Any]:
        return {"file": self.file, "count": self.count, "sha256": self.sha256}


def write_shard(dataset_dir: Path, arrays: Mapping[str, np.ndarray]) -> ShardInfo:
    """Write one shard atomically as shards/<content-hash>.npz (idempotent)."""
    count = validate_arrays(arrays)
    name = content_hash(arrays)[:24] + ".npz"
    shard_dir = Path(dataset_dir) / SHARDS
    shard_dir.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    np.savez(buf, format_version=np.array(FORMAT_VERSION, np.int32), **arrays)
    data = buf.getvalue()
    path = shard_dir / name
    write_bytes_atomic(path, data)
    return ShardInfo(f"{SHARDS}/{name}", count, hashlib.sha256(data).hexdigest())


def read_shard(path: Path, sha256: str | None = None) -> dict[str, np.ndarray]:
    """Arrays of one shard; DatasetError when missing, corrupt or of another version."""
    if not path.is_file():
        raise DatasetError(f"shard {path} is missing")
    if sha256 is not None and file_sha256(path) != sha256:
        raise DatasetError(f"shard {path} is corrupt: its sha256 differs from the manifest")
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except Exception as exc:  # zipfile/np errors on a truncated file
        raise DatasetError(f"shard {path} cannot be read ({type(exc).__name__}: {exc})") from None
    version = int(data.pop("format_version", -1))
    if version != FORMAT_VERSION:
        raise DatasetError(f"shard {path} has format version {version}, this reader reads {FORMAT_VERSION}")
    try:
        validate_arrays(data)
    except ValueError as exc:
        raise DatasetError(f"shard {path}: {exc}") from None
    return data


# ---------------------------------------------------------------- header, unit records, manifest


def _read_json(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise DatasetError(f"{path} cannot be read as JSON ({exc})") from None


def write_json_atomic(path: Path, obj: Mapping[str, Any]) -> None:
    write_text_atomic(path, json.dumps(obj, indent=1, sort_keys=True) + "\n")


def check_version(obj: Mapping[str, Any], path: Path) -> None:
    v = obj.get("format_version")
    if v != FORMAT_VERSION:
        raise DatasetError(
            f"{path} is format version {v!r}; this cell writes and reads version {FORMAT_VERSION}: "
            "use another output folder (or regenerate)"
        )


def read_header(dataset_dir: Path) -> dict[str, Any] | None:
    p = Path(dataset_dir) / HEADER
    if not p.is_file():
        return None
    h = _read_json(p)
    check_version(h, p)
    return h


def unit_record_path(dataset_dir: Path, unit: int) -> Path:
    return Path(dataset_dir) / UNITS / f"{unit:06d}.json"


def write_unit_record(dataset_dir: Path, unit: int, record: Mapping[str, Any]) -> None:
    (Path(dataset_dir) / UNITS).mkdir(parents=True, exist_ok=True)
    write_json_atomic(unit_record_path(dataset_dir, unit), {"format_version": FORMAT_VERSION, **record})


def read_unit_records(dataset_dir: Path) -> dict[int, dict[str, Any]]:
    """Records of finished units whose shard (if any) is present and intact."""
    out: dict[int, dict[str, Any]] = {}
    udir = Path(dataset_dir) / UNITS
    if not udir.is_dir():
        return out
    for p in sorted(udir.glob("*.json")):
        rec = _read_json(p)
        check_version(rec, p)
        shard = rec.get("shard")
        if shard is not None:
            sp = Path(dataset_dir) / shard["file"]
            if not sp.is_file() or file_sha256(sp) != shard["sha256"]:
                p.unlink()  # shard lost or damaged after its record: redo the unit
                continue
        out[int(p.stem)] = rec
    return out


def clean_partial_files(dataset_dir: Path, keep_shards: set[str]) -> list[str]:
    """Remove temporary files and shards no unit record names (a crash between a shard's
    rename and its record); return what was removed."""
    removed: list[str] = []
    root = Path(dataset_dir)
    for sub in (SHARDS, UNITS, "."):
        d = root / sub
        if not d.is_dir():
            continue
        for p in d.iterdir():
            if not p.is_file():
                continue  # a lab's .dvc/ or .git/: not this writer's (unlinking one was a traceback)
            stray = sub == SHARDS and p.suffix == ".npz" and f"{SHARDS}/{p.name}" not in keep_shards
            if _own_temporary(p.name, sub) or stray:
                p.unlink()
                removed.append(str(p.relative_to(root)))
    return removed


def _own_temporary(name: str, sub: str) -> bool:
    """A temporary of this writer's: TMP_PREFIX, or write_atomic's ".<target>.<random>" of a target
    it writes there. Only those: every dot-file was taken for one (a lab's .gitignore, .keep,
    .gitattributes were deleted by a rerun)."""
    if name.startswith(TMP_PREFIX):
        return True
    targets = {SHARDS: r"[^/]+\.npz", UNITS: r"\d+\.json", ".": rf"(?:{re.escape(HEADER)}|{re.escape(MANIFEST)})"}
    return re.fullmatch(rf"\.{targets[sub]}\.\w+(?:\.\w+)?", name) is not None


def read_manifest(dataset_dir: Path | str) -> dict[str, Any]:
    root = Path(dataset_dir)
    if not root.is_dir():
        raise DatasetError(f"dataset folder {root} does not exist")
    p = root / MANIFEST
    if not p.is_file():
        hint = (
            " (generation unfinished: rerun the same `cell dataset generate` to resume)"
            if (root / HEADER).is_file()
            else ""
        )
        raise DatasetError(f"{root} has no {MANIFEST}: not a finished grasp dataset{hint}")
    m = _read_json(p)
    check_version(m, p)
    _check_manifest(m, p)
    return m


def _check_manifest(m: dict[str, Any], p: Path) -> None:
    """The fields the readers index, one entry per shard file (and per object, where the entry
    names it), each shard in its object's split: a hand-edited manifest read a shard twice and a
    test object as training rows, and a missing key was a KeyError traceback."""
    shards, objects = m.get("shards"), m.get("objects")
    if not isinstance(shards, list) or not isinstance(objects, list):
        raise DatasetError(f"{p}: 'shards' and 'objects' must be lists")
    files: set[str] = set()
    owners: set[int] = set()
    for i, s in enumerate(shards):
        ok = isinstance(s, dict) and all(isinstance(s.get(k), str) for k in ("file", "split", "sha256"))
        ok = ok and _is_int(s.get("count")) and ("object_index" not in s or _is_int(s["object_index"]))
        if not ok or s["split"] not in ("train", "test"):
            raise DatasetError(f"{p}: shards[{i}] needs file, sha256 (text), split (train or test), count (integer)")
        k = s.get("object_index")
        if s["file"] in files or k in owners:
            raise DatasetError(f"{p}: shards[{i}] ({s['file']}, object {k}) is listed twice")
        files.add(s["file"])
        if k is None:
            continue
        owners.add(k)
        o = objects[k] if 0 <= k < len(objects) else None
        if not isinstance(o, dict) or o.get("split") != s["split"]:
            split = o.get("split") if isinstance(o, dict) else None
            raise DatasetError(f"{p}: shards[{i}] is in split {s['split']!r} but its object {k} is in {split!r}")


def _is_int(v: object) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


# ---------------------------------------------------------------- the reader

ViewKind = Literal["single", "full", "all"]
Split = Literal["train", "test", "all"]


def load_crops(
    dataset_dir: Path | str, split: Split = "train", view_kind: ViewKind | int = "single", *, verify: bool = True
) -> CropSet:
    """All rows of ``split`` ("train", "test" or "all") whose view is ``view_kind`` ("single"
    = one camera view, "full" = fused cloud, "all"). ``verify`` checks each shard's sha256."""
    root = Path(dataset_dir)
    man = read_manifest(root)
    if split not in ("train", "test", "all"):
        raise DatasetError(f"split must be train, test or all, got {split!r}")
    kinds = {"single": VIEW_SINGLE, "full": VIEW_FULL, 0: VIEW_SINGLE, 1: VIEW_FULL}
    if view_kind != "all" and view_kind not in kinds:
        raise DatasetError(f"view_kind must be single, full or all, got {view_kind!r}")
    chosen = [s for s in man["shards"] if split == "all" or s["split"] == split]
    # pass 1: rows kept per shard from the small view_kind array alone, so that the result is
    # allocated once (no list + concatenate doubling the peak memory of a large split)
    masks: list[np.ndarray] = []
    for s in chosen:
        path = root / s["file"]
        if not path.is_file():
            raise DatasetError(f"shard {path} is missing")
        if verify and file_sha256(path) != s["sha256"]:
            raise DatasetError(f"shard {path} is corrupt: its sha256 differs from the manifest")
        try:
            with np.load(path, allow_pickle=False) as z:
                vk = z["view_kind"]
        except Exception as exc:
            raise DatasetError(f"shard {path} cannot be read ({type(exc).__name__}: {exc})") from None
        if len(vk) != s["count"]:
            raise DatasetError(f"shard {path} holds {len(vk)} rows, the manifest says {s['count']}")
        masks.append(np.ones(len(vk), bool) if view_kind == "all" else vk == kinds[view_kind])
    total = int(sum(int(m.sum()) for m in masks))
    cat: dict[str, np.ndarray] = {}
    at = 0
    for s, keep in zip(chosen, masks, strict=True):
        n = int(keep.sum())
        if n == 0:
            continue
        data = read_shard(root / s["file"])  # sha256 checked in pass 1
        if not cat:  # allocate once, with the point count the shards have
            for k, (dtype, tail) in SHARD_FIELDS.items():
                shape = tuple(data[k].shape[1 + i] if t is None else t for i, t in enumerate(tail))
                cat[k] = np.empty((total, *shape), dtype)
        if data["crops"].shape[1:] != cat["crops"].shape[1:]:
            raise DatasetError(
                f"shard {s['file']}: crops of shape {data['crops'].shape[1:]}, others {cat['crops'].shape[1:]}"
            )
        for k in SHARD_FIELDS:
            cat[k][at : at + n] = data[k][keep]
        at += n
    if not cat:
        n_pts = int(man.get("config", {}).get("n_points", 1000))
        for k, (dtype, tail) in SHARD_FIELDS.items():
            cat[k] = np.zeros((0, *(n_pts if t is None else t for t in tail)), dtype)
    th = LabelThresholds.model_validate(man.get("thresholds", {}))
    return CropSet(**cat, objects=[o["name"] for o in man["objects"]], thresholds=th)
