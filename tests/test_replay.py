"""`cell replay` on good, truncated and missing recordings; `cell fsm` output."""

from __future__ import annotations

import pytest
from test_rerun import _run
from typer.testing import CliRunner

from cell.cli import app
from cell.supervisor.states import TABLE, Outcome


def test_replay_summary_prints_the_attempts(tmp_path):
    _run(tmp_path, [Outcome.HOLDING, Outcome.MISSED])
    res = CliRunner().invoke(app, ["replay", str(tmp_path), "--summary"])
    assert res.exit_code == 0, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip().startswith("0 ")]
    assert len(lines) == 2 and "success (holding)" in lines[0] and "failure (missed)" in lines[1]
    assert "round 0: 2 attempts" in res.output


def test_replay_truncated_file_prints_what_it_read_and_fails(tmp_path):
    _run(tmp_path, [Outcome.HOLDING, Outcome.HOLDING, Outcome.HOLDING])
    data = (tmp_path / "run.rrd").read_bytes()
    cut = tmp_path / "cut.rrd"
    cut.write_bytes(data[: len(data) - len(data) // 5])
    res = CliRunner().invoke(app, ["replay", str(cut), "--summary"])
    assert res.exit_code != 0
    assert "attempts read before the damage" in res.output


def test_replay_errors_are_one_line(tmp_path):
    r = CliRunner()
    res = r.invoke(app, ["replay", str(tmp_path / "nope.rrd"), "--summary"])
    assert res.exit_code != 0 and "does not exist" in str(res.exception or res.output)
    res = r.invoke(app, ["replay", str(tmp_path), "--resim"])
    assert res.exit_code != 0 and "--attempt" in str(res.exception or res.output)
    (tmp_path / "attempts.jsonl").write_text("")  # a run folder made with --no-rerun
    res = r.invoke(app, ["replay", str(tmp_path), "--summary"])
    assert res.exit_code != 0 and f"cell report {tmp_path}" in str(res.exception or res.output)


def test_cell_fsm_prints_the_table_and_dot():
    r = CliRunner()
    res = r.invoke(app, ["fsm"])
    assert res.exit_code == 0
    n_rows = sum(len(row) for row in TABLE.values())
    assert len(res.output.strip().splitlines()) == n_rows + 2
    assert "PLAN      plan_failed               PLAN" in res.output
    res = r.invoke(app, ["fsm", "--dot"])
    assert res.exit_code == 0 and res.output.startswith("digraph") and res.output.count("->") == n_rows + 1


def test_replay_cut_at_a_frame_boundary_is_still_reported_as_cut(tmp_path):
    """Whole frames but no end-of-stream marker: the reader may accept it, the replay must not."""
    from cell.replay.rrd import RecordingError, read_recording, scan_frames

    _run(tmp_path, [Outcome.HOLDING, Outcome.HOLDING])
    data = (tmp_path / "run.rrd").read_bytes()
    end, finished = scan_frames(data)
    assert finished and 0 < end < len(data)
    cut = tmp_path / "cut.rrd"
    cut.write_bytes(data[:end])
    with pytest.raises(RecordingError, match="cut short") as err:
        read_recording(cut)
    assert err.value.contents is not None
