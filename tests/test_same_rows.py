"""A run gives the same rows in one process, with N workers (local processes or Ray) and resumed
after a cut (issue #19, finding 6): every round starts on a fresh cell, so nothing carries over from
the round before (joint noise, sim time, contact caches). Rows are compared field by field, apart
from wall-clock timing fields."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cell.cli import app
from cell.experiment.compare import compare_folders

ARGS = ["run", "--protocol", "pile", "--objects", "3", "--rounds", "2", "--seed", "5", "--scorer", "antipodal"]
ARGS += ["--max-attempts", "2", "--no-rerun"]


def _run(out: Path, *extra: str) -> None:
    res = CliRunner().invoke(app, [*ARGS, "--out", str(out), *extra])
    assert res.exit_code == 0, res.output


@pytest.fixture(scope="module")
def in_process(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("same") / "in_process"
    _run(out)
    return out


@pytest.mark.slow
def test_two_local_workers_give_the_same_rows(in_process: Path, tmp_path: Path) -> None:
    _run(tmp_path / "w2", "--workers", "2", "--executor", "local")
    assert compare_folders(in_process, tmp_path / "w2", echo=False) == []


@pytest.mark.slow
def test_a_resumed_run_gives_the_same_rows(in_process: Path, tmp_path: Path) -> None:
    cut = tmp_path / "cut"
    shutil.copytree(in_process, cut)
    lines = (cut / "rounds.csv").read_text().splitlines(keepends=True)
    (cut / "rounds.csv").write_text("".join(lines[:2]))  # round 1 never finished
    (cut / "summary.json").unlink()  # (what it counted is checked in test_resume.py)
    res = CliRunner().invoke(app, ["run", "--resume", str(cut)])
    assert res.exit_code == 0, res.output
    assert compare_folders(in_process, cut, echo=False) == []


@pytest.mark.slow
def test_ray_workers_give_the_same_rows(in_process: Path, tmp_path: Path) -> None:
    pytest.importorskip("ray")
    _run(tmp_path / "ray", "--workers", "2", "--executor", "ray")
    assert compare_folders(in_process, tmp_path / "ray", echo=False) == []


def test_the_comparison_sees_a_changed_score(in_process: Path, tmp_path: Path) -> None:
    other = tmp_path / "other"
    shutil.copytree(in_process, other)
    text = (other / "attempts.jsonl").read_text()
    i = text.index('"score": ') + len('"score": ')
    (other / "attempts.jsonl").write_text(text[:i] + "0.123456789" + text[text.index(",", i) :])
    problems = compare_folders(in_process, other, echo=False)
    assert problems and "score" in problems[0]
