"""The drop height (``planning.min_drop_height``): the TCP lets go ``drop_clearance`` over the
farthest observed point of the held object, between ``min_drop_height`` and ``drop_height``. Real
planning scene, pinocchio IK, OMPL paths."""

from __future__ import annotations

import numpy as np
import pytest
from test_planning import top_down_grasp

from cell.config import CellConfig
from cell.grasping.hand import ROBOTIQ_2F85
from cell.planning.grasp_motion import GraspPlan, drop_height, object_reach, plan_grasp, target_points
from cell.planning.kinematics import kinematics_from_config
from cell.planning.scene import scene_from_config

H = ROBOTIQ_2F85


def _box(center: tuple[float, float, float], size: tuple[float, float, float], n: int = 4000) -> np.ndarray:
    rng = np.random.default_rng(0)
    p = rng.uniform(-0.5, 0.5, (n, 3)) * np.asarray(size)
    ax = rng.integers(0, 3, n)
    p[np.arange(n), ax] = np.where(rng.uniform(size=n) < 0.5, -0.5, 0.5) * np.asarray(size)[ax]
    return p + np.asarray(center)



def _drop_z(plan: GraspPlan, cfg: CellConfig) -> float:
    kin = kinematics_from_config(cfg)
    q = plan.stage("transit").trajectory.positions[-1]  # type: ignore[union-attr]
    return float(kin.fk(q)[2, 3]) - (cfg.world.bin_center[2] + cfg.world.bin_size[2])


@pytest.mark.parametrize("size", [(0.04, 0.04, 0.05), (0.04, 0.30, 0.05)])
def test_a_small_object_is_let_go_low_and_a_long_one_high(size: tuple[float, float, float]) -> None:
    cfg = CellConfig()
    kin = kinematics_from_config(cfg)
    pts = _box((0.5, 0.0, size[2] / 2), size)
    g = top_down_grasp(0.5, 0.0, size[2] - 0.01, width=H.max_width)
    default = plan_grasp(g, np.asarray(cfg.robot.home), scene_from_config(kin, cfg, pts), cfg)
    assert isinstance(default, GraspPlan), str(default)
    assert _drop_z(default, cfg) == pytest.approx(cfg.planning.drop_height, abs=2e-3)  # the default: 25 cm
    cfg.planning.min_drop_height = 0.05
    scene = scene_from_config(kin, cfg, pts)
    low = plan_grasp(g, np.asarray(cfg.robot.home), scene, cfg)
    assert isinstance(low, GraspPlan), str(low)
    reach = object_reach(scene, target_points(scene, g, H, cfg.planning), low.T_world_tcp)
    assert reach is not None
    want = min(cfg.planning.drop_height, max(0.05, reach + cfg.planning.drop_clearance))
    assert _drop_z(low, cfg) == pytest.approx(want, abs=2e-3)
    if size[1] < 0.1:
        assert want < 0.15  # 4 x 4 x 5 cm: let go about 10 cm over the rim, not 25
    else:
        assert want > 0.19  # 30 cm long, held in the middle: 15 cm of it could swing below the TCP


def test_unknown_or_broken_reach_keeps_the_highest() -> None:
    cfg = CellConfig()
    cfg.planning.min_drop_height = 0.05
    assert drop_height(cfg, None) == cfg.planning.drop_height
    assert drop_height(cfg, float("nan")) == cfg.planning.drop_height  # a NaN must not pass as low
    assert drop_height(cfg, 0.0) == 0.05


def test_the_hardware_check_looks_at_the_lowest_drop_too() -> None:
    """Before a real cell moves, both ends of the drop's range must lie in the workspace box."""
    from pathlib import Path

    from cell.config import load_config
    from cell.experiment.hardware.checks import geometry_problems
    from cell.planning.kinematics import kinematics_from_config

    virtual = Path(__file__).resolve().parents[1] / "examples" / "virtual_cell.toml"
    cfg = load_config(virtual)
    kin = kinematics_from_config(cfg)
    assert geometry_problems(cfg, kin) == []
    rim = cfg.world.bin_center[2] + cfg.world.bin_size[2]
    lo = list(cfg.hardware.ur.workspace_min)
    lo[2] = rim + 0.1  # in the robot base frame; base at the world origin in this example
    cfg = load_config(virtual, [f"hardware.ur.workspace_min={lo}", "planning.min_drop_height=0.05"])
    problems = geometry_problems(cfg, kinematics_from_config(cfg))
    assert any("planning.min_drop_height" in p for p in problems), problems
    assert not any("planning.drop_height" in p for p in problems), problems  # 25 cm up is still inside


def test_a_lowest_drop_above_the_highest_is_refused_by_name() -> None:
    from cell.config import ConfigError, load_config

    with pytest.raises(ConfigError, match="min_drop_height = 0.3 m must not exceed drop_height = 0.25 m"):
        load_config(None, ["planning.min_drop_height=0.3"])


def _held_at_drop(plan: GraspPlan, cfg: CellConfig, held_world: np.ndarray) -> np.ndarray:
    """The held points where the drop pose puts them (rigid in the grip), world frame."""
    from cell.planning.grasp_motion import in_tcp_frame

    kin = kinematics_from_config(cfg)
    T = kin.fk(plan.stage("transit").trajectory.positions[-1])  # type: ignore[union-attr]
    return in_tcp_frame(held_world, plan.T_world_tcp) @ T[:3, :3].T + T[:3, 3]


def _overhang(pts: np.ndarray, cfg: CellConfig) -> float:
    inner = np.asarray(cfg.world.bin_size[:2]) / 2 - cfg.world.bin_wall
    d = np.abs(pts[:, :2] - np.asarray(cfg.world.bin_center[:2]))
    return float(max(0.0, np.max(d - inner)))


@pytest.mark.parametrize("turn", [0.0, 30.0, 60.0, 90.0, 135.0])
def test_a_long_object_held_at_one_end_is_let_go_over_the_bin(turn: float) -> None:
    """A 24 cm bar held 4 cm from one end: from a TCP at the bin's centre it reaches 20 cm past the
    TCP, over a 22 cm bin's wall. Centred (the default), the TCP moves and the yaw turns the bar
    along the bin's diagonal, inside the walls (at most 1 cm out: the drop yaws are 45 degrees
    apart). The bar lies turned by ``turn`` degrees on the table."""
    from cell.planning.grasp_motion import held_points

    a = np.radians(turn)
    Rz = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    size = (0.04, 0.24, 0.04)
    centre = np.array([0.5, 0.0, 0.0])
    pts = (_box((0.0, 0.0, size[2] / 2), size) @ Rz.T) + centre
    at = centre + Rz @ np.array([0.0, -0.08, 0.0])  # 4 cm from one end
    g = top_down_grasp(at[0], at[1], size[2] - 0.01, yaw=a, width=H.max_width)  # jaws across the bar
    over = {}
    for mode in ("tcp", "object"):
        cfg = CellConfig()
        cfg.world.bin_size = (0.22, 0.22, 0.10)  # a bin shorter than the bar: the case centring is for
        cfg.planning.drop_centre = mode  # type: ignore[assignment]
        kin = kinematics_from_config(cfg)
        scene = scene_from_config(kin, cfg, pts)
        held = held_points(scene, target_points(scene, g, H, cfg.planning))
        assert len(held) > 0.5 * len(pts[pts[:, 2] > 0.03])  # the whole bar's top is connected
        plan = plan_grasp(g, np.asarray(cfg.robot.home), scene, cfg)
        assert isinstance(plan, GraspPlan), str(plan)
        over[mode] = _overhang(_held_at_drop(plan, cfg, held), cfg)
        assert plan.drop is not None and plan.drop["overhang"] == pytest.approx(over[mode], abs=2e-3)  # in the row
        moved = np.abs(np.asarray(plan.drop["offset"]))
        assert (moved.max() == 0.0) if mode == "tcp" else (0.01 < moved.max() <= cfg.planning.drop_max_offset)
    assert over["tcp"] > 0.05  # the far end 5+ cm past the inside of the wall
    assert over["object"] < 0.01, over


def test_centred_drops_move_the_tcp_at_most_the_offset() -> None:
    from cell.planning.grasp_motion import centred_drops, drop_pose_candidates

    cfg = CellConfig()
    cfg.world.bin_size = (0.22, 0.22, 0.10)  # the thresholds below are this bin's
    drops = drop_pose_candidates(cfg)
    centre = np.asarray(cfg.world.bin_center[:2])
    small = np.array([[0.0, -0.02, -0.02], [0.0, 0.02, 0.02]])  # 4 cm about the TCP: stays put, fits
    for T, over in centred_drops(cfg, drops, small):
        assert np.allclose(T[:2, 3], centre) and over == 0.0
    far = np.array([[0.05, 0.0, 0.25], [0.05, 0.0, 0.35]])  # 30 cm off along the TCP's z: clamped
    moved = centred_drops(cfg, drops, far)
    d = cfg.planning.drop_max_offset
    assert all(np.all(np.abs(T[:2, 3] - centre) <= d + 1e-12) for T, _ in moved)
    assert max(np.max(np.abs(T[:2, 3] - centre)) for T, _ in moved) == pytest.approx(d)
    assert all(over > 0.05 for _, over in moved)  # 25-35 cm away cannot be brought inside by 7 cm
    for T0, (T, _) in zip(drops, moved, strict=True):
        assert np.array_equal(T0[:3, :3], T[:3, :3]) and T0[2, 3] == T[2, 3]  # only x and y move


def test_the_hardware_check_looks_at_the_centred_drops() -> None:
    """The TCP may move drop_max_offset from the bin's centre: those poses must lie in the box too."""
    from pathlib import Path

    from cell.config import load_config
    from cell.experiment.hardware.checks import geometry_problems
    from cell.planning.grasp_motion import drop_pose_candidates
    from robots.ur.arm import world_T_base

    virtual = Path(__file__).resolve().parents[1] / "examples" / "virtual_cell.toml"
    cfg = load_config(virtual)
    drop = np.linalg.inv(world_T_base(cfg.robot)) @ drop_pose_candidates(cfg)[0][:, 3]  # robot base frame
    hi = list(cfg.hardware.ur.workspace_max)
    hi[0] = float(drop[0]) + 0.03  # the bin's centre inside, 7 cm aside of it outside
    cfg = load_config(virtual, [f"hardware.ur.workspace_max={hi}"])
    problems = geometry_problems(cfg, kinematics_from_config(cfg))
    assert any("planning.drop_max_offset" in p for p in problems), problems
    cfg = load_config(virtual, [f"hardware.ur.workspace_max={hi}", "planning.drop_centre=tcp"])
    assert geometry_problems(cfg, kinematics_from_config(cfg)) == []


def test_the_bins_centre_is_the_fallback_when_no_moved_drop_is_reachable(monkeypatch: pytest.MonkeyPatch) -> None:
    """A footprint that would move the TCP somewhere unreachable (here: every moved pose 5 m away)
    must not cost the grasp: the poses over the bin's centre follow the moved ones."""
    import cell.planning.grasp_motion as gm

    def far(cfg, drops, held_tcp):  # type: ignore[no-untyped-def]
        out = []
        for T in drops:
            T = T.copy()
            T[0, 3] += 5.0
            out.append((T, 0.0))
        return out

    monkeypatch.setattr(gm, "centred_drops", far)
    cfg = CellConfig()
    kin = kinematics_from_config(cfg)
    size = (0.04, 0.04, 0.05)
    pts = _box((0.5, 0.0, size[2] / 2), size)
    plan = plan_grasp(top_down_grasp(0.5, 0.0, size[2] - 0.01, width=H.max_width), np.asarray(cfg.robot.home),
                      scene_from_config(kin, cfg, pts), cfg)  # fmt: skip
    assert isinstance(plan, GraspPlan), str(plan)
    assert plan.drop is not None and plan.drop["offset"] == [0.0, 0.0]
