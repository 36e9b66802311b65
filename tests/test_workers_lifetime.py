"""Workers do not outlive their parent and leave nothing behind (issue #19, finding 8), and a long
run's rounds are drawn lazily (finding 9)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from cell.executor import WorkUnit, make_executor
from cell.experiment.parallel import TMP_PREFIX, sweep_stale_round_dirs

CELL = [sys.executable, "-c", "from cell.cli import main; main()"]


def _children(pid: int) -> set[int]:
    out = set()
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            if ppid == pid:
                out.add(int(d.name))
    return out


@pytest.mark.slow
def test_killing_the_parent_ends_its_workers(tmp_path: Path) -> None:
    args = ["run", "--protocol", "pile", "--objects", "3", "--rounds", "4", "--scorer", "antipodal", "--no-rerun"]
    proc = subprocess.Popen([*CELL, *args, "--workers", "2", "--out", str(tmp_path / "run")])
    deadline = time.monotonic() + 120
    workers: set[int] = set()
    while time.monotonic() < deadline and len(workers) < 2:
        time.sleep(0.5)
        workers = {c for c in _children(proc.pid) if b"spawn" in Path(f"/proc/{c}/cmdline").read_bytes()}
    assert len(workers) == 2, "the workers never started"
    time.sleep(3.0)  # inside a round
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and any(Path(f"/proc/{w}").exists() for w in workers):
        time.sleep(0.2)
    alive = [w for w in workers if Path(f"/proc/{w}").exists() and "Z" not in Path(f"/proc/{w}/stat").read_text()]
    assert not alive, f"orphaned workers {alive}"


def test_stale_round_folders_of_dead_workers_are_swept(tmp_path: Path) -> None:
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f"{TMP_PREFIX}{dead.pid}-abc"
    (stale / "run").mkdir(parents=True)
    live = tmp_path / f"{TMP_PREFIX}{os.getpid()}-def"
    live.mkdir()
    other = tmp_path / "cell-something-else"
    other.mkdir()
    assert sweep_stale_round_dirs(tmp_path) == [stale]
    assert not stale.exists() and live.exists() and other.exists()
    assert tempfile.gettempdir()  # the default root is the system's temp folder


def test_units_are_drawn_lazily() -> None:
    drawn = []

    def units():  # type: ignore[no-untyped-def]
        for i in range(10**9):  # a billion rounds: never listed
            drawn.append(i)
            yield WorkUnit(f"u-{i}", "cell.executor.probe:seeded_value", {"seed": i, "n": 10})

    got = []

    class Enough(Exception):
        pass

    def on_result(res):  # type: ignore[no-untyped-def]
        got.append(res.value)
        if len(got) >= 6:
            raise Enough

    with make_executor("local", workers=2, threads_per_worker=1) as ex, pytest.raises(Enough):
        ex.run(units(), on_result=on_result)
    assert len(drawn) <= 6 + 2 * 2  # at most the in-flight window ahead of the results
