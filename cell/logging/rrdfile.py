"""Recordings as chunks, for the tools that rewrite them (a run's recordings merged into one file,
a recording cut at a time for a screenshot): read a file's recording store (salvaging the whole
frames of a file that was cut short), keep some rows of a chunk, shift or set a timeline, relabel
a text column, and write chunks back out with a layout.

A chunk is one entity's rows (``rerun.chunk.Chunk``); its Arrow record batch holds one column
per timeline (``sim_time`` as duration[ns], ``attempt`` and ``round`` as int64) and per component.
"""

from __future__ import annotations

import json
import struct
import tempfile
import warnings
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from robots.fileio import atomic_path

# RRD stream layout of rerun-sdk 0.41 (rerun pinned <0.42 in pyproject): a 12-byte file header
# ("RRF2", version, options), then frames of (kind: u64 LE, length: u64 LE, payload).
FILE_HEADER = 12
FRAME_HEADER = 16
MAGIC = b"RRF2"
PROPERTIES = "__properties"  # a recording's own properties (its start time), written by its stream


def scan_frames(data: bytes) -> tuple[int, bool]:
    """(length of the longest prefix made of whole frames, whether the end-of-stream marker was
    reached). 0 when not an RRD stream. A recording whose writer finished has the marker; one cut
    short (a crash, a partial copy) has not, whatever its reader makes of the rest."""
    if len(data) < FILE_HEADER or data[:4] != MAGIC:
        return 0, False
    off = FILE_HEADER
    while off + FRAME_HEADER <= len(data):
        kind, length = struct.unpack_from("<QQ", data, off)
        end = off + FRAME_HEADER + length
        if end > len(data) or kind > 16:
            break
        if kind == 0:  # end-of-stream marker (its payload is the index); what follows is the footer
            return off, True
        off = end
    return off, False


def read_chunks(path: Path) -> list[Any]:
    """The chunks of a file's (first) recording store; raises RuntimeError on a damaged file."""
    from rerun.chunk import RrdReader

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "no footer/manifest" on streamed files is expected
        reader = RrdReader(str(path))
        stores = reader.recordings()
        return list(reader.stream(store=stores[0] if stores else None).to_chunks())


def read_chunks_salvaged(path: Path) -> tuple[list[Any], bool]:
    """(chunks, whether the file was complete). A file cut short gives the chunks of its whole frames."""
    data = Path(path).read_bytes()
    n, finished = scan_frames(data)
    if finished:
        return read_chunks(path), True
    if n <= FILE_HEADER:
        return [], False
    with tempfile.TemporaryDirectory() as tmp:
        part = Path(tmp) / "prefix.rrd"
        part.write_bytes(data[:n])
        try:
            return read_chunks(part), False
        except RuntimeError:
            return [], False


def entity(chunk: Any) -> str:
    return str(chunk.entity_path).lstrip("/")


def timeline_values(chunk: Any, timeline: str) -> np.ndarray | None:
    """A timeline's column as int64 (nanoseconds for durations), or None when the chunk has none."""
    import pyarrow as pa

    batch = chunk.to_record_batch()
    if timeline not in batch.schema.names:
        return None
    col = batch.column(batch.schema.get_field_index(timeline)).cast(pa.int64())
    return np.asarray(col.to_numpy(zero_copy_only=False), dtype=np.int64)


def _rebuild(batch: Any) -> Any:
    """A chunk from an edited record batch, under a new chunk id (the old one names other rows)."""
    from rerun.chunk import Chunk

    meta = {k: v for k, v in (batch.schema.metadata or {}).items() if k != b"rerun:id"}
    out = Chunk.from_record_batch(batch.replace_schema_metadata(meta))
    if len(out) != 1:
        raise ValueError(f"one record batch gave {len(out)} chunks")
    return out[0]


def keep_rows(chunk: Any, mask: np.ndarray) -> Any | None:
    """The chunk with only the rows where ``mask`` is true (None when none is)."""
    import pyarrow as pa

    if not mask.any():
        return None
    if mask.all():
        return chunk
    return _rebuild(chunk.to_record_batch().filter(pa.array(mask)))


def map_column(chunk: Any, column: str, fn: Callable[[Any], Any]) -> Any:
    """The chunk with ``fn`` applied to every value of a column (a timeline, or a component whose
    values are lists such as ``TextDocument:text``); the column's Arrow type is kept."""
    import pyarrow as pa

    batch = chunk.to_record_batch()
    i = batch.schema.get_field_index(column)
    if i < 0:
        return chunk
    field = batch.schema.field(i)
    col = batch.column(i)
    if pa.types.is_duration(field.type):
        values = pa.array([None if v is None else fn(v) for v in col.cast(pa.int64()).to_pylist()], pa.int64())
        values = values.cast(field.type)
    else:
        values = pa.array([None if v is None else fn(v) for v in col.to_pylist()], field.type)
    return _rebuild(batch.set_column(i, field, values))


def write_chunks(path: Path, chunks: Iterable[Any], blueprint: Any, *, application_id: str, recording_id: str) -> None:
    """A new recording file (written to a temporary name, then renamed) with ``blueprint`` as its
    default layout."""
    import rerun as rr

    with atomic_path(Path(path)) as tmp:
        rec = rr.RecordingStream(application_id, recording_id=recording_id)
        rec.save(str(tmp), default_blueprint=blueprint)
        # the new stream writes its own recording properties (start time); the old ones are dropped
        rec.send_chunks([c for c in chunks if entity(c) != PROPERTIES])
        rec.flush(timeout_sec=60.0)
        rec.disconnect()


def recording_ids(path: Path) -> tuple[str, str] | None:
    """(application id, recording id) of a file's first recording store."""
    from rerun.chunk import RrdReader

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        stores = RrdReader(str(path)).recordings()
    return (stores[0].application_id, stores[0].recording_id) if stores else None


def layout_for(chunks: list[Any], follow: bool = False) -> Any:
    """The layout this project gives a recording with these chunks: a detection's or a run's (with
    the robot found by its collision geometry); ``follow``: opened at its end (``run_blueprint``)."""
    from cell.logging import entities as E
    from cell.logging.blueprint import DETECTION_SUMMARY, detect_blueprint, run_blueprint

    names = {entity(c) for c in chunks}
    if DETECTION_SUMMARY in names:
        return detect_blueprint()
    marker = f"/{E.COLLISION_GEOMETRIES}/"
    roots = sorted(n.split(marker)[0] for n in names if marker in n)
    return run_blueprint(roots[0] if roots else None, follow=follow, eye=view_eye(chunks))


def view_eye(chunks: list[Any]) -> tuple[Any, Any] | None:
    """The 3D view's (position, target) a recording carries (``entities.VIEW_ENTITY``), or None."""
    from cell.logging import entities as E

    for c in chunks:
        if entity(c) != E.VIEW_ENTITY:
            continue
        batch = c.to_record_batch()
        col = "TextDocument:text"
        if col not in batch.schema.names:
            continue
        for t in batch.column(batch.schema.names.index(col)).to_pylist():
            for item in t if isinstance(t, list) else [t]:
                try:
                    v = json.loads(item)
                    position, target = tuple(map(float, v["position"])), tuple(map(float, v["target"]))
                except (TypeError, ValueError, KeyError):
                    continue  # a malformed view: the default one
                if len(position) == 3 and len(target) == 3 and np.isfinite([*position, *target]).all():
                    return position, target
    return None
