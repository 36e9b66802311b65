"""One recording per run: a ``--workers`` run and a resumed run each end with one run.rrd that
replays every round in order, whose attempt rows are the run folder's (`cell replay --summary`)."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from test_resume import _cut_after_first_round
from typer.testing import CliRunner

from cell.cli import app
from cell.experiment.runfolder import load_run
from cell.logging import entities as E
from cell.logging.rrdfile import entity, read_chunks, timeline_values
from cell.replay.rrd import format_attempt_table, read_blueprint, read_recording

BASE = ["run", "--protocol", "single", "--objects", "1", "--seed", "5", "--max-attempts", "2", "--scorer", "antipodal"]


def _cli(args: list[str]) -> str:
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    return res.output


def _without_sizes(row: dict) -> dict:
    # the folder's row also carries the recording's size, measured after the row was logged
    return json.loads(json.dumps(dict(row, extra={k: v for k, v in row["extra"].items() if "rrd_bytes" not in k})))


def _round_spans(path: Path) -> dict[int, tuple[int, int]]:
    """sim_time (ns) covered by each round's rows."""
    lo: dict[int, int] = {}
    hi: dict[int, int] = {}
    for c in read_chunks(path):
        r, t = timeline_values(c, E.ROUND), timeline_values(c, E.SIM_TIME)
        if r is None or t is None:
            continue
        for v in np.unique(r):
            ts = t[r == v]
            lo[int(v)] = min(lo.get(int(v), ts.min()), int(ts.min()))
            hi[int(v)] = max(hi.get(int(v), ts.max()), int(ts.max()))
    return {k: (lo[k], hi[k]) for k in sorted(lo)}


def _check_one_file(run: Path, rounds: int) -> None:
    assert (run / "run.rrd").is_file() and not (run / "recordings").exists()
    attempts, round_rows, _ = load_run(run)
    c = read_recording(run / "run.rrd")
    assert [r["round_index"] for r in c.rounds] == list(range(rounds))
    assert c.attempts == [_without_sizes(a) for a in attempts]  # every round's rows, each once
    spans = _round_spans(run / "run.rrd")
    assert sorted(spans) == list(range(rounds))
    ends = [spans[r] for r in range(rounds)]
    assert all(a[1] < b[0] for a, b in zip(ends, ends[1:], strict=False)), ends  # the rounds in order
    out = _cli(["replay", str(run), "--summary"])
    assert format_attempt_table(attempts) in out
    # static data (the robot model, the bin) once, not once per source file
    static = Counter(
        (entity(ch), name)
        for ch in read_chunks(run / "run.rrd")
        if ch.is_static
        for name in ch.to_record_batch().schema.names
        if ":" in name
    )
    assert static[("robot/ur5_robotiq_2f85/visual_geometries/base_link/visual_0", "Asset3D:blob")] == 1
    assert static[("sim/bin", "Mesh3D:vertex_positions")] == 1
    assert max(static.values()) == 1
    bp = read_blueprint(run / "run.rrd")
    assert bp is not None and bp.view("Scene").kind == "3D"
    assert json.loads((run / "summary.json").read_text())["recordings"] == ["run.rrd"]


@pytest.mark.slow
def test_a_parallel_run_ends_with_one_recording(tmp_path: Path) -> None:
    run = tmp_path / "w"
    _cli([*BASE, "--rounds", "3", "--workers", "2", "--out", str(run)])
    _check_one_file(run, 3)


@pytest.mark.slow
def test_a_resumed_run_ends_with_one_recording_without_the_cut_round(tmp_path: Path) -> None:
    full = tmp_path / "full"
    _cli([*BASE, "--rounds", "2", "--out", str(full)])
    cut = tmp_path / "cut"
    _cut_after_first_round(full, cut)  # killed during round 1: its row never landed
    data = (cut / "run.rrd").read_bytes()
    (cut / "run.rrd").write_bytes(data[: len(data) - 2000])  # ... and the recording cut mid-write
    assert "1 of 2 rounds done" in _cli(["run", "--resume", str(cut)])
    _check_one_file(cut, 2)

    # the same rounds as the uncut run's recording (round 1 rerun from its seed, the stale rows gone)
    def key(rows: list[dict]) -> list[tuple]:
        return [(a["round_index"], a["attempt_index"], a["grasp"]["score"], a["ground_truth_success"]) for a in rows]

    assert key(read_recording(cut / "run.rrd").attempts) == key(read_recording(full / "run.rrd").attempts)
