"""`cell run --viewer` / `--viewer-url`: the recording streams to a viewer while the run goes and
run.rrd is written as well; without a display the run says how to watch it and still writes the file."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cell.cli import app
from cell.experiment.live import viewer_address
from cell.experiment.runfolder import read_jsonl
from cell.logging import entities as E
from cell.logging.rrdfile import entity, read_chunks_salvaged
from cell.replay.rrd import read_recording

RUN = ["run", "--protocol", "single", "--objects", "1", "--rounds", "1", "--seed", "5", "--max-attempts", "1"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_viewer_options_that_cannot_work_are_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from cell.errors import UserError

    rrd = tmp_path / "run.rrd"
    with pytest.raises(UserError, match="choose one"):
        viewer_address(True, "rerun+http://127.0.0.1:9876/proxy", rrd)
    with pytest.raises(UserError, match="--workers"):
        viewer_address(True, None, rrd, workers=2)
    with pytest.raises(UserError, match="--no-rerun"):
        viewer_address(False, "rerun+http://127.0.0.1:9876/proxy", rrd, recorded=False)
    with pytest.raises(UserError, match="rerun\\+http"):
        viewer_address(False, "localhost:9876", rrd)
    assert viewer_address(False, None, rrd) == (None, None)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    address, note = viewer_address(True, None, rrd)
    assert address is None and "no display" in note and str(rrd) in note and "--viewer-url" in note


@pytest.mark.slow
def test_a_headless_run_with_viewer_says_how_to_watch_and_writes_the_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    res = CliRunner().invoke(app, [*RUN, "--scorer", "antipodal", "--viewer", "--out", str(tmp_path / "r")])
    assert res.exit_code == 0, res.output
    assert "no display" in res.output and "--viewer-url" in res.output
    assert read_recording(tmp_path / "r" / "run.rrd").attempts


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("rerun") is None, reason="needs the rerun executable")
def test_a_run_streams_its_recording_to_a_viewer_and_writes_the_file(tmp_path: Path) -> None:
    port = _free_port()
    received = tmp_path / "received.rrd"
    server = subprocess.Popen(
        ["rerun", "--serve-grpc", "--port", str(port), "--save", str(received)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,  # `rerun` may be a wrapper around the server: signal the whole group
    )
    try:
        for _ in range(100):  # until it listens
            try:
                socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
                break
            except OSError:
                time.sleep(0.1)
        url = f"rerun+http://127.0.0.1:{port}/proxy"
        run = tmp_path / "r"
        res = CliRunner().invoke(app, [*RUN, "--scorer", "antipodal", "--viewer-url", url, "--out", str(run)])
        assert res.exit_code == 0, res.output
        assert f"streaming the recording to {url}" in res.output
        time.sleep(1.0)
    finally:
        os.killpg(server.pid, signal.SIGINT)  # the server finishes its file on Ctrl-C
        try:
            server.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(server.pid, signal.SIGKILL)
    rows, _ = read_jsonl(run / "attempts.jsonl")
    in_file = read_recording(run / "run.rrd")
    assert [a["attempt_index"] for a in in_file.attempts] == [r["attempt_index"] for r in rows]
    chunks, _ = read_chunks_salvaged(received)  # what the viewer's side got, while the run went
    streamed = {entity(c) for c in chunks}
    assert {E.ATTEMPT_ENTITY, E.CLOUD, E.ROBOT_JOINTS} <= streamed
    assert any(e.startswith(E.SIM_OBJECTS + "/") for e in streamed)
