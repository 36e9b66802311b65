"""Read a run's .rrd without a viewer (``rerun.chunk.RrdReader``) and rebuild its attempt table.

rerun-sdk 0.41 has no dataframe API; the reader gives chunks (entity path + an Arrow record
batch). A truncated file (a run that crashed, a partial copy) makes the reader fail as a whole, so
``read_recording`` then salvages the complete frames in front of the damage and reads those.
"""

from __future__ import annotations

import json
import struct
import tempfile
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cell.logging.rerun_log import ATTEMPT_ENTITY, ROUND_ENTITY, STATE_ENTITY, TRANSITION_ENTITY

# RRD stream layout of rerun-sdk 0.41 (rerun pinned <0.42 in pyproject): a 12-byte file header
# ("RRF2", version, options), then frames of (kind: u64 LE, length: u64 LE, payload).
_FILE_HEADER = 12
_FRAME_HEADER = 16
_MAGIC = b"RRF2"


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
    from rerun.chunk import RrdReader

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "no footer/manifest" on streamed files is expected
        return list(RrdReader(str(path)).stream().to_chunks())


def scan_frames(data: bytes) -> tuple[int, bool]:
    """(length of the longest prefix made of whole frames, whether the end-of-stream marker was
    reached). 0 when not an RRD stream. A recording whose writer finished has the marker; one cut
    short (a crash, a partial copy) has not, whatever its reader makes of the rest."""
    if len(data) < _FILE_HEADER or data[:4] != _MAGIC:
        return 0, False
    off = _FILE_HEADER
    while off + _FRAME_HEADER <= len(data):
        kind, length = struct.unpack_from("<QQ", data, off)
        end = off + _FRAME_HEADER + length
        if end > len(data) or kind > 16:
            break
        if kind == 0:  # end-of-stream marker (its payload is the index); what follows is the footer
            return off, True
        off = end
    return off, False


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


STATE_ABBREV = {
    "PERCEIVE": "P",
    "SAMPLE": "S",
    "SCORE": "Sc",
    "PLAN": "Pl",
    "GRASP": "G",
    "VERIFY": "V",
    "DROP": "D",
    "RECOVER": "R",
    "FAULT": "F",
    "DONE": "X",
}


def state_sequence(row: dict[str, Any]) -> str:
    return ">".join(STATE_ABBREV.get(t["source"], t["source"]) for t in row.get("transitions", []))


def attempt_outcome(row: dict[str, Any]) -> str:
    ok = row["verify_success"] if "verify_success" in row else row.get("extra", {}).get("success")
    return f"{'success' if ok else 'failure'} ({row.get('verify_outcome') or '-'})"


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
