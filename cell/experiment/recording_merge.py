"""One recording per run: after a ``--workers`` or resumed run, ``run.rrd`` is rewritten to hold
every finished round in round order, and the files it was made from (``recordings/*.rrd``: one per
executor unit, ``round-NNNNN.rrd``, or a resumed hardware run's ``from-round-NNNNN.rrd``) are
removed.

The sources are the run's own ``run.rrd`` (an in-process run, or an earlier merge; possibly cut
short by a crash, then its whole frames are used) and those files; every row carries its round on
the ``round`` timeline. Only rounds in rounds.csv count, and a round in a later source replaces
the same round in an earlier one, so the rows of a round that was cut and run again are dropped.
Each unit's clock starts at zero, so each round's ``sim_time`` is shifted to begin after the
previous round's end (a recording made in one process has them in order already); the robot
model and other static data are written once.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from cell.experiment.rows import read_rounds
from cell.experiment.runfolder import RECORDING, ROUNDS, RunFolderError
from cell.logging import entities as E
from cell.logging.rrdfile import (
    entity,
    keep_rows,
    layout_for,
    map_column,
    read_chunks,
    read_chunks_salvaged,
    timeline_values,
    write_chunks,
)

RECORDINGS = "recordings"  # the per-round files of executor units
GAP_NS = 1_000_000_000  # one second of sim time between rounds taken from different processes


def _by_round(chunks: list[Any], wanted: set[int]) -> tuple[list[Any], dict[int, list[Any]]]:
    """(static chunks and rows without a round, {round: its rows}) for the rounds in ``wanted``."""
    loose: list[Any] = []
    rounds: dict[int, list[Any]] = defaultdict(list)
    for c in chunks:
        r = None if c.is_static else timeline_values(c, E.ROUND)
        if r is None:
            loose.append(c)
            continue
        for value in np.unique(r):
            if int(value) in wanted:
                part = keep_rows(c, r == value)
                if part is not None:
                    rounds[int(value)].append(part)
    return loose, rounds


def _span(chunks: list[Any]) -> tuple[int, int] | None:
    ts = [v for c in chunks if (v := timeline_values(c, E.SIM_TIME)) is not None and len(v)]
    return (int(min(v.min() for v in ts)), int(max(v.max() for v in ts))) if ts else None


def _once(static: list[Any]) -> list[Any]:
    """Static data once: of the static chunks with the same entity and components, the last
    (every source carries the same robot model and fixtures); rows without a round all kept."""
    latest: dict[tuple[str, tuple[str, ...]], Any] = {}
    for i, c in enumerate(static):
        if not c.is_static:  # a row without a round: kept as it is
            latest[(f"#{i}", ())] = c
            continue
        names = tuple(sorted(n for n in c.to_record_batch().schema.names if ":" in n))
        latest.pop((entity(c), names), None)  # re-inserted: kept in the order last seen
        latest[(entity(c), names)] = c
    return list(latest.values())


def merge_round_recordings(folder: Path) -> dict[str, Any]:
    """Rewrite ``folder/run.rrd`` from its sources (see the module); returns the summary fields
    ``recordings`` and ``rrd_bytes``. Nothing to merge: the folder is left as it is."""
    parts = sorted((folder / RECORDINGS).glob("*.rrd")) if (folder / RECORDINGS).is_dir() else []
    main = folder / RECORDING
    if not parts:
        return {"recordings": [RECORDING] if main.is_file() else [], "rrd_bytes": _size(main)}
    done = {int(r["round_index"]) for r in read_rounds(folder / ROUNDS)[0]}
    static: list[Any] = []
    rounds: dict[int, list[Any]] = {}
    # every source labels its rows with their round; a later source (a unit's file, a resumed
    # part) replaces what an earlier one (run.rrd, cut in that round) held of the same round
    for i, src in enumerate([main, *parts] if main.is_file() else parts):
        chunks = read_chunks_salvaged(src)[0] if i == 0 and src == main else read_chunks(src)
        loose, got = _by_round(chunks, done)
        static += loose
        rounds.update(got)
    out = _once(static)
    end = None
    for r in sorted(rounds):
        span = _span(rounds[r])
        shift = 0 if span is None or end is None else max(0, end + GAP_NS - span[0])
        if shift:
            rounds[r] = [map_column(c, E.SIM_TIME, lambda t, s=shift: t + s) for c in rounds[r]]
        if span is not None:
            end = span[1] + shift
        out += rounds[r]
    write_chunks(main, out, layout_for(out), application_id="cell", recording_id="run")
    _check(main, done)
    for p in parts:
        p.unlink()
    if not any((folder / RECORDINGS).iterdir()):
        (folder / RECORDINGS).rmdir()
    return {"recordings": [RECORDING], "rrd_bytes": _size(main)}


def _check(path: Path, done: set[int]) -> None:
    """The merged file reads back, and holds no round that rounds.csv lacks."""
    chunks = read_chunks(path)
    seen = {int(v) for c in chunks if (r := timeline_values(c, E.ROUND)) is not None for v in np.unique(r)}
    if not seen <= done:
        raise RunFolderError(f"{path}: merged recording holds rounds {sorted(seen - done)} that rounds.csv lacks")


def _size(p: Path) -> int | None:
    return p.stat().st_size if p.is_file() else None
