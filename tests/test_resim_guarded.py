"""``cell replay --resim`` of attempts whose guarded approach stopped at a contact (real PyBullet):
the re-simulation guards the approach as the run did, then closes there and lifts (the lift was
re-planned from where the arm stopped) or backs off along the approach, as the record says. Run
unguarded, the full approach presses on: into the table (a protective stop), or the recorded
stage after it starts away from the arm (refused)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cell.config import CellConfig, config_to_toml
from cell.execution.approach import back_off
from cell.execution.verify import verify_hold
from cell.experiment.sim.oracle import SimGroundTruth
from cell.experiment.sim.resim import resimulate
from cell.planning.kinematics import Kinematics
from robots.sim.backend import make_backend
from robots.sim.objects import find_object, list_objects
from robots.sim.scripted import joint_move, top_down_pose
from robots.types import ContactGuard

CUBE_XY = (0.5, -0.05)


def _record(folder: Path, cfg: CellConfig, scene: dict, seq: list[str], trajs: dict, label: bool, outcome: str) -> None:
    """A run folder holding one attempt as a run writes it (config, row, executed stages)."""
    (folder / "executions").mkdir(parents=True)
    (folder / "config.toml").write_text(config_to_toml(cfg))
    arrays = {"sequence": np.array(seq)}
    for name, t in trajs.items():
        arrays.update({f"{name}.times": t.times, f"{name}.positions": t.positions, f"{name}.velocities": t.velocities})
    np.savez_compressed(folder / "executions" / "r000_a001.npz", **arrays)
    row = {
        "round_index": 0,
        "attempt_index": 1,
        "ground_truth_success": label,
        "verify_outcome": outcome,
        "extra": {"scene_start": scene, "execution_file": "executions/r000_a001.npz"},
    }
    (folder / "attempts.jsonl").write_text(json.dumps(row) + "\n")


def _attempt(tmp_path: Path, *, beside: bool) -> tuple[Path, bool]:
    """Run a guarded top-down approach as GRASP runs it, and record it; True when it stopped at a
    contact. ``beside``: a finger comes down on a cube 60 mm beside a standing cylinder (the
    target, straddled by the jaws): it closes there and lifts from there. Otherwise the approach is
    offset 45 mm along the closing axis over a lone cube: a finger lands on it and it backs off."""
    cfg = CellConfig()
    cell = make_backend(cfg)
    try:
        w, arm = cell.world, cell.arm
        kin = Kinematics(T_world_base=w.T_world_base)
        prims = list_objects("primitives")
        target = find_object(prims, "cylinder_40x100" if beside else "cube_40")
        body = w.add_object(target, (*CUBE_XY, 0.06)).body_id
        bodies = [body]
        if beside:
            bodies.append(w.add_object(find_object(prims, "cube_40"), (CUBE_XY[0], CUBE_XY[1] + 0.06, 0.03)).body_id)
        w.step(240)
        oracle = SimGroundTruth(cell, cfg, probe=False)
        scene = oracle.scene_state()
        oracle.mark()
        arm.allow_contact(bodies)
        cell.gripper.open()
        c = w.object_pose(body)[:3, 3]
        xy, z = (c[0], c[1]) if beside else (c[0], c[1] + 0.045), 0.02
        q_above = kin.ik(top_down_pose([*xy, z + 0.14], yaw=np.pi / 2), arm.joint_positions())[0]
        pre = joint_move(arm.joint_positions(), q_above, arm.specs, min_duration=1.5)
        arm.execute(pre)
        q_down = kin.ik(top_down_pose([*xy, z], yaw=np.pi / 2), q_above)[0]
        approach = joint_move(q_above, q_down, arm.specs, min_duration=2.0)
        p = cfg.planning
        guard = ContactGuard(p.approach_guard_force, (0.0, 0.0, -1.0), p.approach_guard_max_force)
        res = arm.execute_guarded(approach, guard)
        trajs = {"pre_grasp": pre, "approach": approach}
        if res.contact is None:
            return tmp_path, False
        if beside:  # the jaws straddle the target where it stopped: close there, lift from there
            closed = cell.gripper.close()
            q_now = arm.joint_positions()
            T_up = kin.fk(q_now)
            T_up[2, 3] += 0.12
            trajs["lift"] = joint_move(q_now, kin.ik(T_up, q_now)[0], arm.specs, min_duration=1.5)
            arm.execute(trajs["lift"])
            held = verify_hold(cell.gripper, cell.clock, closed, cfg.planning).holding  # VERIFY, as the run
            label = oracle.label_held(None)[0]
            seq, outcome = ["open", "pre_grasp", "approach", "close", "lift"], "holding" if held else "missed"
        else:  # back off (the record names the failed stage again)
            back_off(arm, approach, res.contact, p.back_off_speed_scale)
            seq, label, outcome = ["open", "pre_grasp", "approach", "back_off", "approach"], False, "contact"
        _record(tmp_path / "run", cfg, scene, seq, trajs, bool(label), outcome)
        return tmp_path / "run", True
    finally:
        cell.close()


@pytest.mark.parametrize("beside", [True, False], ids=["closed_early", "backed_off"])
def test_resim_stops_where_the_guarded_approach_stopped(tmp_path: Path, beside: bool) -> None:
    run, stopped = _attempt(tmp_path, beside=beside)
    assert stopped, "the scripted approach must meet a contact"
    res = resimulate(run, 0, 1)
    assert res.stopped is None, res
    assert res.reproduced, res
    if beside:
        assert res.label and res.verify == "holding", res
    else:
        assert not res.label and res.verify == "contact", res
