"""`cell report RUNS --failures`: failure classes per run and per object, from the rows only; a
row whose class is not one of the taxonomy's is refused naming the file and row."""

from __future__ import annotations

import pytest

from cell.cli import app
from cell.config import CellConfig
from cell.experiment.failure_report import failure_counts
from cell.experiment.report import report
from cell.experiment.runfolder import RunFolder, RunFolderError
from cell.types import AttemptRecord


def _run(folder, rows: list[tuple[str, bool, str | None]]) -> None:  # type: ignore[no-untyped-def]
    with RunFolder(folder, CellConfig()) as rf:
        for i, (obj, ok, cls) in enumerate(rows):
            rec = AttemptRecord(round_index=0, attempt_index=i + 1, scene_seed=0, ground_truth_success=ok)
            rec.verify_success = ok
            rec.extra["object"] = obj
            if cls is not None:
                rec.extra["failure"] = {"class": cls, "width_after_close": 0.083}
            rf.append_attempt(rec)
        rf.append_round({"round_index": 0, "scene_seed": 0, "objects_placed": 2, "objects_removed": 1})


def test_failures_per_run_and_per_object(tmp_path, capsys, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    _run(
        tmp_path / "cmp" / "a",
        [("box", False, "wider_than_opening"), ("box", False, "wider_than_opening"), ("can", True, None)],
    )
    # b: a failure without a class (a run before the taxonomy) is counted as unclassified
    _run(
        tmp_path / "cmp" / "b",
        [("box", False, "wider_than_opening"), ("can", False, "slipped_in_lift"), ("can", False, None)],
    )
    total, per_object, n = failure_counts(tmp_path / "cmp" / "a")
    assert (dict(total), {k: dict(v) for k, v in per_object.items()}, n) == (
        {"wider_than_opening": 2},
        {"box": {"wider_than_opening": 2}},
        3,
    )
    text = report([tmp_path / "cmp"], failures=True, markdown=True)
    assert "| wider_than_opening | 2 (67%) | 1 (33%) |" in text
    assert "| slipped_in_lift | 0 | 1 (33%) |" in text
    assert "| (unclassified) | 0 | 1 (33%) |" in text
    assert "| failed attempts / attempts | 2/3 | 3/3 |" in text
    assert "| box | wide 2 | wide 1 |" in text and "| can | - | slipped 1, unclassified 1 |" in text
    assert "failure class" not in report([tmp_path / "cmp"])  # only when asked
    from cell.cli.exits import run_cli

    monkeypatch.setattr("sys.argv", ["cell", "report", str(tmp_path / "cmp"), "--failures"])
    assert run_cli(app) == 0
    assert "wider_than_opening" in capsys.readouterr().out


def test_an_unknown_failure_class_is_refused(tmp_path) -> None:  # type: ignore[no-untyped-def]
    _run(tmp_path / "run", [("box", False, "wider_than_opening"), ("box", False, "bad_luck")])
    (tmp_path / "run" / "summary.json").unlink(missing_ok=True)  # only the rows to check
    with pytest.raises(RunFolderError, match=r"attempts\.jsonl: row 2: 'failure.class' is 'bad_luck'"):
        report([tmp_path / "run"], failures=True)


def test_the_report_tables_count_the_attempts_the_main_table_counts(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """Review: --failures, --footprints and --plots read every attempt row, so the attempts of a
    round cut by a kill (no rounds.csv row: run again on resume) were counted there ("2/3") and
    not in the main table (1 attempt)."""
    from cell.experiment.footprints import footprint_counts
    from cell.experiment.metrics import summarize_run
    from cell.experiment.plots import decision_times
    from robots.sim.objects import find_object, list_objects

    box = find_object(list_objects("primitives"), "box_30x50x80")
    obj = {"name": "box", "urdf": str(box.urdf), "scale": 1.0, "quaternion_xyzw": [0, 0, 0, 1]}
    run = tmp_path / "run"
    with RunFolder(run, CellConfig()) as rf:
        for r, a, ok in [(0, 1, True), (1, 1, False), (1, 2, False)]:  # round 1 was cut
            rec = AttemptRecord(round_index=r, attempt_index=a, scene_seed=r, ground_truth_success=ok)
            rec.verify_success = ok
            rec.extra.update(object="box", scene_start={"gripper_width": 0.085, "objects": [obj]})
            rec.timings["decision_wall_s"] = 0.5
            rf.append_attempt(rec)
            if r == 0:
                rf.append_round({"round_index": 0, "scene_seed": 0, "objects_placed": 1, "objects_removed": 1})
    assert summarize_run(run)["attempts"] == 1
    assert failure_counts(run)[2] == 1
    assert "| failed attempts / attempts | 0/1 |" in report([run], failures=True, markdown=True)
    assert footprint_counts(run) == {"box": {"within": [1, 1], "wider": [0, 0]}}
    assert decision_times(run) == [0.5]
