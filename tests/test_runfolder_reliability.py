"""Run folders stay inside themselves, repair what they tolerate and refuse what they cannot read,
with the file and row named (issue #19, findings 2, 3, 5 and the run-folder inputs)."""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cell.config import CellConfig
from cell.experiment import resume as R
from cell.experiment.metrics import summarize_run
from cell.experiment.parallel import _relabel
from cell.experiment.report import report
from cell.experiment.runfolder import ATTEMPTS, ROUNDS, TRANSITIONS, RunFolder, RunFolderError, load_run
from cell.types import AttemptRecord


def _folder(path: Path, rounds_done: int = 1, attempts_per_round: int = 2, cut: bool = True) -> Path:
    """A run folder of 2 rounds: ``rounds_done`` finished, round ``rounds_done`` cut mid-way."""
    cfg = CellConfig.model_validate({"supervisor": {"rounds": 2}})
    with RunFolder(path, cfg) as rf:
        for r in range(rounds_done + (1 if cut else 0)):
            for a in range(1, attempts_per_round + 1):
                rec = AttemptRecord(round_index=r, attempt_index=a, scene_seed=r, ground_truth_success=a == 1)
                rec.verify_success = a == 1
                rec.transitions = [{"round_index": r, "source": "PERCEIVE", "target": "SAMPLE"}]
                rf.append_attempt(rec)
                rf.append_transition({"round_index": r, "attempt_index": a, "source": "PERCEIVE"})
            if r < rounds_done:
                rf.append_round({"round_index": r, "scene_seed": r, "objects_placed": 2, "objects_removed": 1})
                rf.write_summary(summarize_run(path))  # as a run does after each round
    return path


# --- finding 2: a resume deletes only what is inside the run folder ------------------------------
@pytest.mark.parametrize("target", ["../victim.txt", "ABSOLUTE", "executions/../../victim.txt"])
def test_resume_never_deletes_outside_the_run_folder(tmp_path: Path, target: str) -> None:
    run = _folder(tmp_path / "run")
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    name = str(victim) if target == "ABSOLUTE" else target
    rows = [json.loads(x) for x in (run / ATTEMPTS).read_text().splitlines()]
    rows[-1]["extra"]["execution_file"] = name  # a row of the unfinished round
    (run / ATTEMPTS).write_text("".join(json.dumps(r) + "\n" for r in rows))
    with pytest.raises(RunFolderError, match="outside the run folder"):
        R.prepare(run)
    assert victim.read_text() == "keep me"


def test_resume_deletes_the_unfinished_rounds_own_execution_files(tmp_path: Path) -> None:
    run = _folder(tmp_path / "run")
    (run / "executions").mkdir()
    own = run / "executions" / "r001_a002.npz"
    own.write_bytes(b"x")
    rows = [json.loads(x) for x in (run / ATTEMPTS).read_text().splitlines()]
    rows[-1]["extra"]["execution_file"] = "executions/r001_a002.npz"
    (run / ATTEMPTS).write_text("".join(json.dumps(r) + "\n" for r in rows))
    R.prepare(run)
    assert not own.exists()


# --- finding 3: torn last rows are repaired before anything is appended ------------------------
def test_a_torn_rounds_csv_is_repaired_before_the_next_row(tmp_path: Path) -> None:
    run = _folder(tmp_path / "run")
    with open(run / ROUNDS, "a") as f:
        f.write("1,1,antip")  # the run was killed while writing round 1's row
    with open(run / TRANSITIONS, "ab") as f:
        f.write(b'{"round_index": 1, "sou')
    plan = R.prepare(run)
    assert plan.done == frozenset({0})
    with RunFolder(run, resume=True) as rf:
        rf.append_round({"round_index": 1, "scene_seed": 1, "objects_placed": 2, "objects_removed": 2})
        rf.append_transition({"round_index": 1, "source": "PERCEIVE"})
    _, rounds, warnings = load_run(run)
    assert [r["round_index"] for r in rounds] == [0, 1] and rounds[1]["objects_removed"] == 2
    assert json.loads((run / TRANSITIONS).read_text().splitlines()[-1]) == {"round_index": 1, "source": "PERCEIVE"}
    assert summarize_run(run)["rounds"] == 2 and not warnings


@pytest.mark.parametrize("name", [ATTEMPTS, TRANSITIONS])
def test_opening_a_folder_to_append_repairs_a_torn_jsonl(tmp_path: Path, name: str) -> None:
    run = _folder(tmp_path / "run", cut=False)
    with open(run / name, "ab") as f:
        f.write(b'{"round_index": 0, "attem')
    with RunFolder(run, resume=True):
        pass
    for line in (run / name).read_text().splitlines():
        json.loads(line)


# --- finding 5: nested round indices follow the row ---------------------------------------------
def test_relabelled_rows_relabel_their_nested_transitions() -> None:
    row = {"round_index": 0, "attempt_index": 1, "transitions": [{"round_index": 0, "source": "PERCEIVE"}] * 3}
    out = _relabel(row, 7)
    assert out["round_index"] == 7 and {t["round_index"] for t in out["transitions"]} == {7}
    assert row["transitions"][0]["round_index"] == 0  # the input is not changed


# --- malformed rows are named errors, never tracebacks or silent metrics -------------------------
BAD_ATTEMPT_LINES = {
    "a list": "[1, 2, 3]",
    "a number": "42",
    "no round_index": '{"attempt_index": 1}',
    "round_index not an integer": '{"round_index": "x", "attempt_index": 1}',
    "extra a string": '{"round_index": 0, "attempt_index": 3, "extra": "oops"}',
    "a failure class not in the taxonomy": '{"round_index": 0, "attempt_index": 4, "extra": {"failure": {"class": 1}}}',
    "a failure not an object": '{"round_index": 0, "attempt_index": 5, "extra": {"failure": "slipped"}}',
}


@pytest.mark.parametrize("what", BAD_ATTEMPT_LINES)
def test_malformed_attempt_rows_are_named(tmp_path: Path, what: str) -> None:
    run = _folder(tmp_path / "run", cut=False)
    (run / "summary.json").unlink()  # a hand-made folder: only the rows themselves to check
    lines = (run / ATTEMPTS).read_text().splitlines()
    lines.insert(1, BAD_ATTEMPT_LINES[what])
    (run / ATTEMPTS).write_text("\n".join(lines) + "\n")
    for reader in (summarize_run, R.prepare, lambda p: report([p])):
        with pytest.raises(RunFolderError, match=r"attempts\.jsonl.*(line|row) 2"):
            reader(run)


def test_non_utf8_rows_are_named(tmp_path: Path) -> None:
    run = _folder(tmp_path / "run", cut=False)
    with open(run / ATTEMPTS, "ab") as f:
        f.write(b'{"round_index": 0, "x": "\xff\xfe"}\n')
    with pytest.raises(RunFolderError, match=r"attempts\.jsonl.*UTF-8"):
        summarize_run(run)


@pytest.mark.parametrize(
    "text,match",
    [
        ("", "no header"),
        ("0,0,antipodal\n", "header"),
        ("round_index,objects_placed\nzero,2\n", r"row 2.*round_index"),
        ("round_index,objects_placed\n0,many\n", r"row 2.*objects_placed"),
    ],
)
def test_malformed_rounds_csv_is_named(tmp_path: Path, text: str, match: str) -> None:
    run = _folder(tmp_path / "run", cut=False)
    (run / "summary.json").unlink()  # a hand-made folder: only the rows themselves to check
    (run / ROUNDS).write_text(text)
    with pytest.raises(RunFolderError, match=match):
        summarize_run(run)


def test_duplicate_rows_are_refused_not_counted_twice(tmp_path: Path) -> None:
    run = _folder(tmp_path / "run", cut=False)
    with open(run / ROUNDS, newline="") as f:
        last = list(csv.reader(f))[-1]
    with open(run / ROUNDS, "a", newline="") as f:
        csv.writer(f).writerow(last)
    with pytest.raises(RunFolderError, match=r"rounds\.csv.*round 0.*twice"):
        summarize_run(run)
    run2 = _folder(tmp_path / "run2", cut=False)
    first = (run2 / ATTEMPTS).read_text().splitlines()[0]
    with open(run2 / ATTEMPTS, "a") as f:
        f.write(first + "\n")
    with pytest.raises(RunFolderError, match=r"attempts\.jsonl.*round 0, attempt 1.*twice"):
        summarize_run(run2)


@pytest.mark.parametrize(
    "name,old,new", [(ROUNDS, b",2,1,", b",2,2,"), (ATTEMPTS, b'"round_index": 0', b'"round_index": 1')]
)
def test_a_changed_counted_row_is_refused(tmp_path: Path, name: str, old: bytes, new: bytes) -> None:
    """A corrupted digit is still a number: only the summary's digest of the counted rows sees it."""
    run = _folder(tmp_path / "run", cut=False)
    data = (run / name).read_bytes()
    assert old in data
    (run / name).write_bytes(data.replace(old, new, 1))
    with pytest.raises(RunFolderError, match="not those summary.json counted"):
        summarize_run(run)


def test_a_counted_file_that_is_gone_is_named(tmp_path: Path) -> None:
    """Before: a deleted rounds.csv read as 'its first N bytes are not those summary.json counted'."""
    run = _folder(tmp_path / "run", cut=False)
    (run / "rounds.csv").unlink()
    with pytest.raises(RunFolderError, match=r"rounds.csv is missing: summary.json counted \d+ bytes"):
        summarize_run(run)


def test_a_folder_without_attempts_is_reported_with_a_warning(tmp_path: Path) -> None:
    run = tmp_path / "empty"
    with RunFolder(run, CellConfig()):
        pass
    assert "no attempt rows" in report([run])


# --- one writer per folder ----------------------------------------------------------------------
def test_a_second_writer_is_refused_while_the_first_holds_the_folder(tmp_path: Path) -> None:
    run = _folder(tmp_path / "run")
    with RunFolder(run, resume=True):
        with pytest.raises(RunFolderError, match=f"being written by another process.*pid {os.getpid()}"):
            RunFolder(run, resume=True)
        with pytest.raises(RunFolderError, match="being written"):
            R.prepare(run)
    with RunFolder(run, resume=True):  # released on close
        pass


# --- random truncation and corruption: a named error or a repaired file, never a traceback ------
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    which=st.sampled_from([ATTEMPTS, TRANSITIONS, ROUNDS]),
    cut=st.floats(0.0, 1.0),
    whole_lines=st.booleans(),  # cut after a newline: no torn line gives the loss away
    flip=st.one_of(st.none(), st.tuples(st.floats(0.0, 1.0), st.binary(min_size=1, max_size=4))),
)
def test_readers_survive_any_truncation_or_corruption(  # type: ignore[no-untyped-def]
    tmp_path: Path, which: str, cut: float, whole_lines: bool, flip
) -> None:
    run = tmp_path / f"run-{abs(hash((which, cut, whole_lines, flip)))}"
    _folder(run, rounds_done=2, cut=False)
    full = summarize_run(run)
    data = (run / which).read_bytes()
    data = data[: int(len(data) * cut)]
    if whole_lines:
        data = data[: data.rfind(b"\n") + 1]
    if flip is not None and data:
        at = int(len(data) * flip[0]) % len(data)
        data = data[:at] + flip[1] + data[at + len(flip[1]) :]
    (run / which).write_bytes(data)
    try:
        got = summarize_run(run)
    except RunFolderError:
        return  # a named error
    # read: then the metrics are those of the rows that are there, never more
    assert got["attempts"] <= full["attempts"] and got["rounds"] <= full["rounds"]
    assert got["objects_removed"] <= full["objects_removed"]
    # and never silently other: metrics that differ from the uncut folder's come with a warning
    keys = ("attempts", "successes", "rounds", "objects_placed", "objects_removed", "gsr", "dr")
    if any(got[k] != full[k] for k in keys):
        assert got.get("warnings"), {k: (full[k], got[k]) for k in keys}


# --- review: a round's end_reason may hold line breaks (an exception's message) ----------------
def _append_broken_round(run: Path, r: int) -> bytes:
    """Round ``r``'s row, its end_reason over two lines, appended by the real writer; its bytes."""
    before = (run / ROUNDS).read_bytes()
    with RunFolder(run, resume=True) as rf:
        rf.append_round({"round_index": r, "scene_seed": r, "end_state": "FAULT", "end_reason": "fault: a\nb\r\nc"})
    return (run / ROUNDS).read_bytes()[len(before) :]


def test_a_round_row_is_one_line_whatever_its_end_reason(tmp_path: Path) -> None:
    """Before: the row spanned lines, and a kill mid-row left a folder no reader could read."""
    run = _folder(tmp_path / "run", cut=False)
    row = _append_broken_round(run, 1)
    assert row.count(b"\n") == 1 and row.endswith(b"\n")
    with RunFolder(run, resume=True) as rf:  # a spooled round's line (--workers) is the same one
        assert rf.round_line({"round_index": 1, "scene_seed": 1, "end_reason": "x\ny"}).count("\n") == 1
    _, rounds, warnings = load_run(run)
    assert rounds[1]["end_reason"] == "fault: a b c" and not warnings


def test_a_round_row_torn_anywhere_is_skipped_and_the_run_resumes(tmp_path: Path) -> None:
    run = _folder(tmp_path / "run", cut=False)
    counted = (run / ROUNDS).read_bytes()
    row = _append_broken_round(run, 1)
    for cut in range(1, len(row)):  # killed while writing the row: any prefix of it
        (run / ROUNDS).write_bytes(counted + row[:cut])
        _, rounds, warnings = load_run(run)
        assert [r["round_index"] for r in rounds] == [0] and "incomplete" in warnings[-1], cut
        assert R.prepare(run).done == frozenset({0}), cut
    with RunFolder(run, resume=True) as rf:  # the torn row is cut before the next one
        rf.append_round({"round_index": 1, "scene_seed": 1, "objects_placed": 2, "objects_removed": 2})
    assert [r["round_index"] for r in load_run(run)[1]] == [0, 1]


def test_an_older_versions_row_over_two_lines_torn_in_its_quote_is_skipped(tmp_path: Path) -> None:
    """A folder written before rows were kept on one line: the torn part ends in a newline
    inside the quoted end_reason, which a line-by-line reader took for a whole (broken) row."""
    run = _folder(tmp_path / "run", cut=False)
    with open(run / ROUNDS, "a", newline="") as f:
        f.write('1,1,antipodal,0,0,0,0,0,0,FAULT,"fault: a\n')
    _, rounds, warnings = load_run(run)
    assert [r["round_index"] for r in rounds] == [0] and "incomplete" in warnings[-1]
    assert R.prepare(run).done == frozenset({0})
    with RunFolder(run, resume=True) as rf:
        rf.append_round({"round_index": 1, "scene_seed": 1, "objects_placed": 2, "objects_removed": 2})
    _, rounds, warnings = load_run(run)
    assert [r["round_index"] for r in rounds] == [0, 1] and not warnings


# --- review: summary.json counts only bytes that are on disk ------------------------------------
def test_the_row_files_are_fsynced_before_summary_json_counts_them(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Before: transitions.jsonl was only flushed, so after a power loss summary.json (fsynced)
    could count bytes that were never on disk, and every reader refused the folder."""
    run = _folder(tmp_path / "run", cut=False)
    events: list[str] = []
    real_fsync, real_replace = os.fsync, os.replace

    def fsync(fd: int) -> None:
        events.append("fsync " + Path(os.readlink(f"/proc/self/fd/{fd}")).name)
        real_fsync(fd)

    def replace(src: object, dst: object) -> None:
        events.append("replace " + Path(str(dst)).name)
        real_replace(src, dst)  # type: ignore[arg-type]

    with RunFolder(run, resume=True) as rf:
        rf.append_transition({"round_index": 1, "source": "PERCEIVE"})
        monkeypatch.setattr(os, "fsync", fsync)
        monkeypatch.setattr(os, "replace", replace)
        rf.write_summary(summarize_run(run))
    written = events.index("replace summary.json")
    for name in (ATTEMPTS, TRANSITIONS, ROUNDS):
        assert f"fsync {name}" in events[:written], events
