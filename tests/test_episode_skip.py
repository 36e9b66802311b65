"""A round whose scene cannot be built is recorded as skipped (with the reason), the run goes on,
and the skipped round adds nothing to GSR or DR."""

from __future__ import annotations

import csv

import pytest
from test_fsm import BlankCamera, StillArm, StillGripper
from test_rerun import _behaviours

from cell.config import CellConfig
from cell.experiment.episode import SKIPPED, GroundTruth, RoundSkipped, run_rounds, same_parts
from cell.experiment.metrics import summarize_run
from cell.experiment.runfolder import RunFolder, read_jsonl
from cell.supervisor.states import Outcome
from robots.clocks import ManualClock
from robots.hal import CellHardware


class FirstSceneFails:
    """Seed 5's objects do not fit; seed 6 gets three."""

    oracle: GroundTruth | None = None

    def reset(self, seed: int) -> int:
        if seed == 5:
            raise RoundSkipped("packed: placed at most 4 of 5 objects")
        return 3


def test_unbuildable_scene_skips_the_round_not_the_run(tmp_path) -> None:
    cfg = CellConfig()
    hw = CellHardware(StillArm(), StillGripper(), BlankCamera(), ManualClock())
    folder = RunFolder(tmp_path, cfg)
    rows_seen: list[dict] = []
    summary = run_rounds(
        cfg,
        same_parts(hw, None, FirstSceneFails()),
        folder=folder,
        behaviours=_behaviours([Outcome.HOLDING, Outcome.MISSED, Outcome.HOLDING]),
        rounds=2,
        seed=5,
        on_round=rows_seen.append,
    )
    folder.close()
    with open(tmp_path / "rounds.csv") as f:
        rounds = list(csv.DictReader(f))
    assert [r["scene_seed"] for r in rounds] == ["5", "6"]
    assert rounds[0]["end_state"] == SKIPPED and "placed at most 4 of 5" in rounds[0]["end_reason"]
    assert rounds[0]["objects_placed"] == "0" and rounds[0]["attempts"] == "0"
    assert rounds[1]["end_state"] != SKIPPED and rounds[1]["objects_placed"] == "3"
    assert [r["end_state"] for r in rows_seen][0] == SKIPPED and len(rows_seen) == 2
    attempts, _ = read_jsonl(tmp_path / "attempts.jsonl")
    assert len(attempts) == 3 and {a["round_index"] for a in attempts} == {1}
    # the skipped round counts apart and leaves GSR and DR to the round that ran
    assert summary["rounds"] == 2 and summary["rounds_skipped"] == 1
    assert summary["gsr"] == pytest.approx(2 / 3) and summary["objects_placed"] == 3
    assert summary["dr_mean_over_rounds"] == pytest.approx(summary["per_round"][1]["dr"])
    assert summarize_run(tmp_path)["rounds_skipped"] == 1


def test_sim_scene_turns_a_capacity_error_into_a_skipped_round() -> None:
    from cell.experiment.sim.scene import SimScene
    from robots.sim.backend import make_backend

    cfg = CellConfig.model_validate(
        {
            "scene": {
                "protocol": "packed",
                "object_set": "primitives",
                "object_names": ["cube_50"],
                "objects": 5,
            },
            "world": {"work_area_size": 0.08},
        }
    )
    cell = make_backend(cfg)
    try:
        scene = SimScene(cell, cfg)
        with pytest.raises(RoundSkipped, match="packed: placed at most 0 of 5 objects"):
            scene.reset(0)
        assert not cell.world.objects  # nothing half-built left behind
    finally:
        cell.world.close()


def test_single_protocol_takes_the_listed_objects_in_turn_on_fresh_scenes() -> None:
    """A simulated run builds a fresh cell and scene per round: round r still gets name r mod n
    (every in-process round got the first name before)."""
    from cell.experiment.sim.scene import SimScene
    from robots.sim.backend import make_backend

    names = ["cube_40", "sphere_50", "cylinder_60x80"]
    cfg = CellConfig.model_validate(
        {"scene": {"protocol": "single", "object_set": "primitives", "object_names": names}}
    )
    got = []
    for r in (0, 1, 2, 4):
        cell = make_backend(cfg)
        try:
            SimScene(cell, cfg, round_index=r).reset(100 + r)
            got.append([o.name for o in cell.world.objects])
        finally:
            cell.world.close()
    assert got == [["cube_40"], ["sphere_50"], ["cylinder_60x80"], ["sphere_50"]]


def test_an_object_that_settles_outside_the_work_area_is_named_not_silently_set_aside(tmp_path, caplog) -> None:
    """A mesh whose origin lies 25 cm from its geometry (a CAD export) lands outside the work area:
    it was taken away without a word, and a round left empty said no object stayed on the table
    while it lay on it."""
    import logging

    from cell.experiment.sim.scene import SimScene
    from robots.sim.backend import make_backend

    (tmp_path / "far_origin.urdf").write_text(
        "<robot name='far_origin'><link name='a'><inertial><mass value='0.1'/>"
        "<inertia ixx='1e-4' iyy='1e-4' izz='1e-4' ixy='0' ixz='0' iyz='0'/></inertial>"
        "<visual><origin xyz='0.25 0.25 0'/><geometry><box size='0.05 0.05 0.05'/></geometry></visual>"
        "<collision><origin xyz='0.25 0.25 0'/><geometry><box size='0.05 0.05 0.05'/></geometry></collision>"
        "</link></robot>"
    )
    cfg = CellConfig.model_validate(
        {"scene": {"protocol": "single", "object_set": "ycb", "objects_dir": str(tmp_path), "objects": 1}}
    )
    cell = make_backend(cfg)
    try:
        with (
            caplog.at_level(logging.WARNING),
            pytest.raises(RoundSkipped, match="far_origin came to rest on the table outside the work area"),
        ):
            SimScene(cell, cfg).reset(1)  # this seed's pose puts the box on the table beside the area
        assert "far_origin" in caplog.text
    finally:
        cell.world.close()
