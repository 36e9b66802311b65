"""GPG candidates on synthetic geometry: frames, contacts, the table, the paper's three changes,
the exact collision check, determinism."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cell.config.perception import SamplingConfig
from cell.grasping.collision import HandCollisionChecker, closing_mask
from cell.grasping.crop import crop_closing_area
from cell.grasping.frames import is_rotation, rotation_from_axes
from cell.grasping.gpg import sample_grasps
from cell.grasping.hand import ROBOTIQ_2F85 as HAND
from cell.perception.synthetic import box_cloud, cylinder_cloud
from cell.types import Grasp, PlaneModel, PointCloud

TABLE = PlaneModel(normal=np.array([0.0, 0.0, 1.0]), d=0.0)
EYE = (0.95, 0.0, 0.75)


def table_points(spacing: float = 0.003) -> np.ndarray:
    g = np.arange(0.3, 0.7, spacing)
    X, Y = np.meshgrid(g, g - 0.5)
    return np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])


def grasps_on(
    points: np.ndarray,
    normals: np.ndarray,
    cfg: SamplingConfig | None = None,
    seed: int = 0,
    plane: PlaneModel | None = TABLE,
    stats: dict | None = None,
) -> list[Grasp]:
    return sample_grasps(
        PointCloud(points, normals), plane, HAND, cfg or SamplingConfig(), np.random.default_rng(seed), stats=stats
    )


def contact_angles(g: Grasp, P: np.ndarray, N: np.ndarray) -> tuple[float, float]:
    """Angle (deg) between the closing axis and the surface normals at the two contacts (the
    closing-area points with the extreme closing coordinate; best-aligned within 2 mm)."""
    pg = (P - g.position) @ g.T_world_grasp[:3, :3]
    idx = np.flatnonzero(closing_mask(pg, HAND, g.width))
    y = pg[idx, 1]
    lo, hi = idx[y <= y.min() + 0.002], idx[y >= y.max() - 0.002]
    a_lo = np.degrees(np.arccos(np.clip(-(N[lo] @ g.closing), -1, 1))).min()
    a_hi = np.degrees(np.arccos(np.clip(N[hi] @ g.closing, -1, 1))).min()
    return float(a_lo), float(a_hi)


@pytest.fixture(scope="module")
def cylinder() -> tuple[np.ndarray, np.ndarray, list[Grasp]]:
    P, N = cylinder_cloud((0.5, 0.0), 0.03, 0.08)
    return P, N, grasps_on(P, N, SamplingConfig(max_approach_tilt_deg=180.0))  # GPG's own: side grasps too


@pytest.fixture(scope="module")
def box() -> tuple[np.ndarray, np.ndarray, list[Grasp]]:
    P, N = box_cloud((0.5, 0.0, 0.03), (0.05, 0.04, 0.06))
    return P, N, grasps_on(P, N, SamplingConfig(max_approach_tilt_deg=180.0))


def test_rotation_from_axes_is_right_handed() -> None:
    rng = np.random.default_rng(1)
    x, y = rng.normal(size=(200, 3)), rng.normal(size=(200, 3))
    R = rotation_from_axes(x, y)
    assert is_rotation(R)
    assert np.allclose(R[:, :, 0], x / np.linalg.norm(x, axis=1, keepdims=True))
    assert np.allclose(np.cross(R[:, :, 0], R[:, :, 1]), R[:, :, 2])
    # agrees with an independent construction (scipy) of the same frames
    q = Rotation.from_matrix(R).as_quat()
    assert np.allclose(Rotation.from_quat(q).as_matrix(), R, atol=1e-9)
    with pytest.raises(ValueError):
        rotation_from_axes(np.array([1.0, 0, 0]), np.array([2.0, 0, 0]))


def test_candidates_are_proper_frames_holding_the_object(cylinder, box) -> None:
    for P, _N, grasps in (cylinder, box):
        assert len(grasps) >= 100
        checker = HandCollisionChecker(P, HAND, TABLE)
        for g in grasps:
            assert is_rotation(g.T_world_grasp[:3, :3])
            assert np.allclose(g.T_world_grasp[3], [0, 0, 0, 1])
            assert g.width == pytest.approx(HAND.max_width)
            # straddles: object points between the fingers, none inside fingers or palm
            assert checker.points_in_closing_area(g.T_world_grasp) >= SamplingConfig().min_points_in_hand
        assert not checker.collisions(np.stack([g.T_world_grasp for g in grasps])).any()


def test_closing_axis_meets_cylinder_normals(cylinder) -> None:
    P, N, grasps = cylinder
    # side grasps with the unrotated GPG frame: approach toward the axis
    side = [g for g in grasps if abs(g.approach[2]) < 0.2 and g.info["angle"] == 0.0]
    assert len(side) >= 20
    worst = max(max(contact_angles(g, P, N)) for g in side)
    assert worst < 5.0  # the cloud's own angular step around the cylinder is 5.7 deg


def test_closing_axis_meets_box_faces(box) -> None:
    P, N, grasps = box
    aligned = [g for g in grasps if max(contact_angles(g, P, N)) < 5.0]
    assert len(aligned) >= 0.15 * len(grasps)
    closing = np.array([g.closing for g in aligned])
    # both pairs of opposite side faces are grasped across
    assert np.sum(np.abs(closing[:, 0]) > 0.99) >= 5
    assert np.sum(np.abs(closing[:, 1]) > 0.99) >= 5


def test_no_candidate_penetrates_the_table(cylinder, box) -> None:
    table = HandCollisionChecker(table_points(), HAND, None)
    for _P, _N, grasps in (cylinder, box):
        Ts = np.stack([g.T_world_grasp for g in grasps])
        assert not table.collisions(Ts).any()
        assert HandCollisionChecker(np.zeros((0, 3)), HAND, TABLE).plane_clearances(Ts).min() >= 0.0


def test_change1_discards_samples_near_the_support() -> None:
    P, N = box_cloud((0.5, 0.0, 0.03), (0.05, 0.04, 0.06))
    on = grasps_on(P, N, SamplingConfig(support_distance=0.02, num_samples=400))
    off = grasps_on(P, N, SamplingConfig(discard_near_support=False, num_samples=400))
    # a sample is where the hand frame was built; its height is recorded through the cloud index
    from cell.grasping.gpg import voxel_downsample

    coarse, _ = voxel_downsample(P, N, SamplingConfig().search_voxel)
    h_on = coarse[[g.info["sample"] for g in on], 2]
    h_off = coarse[[g.info["sample"] for g in off], 2]
    assert h_on.min() >= 0.02
    assert h_off.min() < 0.02


def test_change2_removes_grasps_from_below() -> None:
    # an object held 17 cm above the support plane (on a post the camera does not see): from
    # below is geometrically possible there
    P, N = box_cloud((0.5, 0.0, 0.2), (0.05, 0.04, 0.06))
    stats: dict = {}
    on = grasps_on(P, N, SamplingConfig(), stats=stats)
    off = grasps_on(P, N, SamplingConfig(reject_from_below=False, max_approach_tilt_deg=180.0))
    assert stats["from_below_removed"] > 0
    assert max(g.approach @ TABLE.normal for g in on) <= 1e-9
    assert max(g.approach @ TABLE.normal for g in off) > 0.1
    assert len(off) > len(on)


def test_steep_approaches_are_dropped_beyond_the_tilt_limit() -> None:
    # a box on the table: its sides give approaches near horizontal; the cell keeps those within
    # max_approach_tilt_deg of straight down; 180 (the default) keeps all above the support
    P, N = box_cloud((0.5, 0.0, 0.04), (0.05, 0.04, 0.08))
    stats: dict = {}
    on = grasps_on(P, N, SamplingConfig(num_samples=400, max_approach_tilt_deg=60.0), stats=stats)
    off = grasps_on(P, N, SamplingConfig(num_samples=400))
    tilt = [np.degrees(np.arccos(np.clip(-g.approach @ TABLE.normal, -1, 1))) for g in on]
    tilt_off = [np.degrees(np.arccos(np.clip(-g.approach @ TABLE.normal, -1, 1))) for g in off]
    assert stats["too_steep_removed"] > 0 and on
    assert max(tilt) <= 60.0 + 1e-6
    assert max(tilt_off) > 70.0 and len(off) > len(on)


def test_change3_pull_back_rescues_grasps_near_the_table() -> None:
    P, N = box_cloud((0.5, 0.0, 0.015), (0.06, 0.06, 0.03))  # a low box: deep grasps hit the table
    s_on: dict = {}
    s_off: dict = {}
    on = grasps_on(P, N, SamplingConfig(pull_back=True), stats=s_on)
    off = grasps_on(P, N, SamplingConfig(pull_back=False), stats=s_off)
    pulled = [g for g in on if g.info["pulled_back"] > 0]
    assert s_on["rescued_by_pull_back"] > 0 and len(pulled) > 0
    assert all(g.info["pulled_back"] == 0 for g in off)
    assert len(on) > len(off)
    table = HandCollisionChecker(table_points(), HAND, None)
    assert not table.collisions(np.stack([g.T_world_grasp for g in pulled])).any()
    full = HandCollisionChecker(P, HAND, TABLE)
    for g in pulled:
        assert full.points_in_closing_area(g.T_world_grasp) >= SamplingConfig().min_points_in_hand


def test_pull_back_rescues_a_known_colliding_grasp() -> None:
    P, _ = box_cloud((0.5, 0.0, 0.015), (0.06, 0.06, 0.03))
    checker = HandCollisionChecker(P, HAND, TABLE, plane_margin=0.002)
    # top-down, hand bottom 5 mm above the box top: fingertips 2.5 mm into the table
    T = np.eye(4)
    T[:3, :3] = rotation_from_axes(np.array([0.0, 0.0, -1.0]), np.array([0.0, 1.0, 0.0]))
    T[:3, 3] = [0.5, 0.0, 0.035]
    assert checker.collides(T)
    assert checker.plane_clearance(T) == pytest.approx(0.035 - HAND.finger_length)
    d = checker.pull_back(T, 0.05)
    assert d == pytest.approx(0.0045, abs=1e-6)  # 2.5 mm out of the table + 2 mm margin
    T2 = T.copy()
    T2[:3, 3] -= d * T[:3, 0]
    assert not checker.collides(T2)
    assert checker.points_in_closing_area(T2) > 50
    # pushed 10 mm into the box top instead: the palm holds box points; pull-back clears them
    T3 = T.copy()
    T3[:3, 3] = [0.5, 0.0, 0.020]
    assert checker.collides_with_cloud(T3)
    d3 = checker.pull_back(T3, 0.05)
    T4 = T3.copy()
    T4[:3, 3] -= d3 * T3[:3, 0]
    assert not checker.collides(T4)
    assert d3 == pytest.approx(0.0195, abs=1e-6)  # here the table decides: fingertips 17.5 mm in + margin
    assert checker.pull_back(T3, 0.005) is None
    # without the table the box top decides: the palm face goes back 10 mm to it
    assert HandCollisionChecker(P, HAND, None).pull_back(T3, 0.05) == pytest.approx(0.010, abs=1e-6)


def test_collision_checker_boxes() -> None:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", [0.3, -0.5, 1.1]).as_matrix()
    T[:3, 3] = [0.4, 0.1, 0.3]

    def world(pg):
        return np.asarray(pg) @ T[:3, :3].T + T[:3, 3]

    w, L = HAND.max_width, HAND.finger_length
    inside_finger = world([[L / 2, w / 2 + 0.005, 0.0]])
    inside_closing = world([[L / 2, 0.0, 0.0], [0.001, w / 2 - 0.001, 0.0]])
    inside_palm = world([[-0.05, 0.0, 0.03]])
    beside = world([[L / 2, 0.0, HAND.finger_width / 2 + 0.002]])  # above the fingers, outside
    for pts, hit in ((inside_finger, True), (inside_closing, False), (inside_palm, True), (beside, False)):
        c = HandCollisionChecker(pts, HAND, None)
        assert c.collides(T) is hit
        assert c.collisions(T[None])[0] == hit


def test_crop_puts_known_points_at_known_grasp_coordinates() -> None:
    from cell.grasping.crop import grasp_crop, to_grasp_frame

    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("zyx", [0.7, 0.2, -1.3]).as_matrix()
    T[:3, 3] = [0.52, -0.03, 0.11]
    local = np.array([[0.01, -0.02, 0.003], [0.03, 0.04, -0.01]])
    world = local @ T[:3, :3].T + T[:3, 3]
    outside = (
        np.array(
            [
                [-0.001, 0.0, 0.0],
                [HAND.finger_length + 0.001, 0, 0],
                [0.01, HAND.max_width / 2 + 0.001, 0],
                [0.01, 0.0, HAND.finger_width / 2 + 0.001],
            ]
        )
        @ T[:3, :3].T
        + T[:3, 3]
    )
    assert np.allclose(to_grasp_frame(world, T), local)
    crop = grasp_crop(np.vstack([world, outside]), T, HAND, 2, np.random.default_rng(0), min_points=1)
    assert crop.dtype == np.float32 and crop.shape == (2, 3)
    assert np.allclose(np.sort(crop, axis=0), np.sort(local, axis=0), atol=1e-6)
    assert grasp_crop(outside, T, HAND, 2, np.random.default_rng(0), min_points=1) is None


def test_candidate_crops_are_cloud_points_in_the_grasp_frame(cylinder) -> None:
    P, _N, grasps = cylinder
    from scipy.spatial import cKDTree

    tree = cKDTree(P)
    for g in grasps[:50]:
        assert g.points_in_hand.shape == (SamplingConfig().crop_points, 3)
        back = g.points_in_hand.astype(float) @ g.T_world_grasp[:3, :3].T + g.position
        dist, _ = tree.query(back)
        assert dist.max() < 1e-6  # float32 rounding only
        assert g.points_in_hand[:, 0].min() >= 0.0
        assert g.points_in_hand[:, 0].max() <= HAND.finger_length + 1e-6
        # it is THE crop: the rows are exactly crop_closing_area's points (all of them when fewer than N)
        full = crop_closing_area(P, g.T_world_grasp, HAND).astype(np.float32)
        rows = {tuple(r) for r in g.points_in_hand}
        assert rows <= {tuple(r) for r in full}
        assert len(rows) == min(len(full), len(g.points_in_hand))


def test_sampling_is_deterministic(box) -> None:
    P, N, grasps = box
    again = grasps_on(P, N, SamplingConfig(max_approach_tilt_deg=180.0))  # as the fixture
    assert len(again) == len(grasps)
    assert all(np.array_equal(a.T_world_grasp, b.T_world_grasp) for a, b in zip(again, grasps, strict=True))
    assert all(np.array_equal(a.points_in_hand, b.points_in_hand) for a, b in zip(again, grasps, strict=True))
    other = grasps_on(P, N, SamplingConfig(max_approach_tilt_deg=180.0), seed=1)
    assert [g.info["sample"] for g in other] != [g.info["sample"] for g in grasps]


def test_crop_minimum_drops_candidates() -> None:
    P, N = cylinder_cloud((0.5, 0.0), 0.03, 0.08, spacing=0.006)  # sparse: few points per crop
    few = grasps_on(P, N, SamplingConfig(crop_min_points=50))
    many = grasps_on(P, N, SamplingConfig(crop_min_points=1))
    assert len(few) < len(many)
    assert all(g.info["points_in_closing_area"] >= 1 for g in many)


def test_tiny_clouds_do_not_crash() -> None:
    rng = np.random.default_rng(0)
    for n in (1, 2, 5):
        P = np.column_stack([rng.uniform(0.49, 0.51, n), rng.uniform(-0.01, 0.01, n), np.full(n, 0.05)])
        N = np.tile([0.0, 0.0, 1.0], (n, 1))
        for cfg in (SamplingConfig(), SamplingConfig(frame_max_nn=3, search_voxel=0.0, min_points_in_hand=1)):
            out = grasps_on(P, N, cfg)
            assert all(len(g.points_in_hand) == cfg.crop_points for g in out)


def test_empty_cloud_and_missing_normals() -> None:
    assert sample_grasps(PointCloud(np.zeros((0, 3))), TABLE, HAND, SamplingConfig(), np.random.default_rng(0)) == []
    with pytest.raises(ValueError, match="normals"):
        sample_grasps(PointCloud(np.ones((10, 3))), TABLE, HAND, SamplingConfig(), np.random.default_rng(0))


def test_pull_back_lower_bound_never_exceeds_the_exact_shift() -> None:
    P, _ = box_cloud((0.5, 0.0, 0.03), (0.05, 0.04, 0.06))
    checker = HandCollisionChecker(P, HAND, None)
    rng = np.random.default_rng(5)
    Ts = np.tile(np.eye(4), (200, 1, 1))
    Ts[:, :3, :3] = Rotation.random(200, random_state=5).as_matrix()
    Ts[:, :3, 3] = np.array([0.5, 0.0, 0.03]) + rng.uniform(-0.06, 0.06, (200, 3))
    hit, need = checker.collisions_and_shift(Ts)
    assert hit.sum() > 50 and np.all(need[~hit] == 0)
    for T, h, n in zip(Ts, hit, need, strict=True):
        if h:
            d = checker.pull_back(T, 0.5)
            assert d is None or d >= n - 1e-9


def test_longest_run_middle() -> None:
    from cell.grasping.gpg import _longest_run_middle

    rows = np.array([[0, 1, 1, 1, 0, 1], [1, 1, 0, 1, 1, 0], [0, 0, 0, 0, 0, 0], [1, 1, 1, 1, 1, 1]], dtype=bool)
    assert _longest_run_middle(rows).tolist() == [2, 0, -1, 2]


def test_empty_closing_area_counts_zero_not_index_error() -> None:
    # A pose whose closing area holds no cloud point (the tree query returns nothing at all): the
    # de-duplication of an empty selection used to raise IndexError.
    P, _ = box_cloud((0.5, 0.0, 0.03), (0.05, 0.04, 0.06))
    checker = HandCollisionChecker(P, HAND, TABLE)
    far = np.eye(4)
    far[:3, 3] = [2.0, 2.0, 2.0]
    assert checker.points_in_closing_area(far) == 0
    assert checker.closing_counts(np.stack([far, far])).tolist() == [0, 0]
    pid, idx = checker.closing_candidate_pairs(np.stack([far, far]))
    assert len(pid) == len(idx) == 0 and pid.dtype == idx.dtype == np.int64
    # mixed with a pose that holds points, the empty one still counts 0
    on = np.eye(4)
    on[:3, :3] = rotation_from_axes(np.array([0.0, 0.0, -1.0]), np.array([0.0, 1.0, 0.0]))
    on[:3, 3] = [0.5, 0.0, 0.07]
    counts = checker.closing_counts(np.stack([far, on]))
    assert counts[0] == 0 and counts[1] > 0
    assert not checker.collisions(far[None])[0]
    # no poses at all (every hypothesis hit the table): empty in, empty out
    none = np.zeros((0, 4, 4))
    assert checker.plane_clearances(none).shape == (0,)
    assert checker.collisions(none).shape == (0,)
    hit, need = checker.collisions_and_shift(none)
    assert hit.shape == need.shape == (0,)
    assert checker.closing_counts(none).shape == (0,)
    assert all(len(a) == 0 for a in checker.closing_candidate_pairs(none))


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 3])
def test_sim_piles_that_used_to_crash_the_sampler(seed: int) -> None:
    # `cell bench plan`'s scenes (5-object piles, seeds 0 and 3): a pull-back there ends with an
    # empty closing area, which crashed sample_grasps before the fix
    from cell.config import load_config
    from cell.experiment.sim.scenes import capture_scene
    from cell.perception import process_frame

    cfg = load_config(overrides=["scene.objects=5", f"scene.seed={seed}"])
    frame, _ = capture_scene(cfg)
    per = process_frame(frame, cfg.perception)
    assert per.ok, per.reason
    stats: dict[str, int] = {}
    grasps = sample_grasps(per.cloud, per.plane, HAND, cfg.sampling, np.random.default_rng(seed), stats=stats)
    assert len(grasps) > 0
    Ts = np.stack([g.T_world_grasp for g in grasps])
    assert not HandCollisionChecker(per.cloud.points, HAND, None).collisions(Ts).any()
    assert all(g.info["points_in_closing_area"] >= cfg.sampling.min_points_in_hand for g in grasps)


def test_no_grasp_where_the_pads_sweep_across_more_than_the_opening() -> None:
    # a 40 mm post on an 84 mm base, 12 mm below where the fingertips of a top grasp end: closing,
    # the 2F-85's pads travel closing_rise (13.9 mm) further along the approach, onto the base, and
    # would stop near the end of their stroke. Such grasps are dropped; with no margin, kept.
    Pb, Nb = box_cloud((0.5, 0.0, 0.01), (0.084, 0.084, 0.02))
    Pt, Nt = box_cloud((0.5, 0.0, 0.045), (0.04, 0.04, 0.05))
    P, N = np.vstack([Pb, Pt]), np.vstack([Nb, Nt])
    keep = (P[:, 2] <= 0.0201) | (P[:, 2] >= 0.0199) & (np.abs(P[:, :2] - [0.5, 0.0]).max(axis=1) <= 0.0201)
    P, N = P[keep], N[keep]  # the post stands on the base: no base points under it, no post inside
    stats: dict[str, int] = {}
    grasps = grasps_on(P, N, stats=stats)
    limit = HAND.max_width - SamplingConfig().width_margin
    assert stats["too_wide_rejected"] > 0
    assert all(g.info["span"] <= limit for g in grasps)
    loose = grasps_on(P, N, cfg=SamplingConfig(width_margin=0.0))
    wide = [g for g in loose if g.info["span"] > limit]
    assert wide and all(g.approach[2] < -0.5 for g in wide)  # from above, over the base


def test_no_grasp_that_holds_an_edge_of_a_larger_object_with_the_pads_tips() -> None:
    # a standing box (160 x 60 x 210 mm): a pad that takes its edge with the tips, the box going on
    # past the fingertips, slips in the lift; such grasps are dropped (with no minimum, kept)
    P, N = box_cloud((0.5, 0.0, 0.105), (0.16, 0.06, 0.21))
    P, N = P[P[:, 2] > 0.0005], N[P[:, 2] > 0.0005]  # the bottom face rests on the table: unseen
    stats: dict[str, int] = {}
    need = 0.025
    grasps = grasps_on(P, N, cfg=SamplingConfig(min_grasp_depth=need), stats=stats)
    assert stats["shallow_rejected"] > 0 and grasps
    assert all(g.info["depth"] >= need for g in grasps if "depth" in g.info)
    loose = grasps_on(P, N, cfg=SamplingConfig(min_grasp_depth=1e-6))  # measured, nothing dropped
    assert any(g.info["depth"] < need for g in loose)
    assert all("depth" not in g.info for g in grasps_on(P, N))  # off by default: not measured


def test_a_low_object_held_down_to_the_table_is_not_shallow() -> None:
    # a low box (60 x 60 x 18 mm): from above the fingers stop on the table with the box at most
    # 18 mm in from the fingertips, but the pads cover all of it: those grasps stay
    P, N = box_cloud((0.5, 0.0, 0.009), (0.06, 0.06, 0.018))
    P, N = P[P[:, 2] > 0.0005], N[P[:, 2] > 0.0005]
    grasps = grasps_on(P, N, cfg=SamplingConfig(min_grasp_depth=0.025))
    top = [g for g in grasps if g.approach[2] < -0.9]
    assert top and all("depth" not in g.info for g in top)


def test_closing_spans_of_many_grasps_are_each_grasps_own() -> None:
    """The batched span (one pass over all grasps' points) is, per grasp, the extent along the
    closing axis of its points between the fingers up to ``closing_rise`` past the tips."""
    from cell.grasping.gpg import _closing_spans

    rng = np.random.default_rng(4)
    pid = np.sort(rng.integers(0, 30, 3000))
    pid = pid[pid != 7]  # a grasp with no points at all: span 0
    local = rng.uniform(-0.1, 0.2, (len(pid), 3)) * (1, 0.6, 0.3)
    spans = _closing_spans(local, pid, 30, HAND)
    for i in range(30):
        p = local[pid == i]
        m = (p[:, 0] >= 0) & (p[:, 0] <= HAND.finger_length + HAND.closing_rise)
        m &= (np.abs(p[:, 1]) <= HAND.max_width / 2) & (np.abs(p[:, 2]) <= HAND.finger_width / 2)
        assert spans[i] == (np.ptp(p[m, 1]) if m.any() else 0.0)
    assert spans[7] == 0.0 and spans.max() > 0.5 * HAND.max_width


def dome_cloud(centre: tuple[float, float], radius: float, height: float, spacing: float = 0.003) -> tuple:
    """A spherical cap on the table, ``height`` tall and 2 ``radius`` across: its sides slope toward
    the palm of a grasp from above."""
    g = np.arange(-radius, radius, spacing)
    X, Y = np.meshgrid(g, g)
    R = (radius**2 + height**2) / (2 * height)
    Z = np.sqrt(np.maximum(R**2 - X**2 - Y**2, 0.0)) - (R - height)
    m = Z > 0.001
    P = np.column_stack([X[m] + centre[0], Y[m] + centre[1], Z[m]])
    N = P - np.array([centre[0], centre[1], height - R])
    return P, N / np.linalg.norm(N, axis=1, keepdims=True)


def test_no_grasp_whose_pad_meets_the_object_with_its_tip_alone() -> None:
    # a low dome 100 mm across: the pads, going down the linkage's arc as they close, meet its
    # slope with their lower edges (it faces the palm): the edge presses it and holds nothing in
    # the lift (the procedural piles' slips, docs/failures.md). Such grasps are dropped; measured
    # without dropping, they are there
    P, N = dome_cloud((0.5, 0.0), 0.05, 0.03)
    stats: dict[str, int] = {}
    need = SamplingConfig().min_pad_contact
    grasps = grasps_on(P, N, stats=stats)
    assert stats["tip_contact_rejected"] > 0
    assert all(g.info["pad_contact"] >= need for g in grasps)
    loose = grasps_on(P, N, cfg=SamplingConfig(min_pad_contact=1e-9))
    assert sum(g.info["pad_contact"] < need for g in loose) == stats["tip_contact_rejected"]
    assert all("pad_contact" not in g.info for g in grasps_on(P, N, cfg=SamplingConfig(min_pad_contact=0.0)))


def test_pads_on_upright_sides_are_not_tip_contacts() -> None:
    # a standing 50 x 20 x 20 mm bar: from above the pads meet its upright sides over their height
    P, N = box_cloud((0.5, 0.0, 0.01), (0.05, 0.02, 0.02))
    P, N = P[P[:, 2] > 0.0005], N[P[:, 2] > 0.0005]
    stats: dict[str, int] = {}
    grasps = grasps_on(P, N, stats=stats)
    top = [g for g in grasps if g.approach[2] < -0.9]
    assert top and stats["tip_contact_rejected"] == 0
    assert min(g.info["pad_contact"] for g in top) > 0.01


def test_pad_tip_reach_follows_the_pads_arc() -> None:
    """The reach is the contact's height above the pad's lower edge at its first touch, the edge
    there at finger_length + pad_descent(way in)."""
    from cell.grasping.gpg import _pad_tip_reach

    half, tip = HAND.max_width / 2, HAND.finger_length
    wall = np.array([(x, half - 0.010, z) for x in np.linspace(0.010, 0.030, 11) for z in (-0.005, 0.0, 0.005)])
    drop = float(HAND.pad_descent(np.array(0.012)))  # the left pad 12 mm in: its edge that much lower
    edge = np.array([(tip + drop - 0.001, -half + 0.012, 0.0), (tip + drop + 0.001, -half + 0.0115, 0.0)])
    local = np.vstack([wall, edge, wall, edge[:1] - (0.008, 0, 0)])
    pid = np.repeat([0, 1], [len(wall) + 2, len(wall) + 1])
    reach = _pad_tip_reach(local, pid, 3, HAND)
    # grasp 0: the left pad's first touch is the point 1 mm above its edge (the one past it is
    # out of its reach until later); grasp 1: 9 mm above; grasp 2 meets nothing
    assert reach[0] == pytest.approx(0.001, abs=2e-4)
    assert reach[1] == pytest.approx(0.009, abs=2e-4)
    assert reach[2] == np.inf
