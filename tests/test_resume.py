"""`cell run --resume DIR`: a run cut mid-round is finished with each round counted once and the
same rows as an uncut run; a finished run can be extended; bad resumes are refused clearly."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cell.cli import app
from cell.experiment.resume import RESUMES
from cell.experiment.runfolder import load_run

BASE = ["run", "--protocol", "single", "--objects", "1", "--seed", "5", "--max-attempts", "2", "--no-rerun"]


def _cli(args: list[str]) -> str:
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    return res.output


def _err(args: list[str]) -> str:
    res = CliRunner().invoke(app, args)
    assert res.exit_code != 0, res.output
    return str(res.exception or "") + res.output


def _rows(run: Path) -> list[tuple]:
    attempts, _, _ = load_run(run)
    return [
        (a["round_index"], a["attempt_index"], (a.get("grasp") or {}).get("score"), a["ground_truth_success"])
        for a in attempts
    ]


def _metrics(run: Path) -> dict:
    s = json.loads((run / "summary.json").read_text())
    return {k: s[k] for k in ("rounds", "attempts", "successes", "gsr", "dr", "objects_placed", "objects_removed")}


def _cut_after_first_round(src: Path, dst: Path) -> None:
    """dst = src as if the run had been killed during round 1: its round row gone, its attempt
    rows left behind, the last one torn mid-line, and summary.json as round 0 left it (it counts
    round 0's rows only)."""
    shutil.copytree(src, dst)
    lines = (dst / "rounds.csv").read_text().splitlines(keepends=True)
    (dst / "rounds.csv").write_text("".join(lines[:2]))  # header + round 0
    summary = json.loads((dst / "summary.json").read_text())
    digests = {}
    for name in ("attempts.jsonl", "transitions.jsonl", "rounds.csv"):
        data = (dst / name).read_bytes()
        ends = [i + 1 for i, b in enumerate(data) if b == ord("\n")]
        rows = [json.loads(ln) for ln in data.splitlines()] if name.endswith(".jsonl") else None
        n = len(data) if rows is None else max([e for e, r in zip(ends, rows, strict=False) if r["round_index"] == 0])
        digests[name] = {"bytes": n, "sha256": hashlib.sha256(data[:n]).hexdigest()}
    (dst / "summary.json").write_text(json.dumps({**summary, "file_digests": digests}))
    data = (dst / "attempts.jsonl").read_bytes()
    (dst / "attempts.jsonl").write_bytes(data[:-25])


@pytest.mark.slow
def test_a_cut_run_resumes_to_the_same_rows_and_a_finished_run_extends(tmp_path: Path) -> None:
    full = tmp_path / "full"
    _cli([*BASE, "--rounds", "2", "--scorer", "antipodal", "--out", str(full)])
    assert _metrics(full)["rounds"] == 2
    cut = tmp_path / "cut"
    _cut_after_first_round(full, cut)
    assert _rows(cut) != _rows(full)  # round 1's row gone and its last attempt row torn
    out = _cli(["run", "--resume", str(cut)])
    assert "1 of 2 rounds done" in out
    assert _rows(cut) == _rows(full)  # round 1 rerun from its seed, its stale rows gone, none doubled
    assert _metrics(cut) == _metrics(full)
    names = {a["extra"].get("execution_file") for a in load_run(cut)[0]}
    assert names == {a["extra"].get("execution_file") for a in load_run(full)[0]}
    assert all((cut / n).is_file() for n in names if n)
    resumes = [json.loads(ln) for ln in (cut / RESUMES).read_text().splitlines()]
    assert resumes[-1]["rounds_done"] == 1 and resumes[-1]["rounds_to_run"] == [1]
    assert not (cut / "recordings").exists()  # started with --no-rerun: stays without a recording
    # a finished run: nothing to do, then extended by a round (seed 5 + 2)
    assert "running 0" in _cli(["run", "--resume", str(cut)])
    assert _metrics(cut) == _metrics(full)
    _cli(["run", "--resume", str(cut), "--rounds", "3"])
    _, rounds, _ = load_run(cut)
    assert [r["scene_seed"] for r in rounds] == [5, 6, 7]
    assert _metrics(cut)["rounds"] == 3


@pytest.mark.slow
def test_a_cut_comparison_resumes_the_scorer_that_never_started(tmp_path: Path) -> None:
    out = tmp_path / "cmp"
    _cli([*BASE, "--rounds", "1", "--scorer", "antipodal,random", "--out", str(out)])
    before = _rows(out / "random")
    for p in (out / "random").iterdir():  # as if killed before `random` began: only its config left
        if p.name != "config.toml":
            shutil.rmtree(p) if p.is_dir() else p.unlink()
    res = _cli(["run", "--resume", str(out)])
    assert "antipodal" in res and "random" in res
    assert _rows(out / "random") == before


def test_bad_resumes_are_refused_with_the_reason(tmp_path: Path) -> None:
    assert "not a run folder" in _err(["run", "--resume", str(tmp_path)])
    assert "no such folder" in _err(["run", "--resume", str(tmp_path / "nope")])
    run = tmp_path / "r"
    run.mkdir()
    (run / "config.toml").write_text("[supervisor]\nrounds = 4\n")
    assert "drop --scorer" in _err(["run", "--resume", str(run), "--scorer", "random"])
    assert "a resume can only add rounds" in _err(["run", "--resume", str(run), "--rounds", "2"])
    (run / "attempts.jsonl").write_text('{"attempt_index": 1}\n')
    assert "attempts.jsonl: row 1 has no valid round_index" in _err(["run", "--resume", str(run)])
    (run / "config.toml").write_text("[supervisor]\nrounds = 'x'\n")
    assert "supervisor.rounds" in _err(["run", "--resume", str(run)])


def test_a_run_folder_naming_a_relative_path_is_refused(tmp_path: Path) -> None:
    """Review 32a, finding 2: a run folder written before paths were made absolute names its camera
    calibration relative to a directory it does not record; resuming read whatever was there."""
    run = tmp_path / "r"
    run.mkdir()
    (run / "config.toml").write_text('[hardware.realsense]\nextrinsics_file = "calib/T_world_camera.json"\n')
    said = " ".join(_err(["run", "--resume", str(run)]).split())
    assert "hardware.realsense.extrinsics_file = 'calib/T_world_camera.json'" in said
    assert "write the absolute path into" in said and "start a new run" in said


def test_a_resume_with_weights_changed_since_the_run_began_is_refused(tmp_path: Path) -> None:
    """A retrained best.pt copied over the same path between the cut and the resume: the rounds
    before the cut were scored by the old model, so the run would measure neither."""
    from cell.scoring.weights import shipped_weights

    weights = tmp_path / "best.pt"
    shutil.copy(shipped_weights(2), weights)
    run = tmp_path / "run"
    _cli(
        [*BASE, "--rounds", "2", "--scorer", "pointnetgpd", "--set", f'scoring.weights="{weights}"', "--out", str(run)]
    )
    recorded = json.loads((run / "weights.json").read_text())
    assert recorded["sha256"] == hashlib.sha256(weights.read_bytes()).hexdigest()
    shutil.copy(shipped_weights(3), weights)  # other weights at the same path
    said = _err(["run", "--resume", str(run), "--rounds", "3"])
    assert "the scorer's weights changed since the run started" in said and str(weights) in said, said
    shutil.copy(shipped_weights(2), weights)  # put back: the run goes on
    _cli(["run", "--resume", str(run), "--rounds", "3"])


def test_a_folder_changed_since_its_summary_is_refused_before_a_resume_drops_anything(tmp_path: Path) -> None:
    """rounds.csv lost its last row (a truncated copy): the resume took that finished round for an
    unfinished one, deleted its rows and execution files, ran it again, then refused the folder for
    good. Now it is refused first, naming the file, and nothing in the folder changes."""
    run = tmp_path / "run"
    _cli([*BASE, "--rounds", "2", "--out", str(run)])
    lines = (run / "rounds.csv").read_text().splitlines(keepends=True)
    (run / "rounds.csv").write_text("".join(lines[:-1]))
    before = {p.name: p.read_bytes() for p in run.rglob("*") if p.is_file() and p.name != ".lock"}
    said = _err(["run", "--resume", str(run)])
    assert "rounds.csv" in said and "not those summary.json counted" in said, said
    after = {p.name: p.read_bytes() for p in run.rglob("*") if p.is_file() and p.name != ".lock"}
    assert after == before


def test_an_edited_config_is_refused_and_a_newer_versions_keys_are_recorded(tmp_path: Path) -> None:
    """An edited seed and object count were continued silently (round 4 ran 5 objects on another
    seed rule in the same run), and config.toml was rewritten to claim every round ran with them."""
    run = tmp_path / "run"
    _cli([*BASE, "--rounds", "1", "--out", str(run)])
    text = (run / "config.toml").read_text()
    edited = text.replace("seed = 5", "seed = 100", 1)
    assert edited != text
    (run / "config.toml").write_text(edited)
    said = _err(["run", "--resume", str(run), "--rounds", "2"])
    assert "config.toml was edited since the run started" in said and "scene.seed: 5 -> 100" in said, said
    # a key the run's version did not have (a newer version's setting, at its default): continued, recorded
    (run / "config.toml").write_text(text.replace("bin_padding = ", "# bin_padding = ", 1))
    identity = json.loads((run / "identity.json").read_text())
    identity["config"].pop("planning.bin_padding")
    (run / "identity.json").write_text(json.dumps(identity))
    _cli(["run", "--resume", str(run), "--rounds", "2"])
    row = json.loads((run / RESUMES).read_text().splitlines()[-1])
    assert row["config_keys_added"] == ["planning.bin_padding"], row


@pytest.mark.slow
def test_rounds_a_killed_parent_left_in_the_spool_are_taken_in_not_run_again(tmp_path: Path) -> None:
    """A --workers run whose round 0 was slow: rounds 1 and 2 finished in their workers, then the
    parent was killed. They were held in its memory and lost (review 33d, F5: the resume ran all
    three again); they wait in the folder's spool, and the resume runs round 0 only."""
    from cell.config import load_config
    from cell.experiment.compare import compare_folders
    from cell.experiment.parallel import _OrderedWriter, round_task
    from cell.experiment.runfolder import RunFolder

    args = [*BASE, "--rounds", "3", "--scorer", "antipodal", "--workers", "1", "--executor", "local"]
    _cli([*args, "--out", str(tmp_path / "full")])
    cfg = load_config(tmp_path / "full" / "config.toml")
    cut = tmp_path / "cut"
    with RunFolder(cut, cfg) as folder:  # the parent, as run_parallel opens it
        w = _OrderedWriter(folder, "antipodal", None)
        for r in (2, 1):  # real rounds, run as a worker runs them; round 0 never lands
            w.add(r, round_task(cfg.model_dump_json(), r, rerun=False))
    out = _cli(["run", "--resume", str(cut), "--workers", "2"])
    assert "0 of 3 rounds done, 2 more finished in pending/" in out and "running 1" in out, out
    assert compare_folders(tmp_path / "full", cut, echo=False) == []
    assert not (cut / "pending").exists()
    assert json.loads((cut / RESUMES).read_text().splitlines()[-1])["rounds_to_run"] == [0]
