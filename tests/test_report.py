"""`cell report`: tables recomputed from run folders, side by side and per object."""

from __future__ import annotations

import sys

import pytest

from cell.cli import app
from cell.cli.exits import run_cli
from cell.config import CellConfig
from cell.experiment.report import find_runs, report
from cell.experiment.runfolder import RunFolder
from cell.types import AttemptRecord


def _run(folder, outcomes: list[tuple[str, bool]], placed: int, removed: int) -> None:
    with RunFolder(folder, CellConfig()) as rf:
        for i, (obj, ok) in enumerate(outcomes):
            rec = AttemptRecord(round_index=0, attempt_index=i + 1, scene_seed=0, ground_truth_success=ok)
            rec.verify_success = ok
            rec.extra.update(object=obj)
            rec.timings["decision_wall_s"] = 1.0 + i
            rf.append_attempt(rec)
        rf.append_round({"round_index": 0, "scene_seed": 0, "objects_placed": placed, "objects_removed": removed})


def _wilson(k: int, n: int) -> str:
    """The 95% Wilson interval as the report prints it, from scipy's implementation."""
    from scipy.stats import binomtest

    ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    return f"{100 * ci.low:.1f}-{100 * ci.high:.1f}%"


def test_report_says_which_runs_the_intervals_do_not_separate(tmp_path):
    _run(tmp_path / "cmp" / "a", [("x", True)] * 9 + [("x", False)], 10, 9)
    _run(tmp_path / "cmp" / "b", [("x", True)] * 8 + [("x", False)] * 2, 10, 8)
    _run(tmp_path / "cmp" / "c", [("x", False)] * 10, 10, 0)
    _run(tmp_path / "other" / "d", [("x", True)] * 9 + [("x", False)], 10, 9)
    text = report([tmp_path / "cmp", tmp_path / "other"])
    gsr = next(ln for ln in text.splitlines() if ln.startswith("GSR closer"))
    assert "a / b (90.0 vs 80.0%)" in gsr  # 10 points apart, intervals about +-20 wide
    assert "c" not in gsr.split(":", 1)[1].replace("(", " ").split() and " d " not in gsr  # apart; other comparison


def test_report_compares_runs_and_objects(tmp_path, monkeypatch, capsys):
    _run(tmp_path / "cmp" / "antipodal", [("mug", True), ("can", False), ("can", True)], 2, 2)
    _run(tmp_path / "cmp" / "random", [("mug", False), ("mug", False)], 2, 0)
    _run(tmp_path / "solo", [("can", True)], 1, 1)
    assert list(find_runs([tmp_path / "cmp", tmp_path / "solo"])) == ["antipodal", "random", "solo"]
    text = report([tmp_path / "cmp", tmp_path / "solo"], per_object=True, markdown=True)
    gsr, dr = _wilson(2, 3), _wilson(2, 2)
    row = f"| antipodal | 1 | 0 | 3 | 66.7% | {gsr} | 100.0% | {dr} | 66.7% | ground truth | 2.00 |"
    assert row in text
    row = f"| random | 1 | 0 | 2 | 0.0% | {_wilson(0, 2)} | 0.0% | {_wilson(0, 2)} | 0.0% | ground truth | 1.50 |"
    assert row in text
    assert "not separated" not in text  # 67% against 0%: apart, even with intervals this wide
    assert "| can | 50.0% (1/2) | - | 100.0% (1/1) |" in text
    assert "| mug | 100.0% (1/1) | 0.0% (0/2) | - |" in text
    assert "| mean over objects | 75.0% | 0.0% | 100.0% |" in text

    monkeypatch.setattr(sys, "argv", ["cell", "report", str(tmp_path / "empty")])
    assert run_cli(app) == 2 and "is not a folder" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert run_cli(app) == 2 and "holds no run" in capsys.readouterr().err


def test_report_plain_text_lines_up():
    from cell.experiment.report import _table

    lines = _table(["run", "GSR"], [["a", "1.0%"], ["longer", "10.0%"]], markdown=False).splitlines()
    assert len({len(x) for x in lines}) == 1 and lines[2].startswith("a ") and lines[3].endswith("10.0%")
    with pytest.raises(ValueError):
        _table(["a"], [["x", "y"]], markdown=False)


def test_sets_are_the_objects_every_scorer_grasped_easiest_first(tmp_path):
    from cell.errors import UserError
    from cell.experiment.object_selection import rank_objects, select_sets

    # a: 2/2 and 1/1; b: 1/2 and 1/1; c: 1/1 and 1/2; d: never grasped by "y"; e: never tried by "y"
    _run(
        tmp_path / "x",
        [("a", True), ("a", True), ("b", True), ("b", False), ("c", True), ("d", True), ("e", True)],
        5,
        5,
    )
    _run(tmp_path / "y", [("a", True), ("b", True), ("c", True), ("c", False), ("d", False)], 4, 3)
    runs = find_runs([tmp_path / "x", tmp_path / "y"])
    from cell.experiment.metrics import summarize_run

    summaries = {k: summarize_run(v) for k, v in runs.items()}
    ranked = rank_objects(summaries)
    assert [(o.name, o.eligible) for o in ranked] == [("a", True), ("b", True), ("c", True), ("e", False), ("d", False)]
    # b and c tie on the mean (75%) and the lowest rate (50%): by name; not eligible last
    assert select_sets(summaries, 1) == (["a"], ["c"])  # the easiest and the hardest eligible
    with pytest.raises(UserError, match="only 3 were"):
        select_sets(summaries, 2)
    text = report([tmp_path / "x", tmp_path / "y"], sets=1)
    assert "set 1: a" in text and "set 2: c" in text and "(not all > 0)" in text


def test_round_endings_are_counted_by_rule_and_fault_type():
    from cell.experiment.report import end_kind, ends_table

    assert end_kind("DONE", "area_clear: 0 object points above the table (< 50)") == "area_clear"
    assert (
        end_kind("FAULT", "fault: TrackingError: in stage approach: tracking error 0.05 rad") == "fault: TrackingError"
    )
    assert end_kind("FAULT", "object_lost: jaws at 1.5 mm on the way to the bin") == "object_lost"
    assert end_kind("SKIPPED", "scene not built: too many objects") == "skipped"
    rounds = [
        {"end_state": "DONE", "end_reason": "area_clear: x"},
        {"end_state": "FAULT", "end_reason": "fault: SafetyStopError: protective stop"},
        {"end_state": "DONE", "end_reason": "area_clear: y"},
    ]
    text = ends_table({"a": {"per_round": rounds}, "b": {"per_round": rounds[:1]}}, markdown=True)
    assert "| area_clear | 2 | 1 |" in text and "| fault: SafetyStopError | 1 | 0 |" in text
    assert text.index("area_clear") < text.index("fault:")  # termination rules first, then faults
    # an 'area clear' the simulator's truth contradicts (a 12 mm cube under the points threshold)
    # is counted apart; on hardware (no count) it stays area_clear
    rounds = [{"end_state": "DONE", "end_reason": "area_clear: 33 object points", "objects_left": 1}]
    rounds += [{"end_state": "DONE", "end_reason": "area_clear: 0", "objects_left": n} for n in (0, None)]
    text = ends_table({"a": {"per_round": rounds}}, markdown=True)
    assert "| area_clear, objects left (truth) | 1 |" in text and "| area_clear | 2 |" in text, text


def test_three_runs_of_one_name_are_three_rows_and_a_folder_given_twice_is_refused(tmp_path):
    """A third folder of one name took the second's label and its row: three folders, two rows."""
    from cell.errors import UserError
    from cell.experiment.report import find_runs

    for lab in ("lab1", "lab2", "lab3"):
        _run(tmp_path / lab / "pile", [("x", True)], 1, 1)
    runs = find_runs([tmp_path / lab / "pile" for lab in ("lab1", "lab2", "lab3")])
    assert len(runs) == 3 and sorted(runs.values()) == [tmp_path / lab / "pile" for lab in ("lab1", "lab2", "lab3")]
    assert "pile" in runs and "lab2/pile" in runs and "lab3/pile" in runs
    with pytest.raises(UserError, match="is given twice"):
        find_runs([tmp_path / "lab1" / "pile", tmp_path / "lab1" / "pile"])
