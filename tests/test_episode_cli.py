"""`cell run` refuses bad requests with one clear line, before building anything."""

from __future__ import annotations

from typer.testing import CliRunner

from cell.cli import app


def _err(args: list[str]) -> str:
    res = CliRunner().invoke(app, ["run", *args])
    assert res.exit_code != 0
    return str(res.exception or res.output)


def test_unknown_scorer(tmp_path):
    assert "unknown scorer 'best'" in _err(["--scorer", "antipodal,best", "--out", str(tmp_path / "r")])
    assert not (tmp_path / "r").exists()


def test_unknown_hand_is_refused_clearly(tmp_path):
    assert "--hand 'wrist'" in _err(["--hand", "wrist", "--scorer", "random", "--out", str(tmp_path / "r")])


def test_missing_objects_dir(tmp_path):
    msg = _err(["--objects-dir", str(tmp_path / "nope"), "--scorer", "random", "--out", str(tmp_path / "r")])
    assert "is not a folder" in msg


def test_existing_run_is_not_overwritten(tmp_path):
    (tmp_path / "attempts.jsonl").write_text("")
    assert "already holds a run" in _err(["--scorer", "random", "--out", str(tmp_path)])


def test_scorer_variants_pick_the_class_count(tmp_path):
    from cell.experiment.run import scorer_variant

    assert scorer_variant("pointnetgpd-3", 2) == ("pointnetgpd", 3)
    assert scorer_variant("pointnetgpd-2", None) == ("pointnetgpd", 2)
    assert scorer_variant("antipodal", 3) == ("antipodal", 3)
    msg = _err(["--scorer", "pointnetgpd-2,pointnetgpd-4", "--out", str(tmp_path / "r")])
    assert "unknown scorer 'pointnetgpd-4'" in msg and not (tmp_path / "r").exists()
