"""Exit codes say what happened (issue #19, finding 4): 130 on Ctrl-C (in process and with
--workers), the code of a command's own ``typer.Exit``, 2 for a named error."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cell.cli import app
from cell.cli.exits import run_cli

CELL = [sys.executable, "-c", "from cell.cli import main; main()"]


def test_a_commands_own_exit_code_is_kept(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture) -> None:
    # `cell detect` with the camera looking away from the table finds no table: it exits 1
    args = ["cell", "detect", "--objects", "1", "--scorer", "none", "--set", "camera.target=[0.9, 3.0, 0.75]"]
    monkeypatch.setattr(sys, "argv", args)
    assert run_cli(app) == 1
    assert "not ok" in capsys.readouterr().out


def test_a_camera_looking_nowhere_is_a_named_error(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    monkeypatch.setattr(sys, "argv", ["cell", "detect", "--set", "camera.eye=[0.5, 0.0, 0.0]"])
    assert run_cli(app) == 2
    assert "camera" in capsys.readouterr().err


def _interrupt(args: list[str], tmp_path: Path, sig: int = signal.SIGINT) -> tuple[int, str]:
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [*CELL, "run", *args, "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,  # its own process group, as a terminal's foreground job
    )
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and proc.poll() is None:
        t = out / "transitions.jsonl"
        if t.is_file() and t.stat().st_size > 0 or (out / "retries.jsonl").exists():
            break
        time.sleep(0.2)
    time.sleep(1.0)
    os.killpg(proc.pid, sig)  # Ctrl-C reaches the whole foreground group (a service manager's stop too)
    text, _ = proc.communicate(timeout=120)
    return proc.returncode, text


BASE = ["--protocol", "pile", "--objects", "3", "--rounds", "4", "--seed", "1", "--scorer", "antipodal", "--no-rerun"]


@pytest.mark.slow
def test_ctrl_c_in_process_exits_130(tmp_path: Path) -> None:
    rc, text = _interrupt(BASE, tmp_path)
    assert rc == 130, text[-2000:]
    assert "interrupted" in text and "Traceback" not in text


@pytest.mark.slow
def test_ctrl_c_with_workers_exits_130(tmp_path: Path) -> None:
    rc, text = _interrupt([*BASE, "--workers", "2"], tmp_path)
    assert rc == 130, text[-2000:]


@pytest.mark.slow
def test_sigterm_ends_a_run_as_ctrl_c_does(tmp_path: Path) -> None:
    """Before: SIGTERM (systemd, docker, tmux's kill) ended the process where it stood: no
    servoStop from the client, a recording without its end, the run folder's lock left behind."""
    rc, text = _interrupt(BASE, tmp_path, signal.SIGTERM)
    assert rc == 128 + signal.SIGTERM, text[-2000:]
    assert "terminated (SIGTERM)" in text and "Traceback" not in text
    assert f"finish the run with: cell run --resume {tmp_path / 'run'}" in text
    rows = (tmp_path / "run" / "attempts.jsonl").read_text().splitlines()
    assert all(json.loads(r)["attempt_index"] >= 1 for r in rows)  # every row written is whole


ENDING = """
import os, signal, sys, time
import typer
from cell.cli.exits import run_cli

sig = int(sys.argv[1])
app = typer.Typer()
reached = []

@app.command()
def work() -> None:
    try:
        os.kill(os.getpid(), sig)
        time.sleep(5.0)  # the handler raises inside this call
        reached.append("slept on")
    finally:
        reached.append("cleaned up")

previous = signal.getsignal(sig)
sys.argv = ["cell"]
code = run_cli(app)
print("reached", reached, "restored", signal.getsignal(sig) is previous)
sys.exit(code)
"""


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_an_ending_signal_raises_where_the_program_is(sig: int) -> None:
    # in a process of its own: in the suite's, another library's handler may be installed (Ray's)
    done = subprocess.run([sys.executable, "-c", ENDING, str(int(sig))], capture_output=True, text=True, timeout=120)
    assert done.returncode == 128 + sig, done.stdout + done.stderr
    assert "reached ['cleaned up'] restored True" in done.stdout
    assert f"terminated ({signal.Signals(sig).name})" in done.stderr


def test_a_disk_error_is_a_named_error_not_a_traceback(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    import errno

    import cell.cli.exits as X

    def full(*a: object, **k: object) -> None:
        raise OSError(errno.ENOSPC, "No space left on device", "/runs/x/attempts.jsonl")

    monkeypatch.setattr(X, "_signals_interrupt", lambda: __import__("contextlib").nullcontext())
    app_ = type("A", (), {"__call__": lambda self, **k: full()})()
    assert run_cli(app_) == 2  # type: ignore[arg-type]
    err = capsys.readouterr().err
    assert "error: /runs/x/attempts.jsonl: No space left on device" in err and "Traceback" not in err


DROPPED = """
import os, signal, sys, time
sys.path.insert(0, sys.argv[1])
import typer
from cell.cli.exits import run_cli
from cell.supervisor.runner import Runner
from test_fsm import O, S, Script, make_ctx

class Dropper:
    def __del__(self) -> None:
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5.0)  # the handler raises inside this call, and Python drops what __del__ raises

script = Script(perceive=[O.OK, O.AREA_CLEAR], verify=[O.HOLDING])
behaviours = script.behaviours()
score = behaviours[S.SCORE]

def score_dropping(ctx):
    Dropper()  # unreferenced at once: its __del__ runs here
    return score(ctx)

behaviours[S.SCORE] = score_dropping
app = typer.Typer()

@app.command()
def work() -> None:
    try:
        Runner(behaviours).run_round(make_ctx())
    finally:
        print("states", [s.value for s in script.calls])

sys.argv = ["cell"]
sys.exit(run_cli(app))
"""


def test_a_stop_signal_whose_exception_was_dropped_ends_the_round_at_the_next_state() -> None:
    """Before: a SIGTERM that arrived in a ``__del__`` (or a C extension's callback) raised where
    Python drops exceptions; the run went on to its end and only the exit code said terminated."""
    tests = str(Path(__file__).resolve().parent)
    done = subprocess.run([sys.executable, "-c", DROPPED, tests], capture_output=True, text=True, timeout=120)
    assert done.returncode == 128 + signal.SIGTERM, done.stdout + done.stderr
    assert "Exception ignored" in done.stderr  # the handler's raise was dropped, as in the field
    assert "states ['PERCEIVE', 'SAMPLE', 'SCORE']" in done.stdout, done.stdout + done.stderr
    assert "terminated (SIGTERM)" in done.stderr and "Traceback (most recent call last)" not in done.stdout


def test_a_noted_stop_ends_with_its_command() -> None:
    """A later run in the same process (a notebook, a test session) starts without the stop."""
    import cell.cli.exits as X
    from cell import stop_request
    from cell.supervisor.runner import Runner
    from cell.supervisor.states import Outcome

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from test_fsm import Script, make_ctx

    with X._signals_interrupt():
        stop_request.note(signal.SIGTERM)
        with pytest.raises(stop_request.Terminated):
            Runner(Script().behaviours()).run_round(make_ctx())
    script = Script(perceive=[Outcome.AREA_CLEAR])
    assert Runner(script.behaviours()).run_round(make_ctx()).end_state.value == "DONE"


def test_a_stop_noted_in_the_last_state_of_an_attempt_keeps_its_row() -> None:
    """The supervisor looked for a noted stop before closing the attempt at START: one that came in
    DROP ended the round with that finished attempt's row never written."""
    from cell import stop_request
    from cell.supervisor.runner import Runner
    from cell.supervisor.states import Outcome, State

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from test_fsm import Script, make_ctx

    script = Script(verify=[Outcome.HOLDING])
    behaviours = script.behaviours()
    drop = behaviours[State.DROP]

    def drop_then_stop(ctx):  # type: ignore[no-untyped-def]
        stop_request.note(signal.SIGTERM)  # as the handler does, its raise lost
        return drop(ctx)

    behaviours[State.DROP] = drop_then_stop
    rows: list[object] = []

    class Rows:
        def on_transition(self, ctx, t) -> None:  # type: ignore[no-untyped-def]
            pass

        def on_attempt(self, ctx, rec) -> None:  # type: ignore[no-untyped-def]
            rows.append(rec)

    try:
        with pytest.raises(stop_request.Terminated):
            Runner(behaviours, observers=[Rows()]).run_round(make_ctx())
    finally:
        stop_request.clear()
    assert len(rows) == 1 and script.calls[-1] is State.DROP
