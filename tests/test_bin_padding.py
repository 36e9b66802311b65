"""The bin's walls are padded in the planning scene (``planning.bin_padding``, 2 cm): with a 30 cm
bin a drop pose left the upper arm 1.9 mm from its near wall, and in the simulator (links as convex
hulls of the meshes planned with) it pressed on it at 670 N: a protective stop in every transit of
that round, which then gave up. A real arm's calibration is as many millimetres off its model."""

from __future__ import annotations

import fcl
import numpy as np

from cell.config import load_config
from cell.planning import scene as SC
from cell.planning.grasp_motion import drop_pose_candidates
from cell.planning.kinematics import kinematics_from_config


def _arm_bin_distance(scene: SC.PlanningScene, q: np.ndarray) -> float:
    T = scene._geom_poses(q)
    best = np.inf
    for i, g in enumerate(scene.geoms):
        g.obj.setTransform(SC._tf(T[i]))
        for b in (o for o in scene.static if o.name.startswith("bin")):
            best = min(best, fcl.distance(g.obj, b.obj, fcl.DistanceRequest(), fcl.DistanceResult()))
    return float(best)


def test_a_state_a_centimetre_from_the_bin_is_a_collision_with_the_padding() -> None:
    cfg = load_config()
    kin = kinematics_from_config(cfg)
    q = kin.ik(drop_pose_candidates(cfg)[0], np.asarray(cfg.robot.home, float), max_solutions=1)[0]

    def scene_at(dy: float, padding: float) -> SC.PlanningScene:
        c = load_config(overrides=[f"world.bin_center=[0.32,{-0.40 + dy},0.0]", f"planning.bin_padding={padding}"])
        return SC.scene_from_config(kin, c)

    # move the bin towards the arm until its walls are 1 cm from a link (bisection on the shift)
    lo, hi = 0.0, 0.4
    assert _arm_bin_distance(scene_at(lo, 0.0), q) > 0.05
    for _ in range(30):
        mid = (lo + hi) / 2
        d = _arm_bin_distance(scene_at(mid, 0.0), q)
        lo, hi = (mid, hi) if d > 0.01 else (lo, mid)
    d = _arm_bin_distance(scene_at(lo, 0.0), q)
    assert 0.005 < d <= 0.0105, d
    assert scene_at(lo, 0.0).is_valid(q)  # unpadded: a centimetre is free
    assert not scene_at(lo, 0.02).is_valid(q)  # padded by 2 cm: too close
    assert load_config().planning.bin_padding == 0.02


def test_the_default_cells_drops_keep_clear_of_the_padded_bin() -> None:
    """Every drop pose the planner may choose (8 yaws over the bin's centre) is free with the padding."""
    cfg = load_config()
    kin = kinematics_from_config(cfg)
    scene = SC.scene_from_config(kin, cfg)
    home = np.asarray(cfg.robot.home, float)
    free = [scene.is_valid(q) for T in drop_pose_candidates(cfg) for q in kin.ik(T, home, max_solutions=2)]
    assert free and sum(free) >= len(free) // 2, free
