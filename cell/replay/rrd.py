"""Read a run's .rrd without a viewer (``rerun.chunk.RrdReader``) and rebuild its attempt table.

rerun-sdk 0.41 has no dataframe API; the reader gives chunks (entity path + an Arrow record
batch). A truncated file (a run that crashed, a partial copy) makes the reader fail as a whole, so
``read_recording`` then salvages the complete frames in front of the damage and reads those.
"""

from __future__ import annotations

import json
import tempfile
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cell.logging.entities import ATTEMPT_ENTITY, ROUND_ENTITY, STATE_ENTITY, TRANSITION_ENTITY
from cell.logging.rows import attempt_outcome, state_sequence
from cell.logging.rrdfile import FILE_HEADER as _FILE_HEADER
from cell.logging.rrdfile import MAGIC as _MAGIC
from cell.logging.rrdfile import read_chunks, scan_frames


class RecordingError(ValueError):
    """A .rrd file is missing, not a Rerun recording, or damaged; ``contents`` holds what was read."""

    def __init__(self, message: str, contents: RecordingContents | None = None) -> None:
        super().__init__(message)
        self.contents = contents


@dataclass
class RecordingContents:
    path: Path
    entities: list[str] = field(default_factory=list)
    attempts: list[dict[str, Any]] = field(default_factory=list)
    rounds: list[dict[str, Any]] = field(default_factory=list)
    states: list[tuple[int, float, str]] = field(default_factory=list)  # (attempt, sim s, state)
    transitions: list[str] = field(default_factory=list)
    chunks: int = 0
    salvaged_bytes: int | None = None  # set when only a prefix of the file could be read


def _text_rows(chunk: Any, component: str) -> list[tuple[int | None, float | None, str]]:
    batch = chunk.to_record_batch()
    names = batch.schema.names
    if component not in names:
        return []
    texts = batch.column(names.index(component)).to_pylist()
    att = batch.column(names.index("attempt")).to_pylist() if "attempt" in names else [None] * len(texts)
    sim: list[Any] = [None] * len(texts)
    if "sim_time" in names:  # duration[ns]: read as integers (timedelta would refuse nanoseconds)
        import pyarrow as pa

        ns = batch.column(names.index("sim_time")).cast(pa.int64()).to_pylist()
        sim = [None if v is None else v / 1e9 for v in ns]
    out = []
    for a, s, t in zip(att, sim, texts, strict=True):
        if t is None:
            continue
        for item in t if isinstance(t, list) else [t]:
            out.append((a, s, item))
    return out


def _collect(path: Path, chunks: list[Any]) -> RecordingContents:
    c = RecordingContents(path=path, chunks=len(chunks))
    ents = set()
    for ch in chunks:
        ent = str(ch.entity_path).lstrip("/")
        ents.add(ent)
        if ent == ATTEMPT_ENTITY:
            c.attempts += [json.loads(t) for _, _, t in _text_rows(ch, "TextDocument:text")]
        elif ent == ROUND_ENTITY:
            c.rounds += [json.loads(t) for _, _, t in _text_rows(ch, "TextDocument:text")]
        elif ent == STATE_ENTITY:
            c.states += [(a or 0, s or 0.0, t) for a, s, t in _text_rows(ch, "TextLog:text")]
        elif ent == TRANSITION_ENTITY:
            c.transitions += [t for _, _, t in _text_rows(ch, "TextLog:text")]
    c.entities = sorted(ents)
    c.attempts.sort(key=lambda r: (r.get("round_index", 0), r.get("attempt_index", 0)))
    c.rounds.sort(key=lambda r: r.get("round_index", 0))
    c.states.sort(key=lambda r: (r[1], r[0]))
    return c


def _read_chunks(path: Path) -> list[Any]:
    return read_chunks(path)


@dataclass(frozen=True)
class ViewInfo:
    kind: str  # Rerun's class identifier: 3D, 2D, TextLog, TextDocument, TimeSeries, StateTimeline, ...
    name: str
    origin: str
    contents: tuple[str, ...]  # the view's entity query ("+ /a/**", "- /b/**"; "$origin/**" by default)
    eye: tuple[tuple[float, ...], tuple[float, ...]] | None = None  # a 3D view's opening (position, target)


@dataclass
class BlueprintContents:
    """A recording's default layout as stored in the file (its blueprint store)."""

    views: list[ViewInfo] = field(default_factory=list)
    auto_layout: bool | None = None
    auto_views: bool | None = None
    panels: dict[str, int] = field(default_factory=dict)  # panel -> state (1 hidden, 2 collapsed, 3 expanded)
    timeline: str | None = None  # the time panel's active timeline

    def view(self, name: str) -> ViewInfo:
        for v in self.views:
            if v.name == name:
                return v
        raise KeyError(f"no view named {name!r} (views: {[v.name for v in self.views]})")


def _first(values: dict[str, Any], key: str) -> Any:
    v = values.get(key)
    while isinstance(v, list) and len(v) == 1:
        v = v[0]
    return v


def read_blueprint(path: str | Path) -> BlueprintContents | None:
    """The default blueprint of a recording, or None when the file carries none."""
    from rerun.chunk import RrdReader

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reader = RrdReader(str(path))
        stores = reader.blueprints()
        if not stores:
            return None
        chunks = list(reader.stream(store=stores[0]).to_chunks())
    comps: dict[str, dict[str, Any]] = {}
    for ch in chunks:
        batch = ch.to_record_batch()
        ent = comps.setdefault(str(ch.entity_path).lstrip("/"), {})
        for name in batch.schema.names:
            if ":" in name:
                values = [v for v in batch.column(name).to_pylist() if v is not None]
                if values:
                    ent[name] = values[-1]
    bp = BlueprintContents()
    for ent, values in sorted(comps.items()):
        if ent.startswith("view/") and ent.count("/") == 1:
            query = comps.get(f"{ent}/ViewContents", {}).get("ViewContents:query") or []
            controls = comps.get(f"{ent}/EyeControls3D", {})
            position, target = _first(controls, "EyeControls3D:position"), _first(controls, "EyeControls3D:look_target")
            bp.views.append(
                ViewInfo(
                    kind=str(_first(values, "ViewBlueprint:class_identifier")),
                    name=str(_first(values, "ViewBlueprint:display_name")),
                    origin=str(_first(values, "ViewBlueprint:space_origin")),
                    contents=tuple(query),
                    eye=None if position is None or target is None else (tuple(position), tuple(target)),
                )
            )
        elif ent.endswith("_panel"):
            state = _first(values, "PanelBlueprint:state")
            state = _first(values, "TimePanelBlueprint:state") if state is None else state
            if state is not None:
                bp.panels[ent] = int(state)
    viewport = comps.get("viewport", {})
    bp.auto_layout = _first(viewport, "ViewportBlueprint:auto_layout")
    bp.auto_views = _first(viewport, "ViewportBlueprint:auto_views")
    bp.timeline = _first(comps.get("time_panel", {}), "TimePanelBlueprint:timeline")
    return bp


def complete_prefix(data: bytes) -> int:
    """Length of the longest prefix of ``data`` made of whole frames (0 when not an RRD stream)."""
    return scan_frames(data)[0]


def read_recording(path: str | Path) -> RecordingContents:
    p = Path(path)
    if not p.is_file():
        raise RecordingError(f"recording {p} does not exist")
    data = p.read_bytes()
    n, finished = scan_frames(data)
    try:
        contents = _collect(p, _read_chunks(p))
        if finished:
            return contents
        # The reader may accept a cut stream silently: the missing end marker says it is cut.
        first_error = "no end-of-stream marker: the recording was cut short"
    except RuntimeError as exc:
        first_error = str(exc).replace(str(p), p.name)
    if data[:4] != _MAGIC:
        raise RecordingError(f"{p} is not a Rerun recording (starts with {data[:4]!r}, expected {_MAGIC!r})")
    contents = None
    if n > _FILE_HEADER:
        with tempfile.TemporaryDirectory() as tmp:
            part = Path(tmp) / "prefix.rrd"
            part.write_bytes(data[:n])
            try:
                contents = _collect(p, _read_chunks(part))
                contents.salvaged_bytes = n
            except RuntimeError:
                contents = None
    raise RecordingError(
        f"{p} is damaged or truncated ({first_error}); "
        + (f"read the first {n} of {len(data)} bytes" if contents is not None else "nothing could be read"),
        contents,
    )


__all__ = ["attempt_outcome", "format_attempt_table", "read_recording", "scan_frames", "state_sequence"]


def format_attempt_table(rows: list[dict[str, Any]]) -> str:
    header = f"{'round':>5} {'attempt':>7} {'score':>6} {'label':>5}  {'outcome':28s} states"
    lines = [header, "-" * len(header)]
    for r in rows:
        g = r.get("grasp") or {}
        score = g.get("score")
        gt = r.get("ground_truth_success")
        lines.append(
            f"{r.get('round_index', 0):>5} {r.get('attempt_index', 0):>7} "
            f"{'-' if score is None else f'{score:.3f}':>6} {'-' if gt is None else ('yes' if gt else 'no'):>5}  "
            f"{attempt_outcome(r):28s} {state_sequence(r)}"
        )
    if not rows:
        lines.append("(no attempts)")
    return "\n".join(lines)
