"""Free space seen by the camera (cell.grasping.visibility): a finger may only go where a view
looked through. Synthetic depth images for the rules, a rendered PyBullet scene for the shadow."""

from __future__ import annotations

import numpy as np
import pytest

from cell.config.perception import SamplingConfig
from cell.grasping.frames import rotation_from_axes
from cell.grasping.gpg import sample_grasps
from cell.grasping.hand import ROBOTIQ_2F85 as HAND
from cell.grasping.visibility import finger_face_points, seen_finger_fractions, seen_free
from cell.types import DepthView

TOL = 0.004


def flat_view(depth: float = 1.0, size: int = 64) -> DepthView:
    """A camera at the origin looking along +z (optical frame = world) at a wall ``depth`` away."""
    img = np.full((size, size), depth, dtype=np.float32)
    return DepthView(img, fx=50.0, fy=50.0, cx=size / 2, cy=size / 2, T_world_camera=np.eye(4))


def test_a_point_in_front_of_the_measured_surface_is_seen_free() -> None:
    v = flat_view(1.0)
    pts = np.array([[0.0, 0.0, 0.5], [0.0, 0.0, 1.0 - 2 * TOL], [0.0, 0.0, 1.2], [0.0, 0.0, 1.0 - TOL / 2]])
    # in front: free; on the surface (within the tolerance) or behind it: not evidence of free space
    assert seen_free(pts, [v], TOL).tolist() == [True, True, False, False]


def test_no_return_outside_the_image_behind_the_camera_and_nan_are_not_free() -> None:
    v = flat_view(1.0)
    holes = v.depth.copy()
    holes[32, 32] = 0.0
    holes[32, 33] = np.nan
    v_holes = DepthView(holes, v.fx, v.fy, v.cx, v.cy, v.T_world_camera)
    pts = np.array(
        [
            [0.0, 0.0, 0.5],  # pixel (32, 32): no return
            [0.01, 0.0, 0.5],  # pixel (33, 32): NaN
            [5.0, 0.0, 0.5],  # outside the image
            [0.0, 0.0, -0.5],  # behind the camera
            [np.nan, 0.0, 0.5],  # not a point
        ]
    )
    assert not seen_free(pts, [v_holes], TOL).any()
    # the same points with an intact image: only the first two were in view
    assert seen_free(pts, [v], TOL).tolist() == [True, True, False, False, False]


def test_any_view_that_saw_through_is_enough() -> None:
    near_wall, far_wall = flat_view(0.4), flat_view(1.0)
    p = np.array([[0.0, 0.0, 0.6]])
    assert not seen_free(p, [near_wall], TOL)[0]
    assert seen_free(p, [near_wall, far_wall], TOL)[0]
    assert not seen_free(p, [], TOL)[0]


def test_a_moved_camera_projects_through_its_pose() -> None:
    # the camera 1 m up the world x axis, same orientation: world x = 1 is its optical axis
    v = flat_view(1.0)
    T = np.eye(4)
    T[0, 3] = 1.0
    moved = DepthView(v.depth, v.fx, v.fy, v.cx, v.cy, T)
    assert seen_free(np.array([[1.0, 0.0, 0.5]]), [moved], TOL)[0]
    assert not seen_free(np.array([[0.0, 0.0, 0.5]]), [moved], TOL)[0]  # outside its image


def test_finger_face_points_lie_just_outside_the_closing_area() -> None:
    f = finger_face_points(HAND)
    assert f.shape == (2, 12, 3)
    assert np.allclose(f[0, :, 1], -(HAND.max_width / 2 + 0.001)) and np.allclose(
        f[1, :, 1], HAND.max_width / 2 + 0.001
    )
    assert (f[..., 0] > 0).all() and (f[..., 0] < HAND.finger_length).all()
    assert (np.abs(f[..., 2]) < HAND.finger_width / 2).all()


def test_fractions_count_each_finger_apart() -> None:
    # a wall 1 m away; a hand whose -y finger is in front of it and whose +y finger is behind it
    v = flat_view(1.0)
    T = np.eye(4)
    T[:3, :3] = rotation_from_axes(np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]))  # closing along z
    T[:3, 3] = [0.0, 0.0, 1.0]  # the hand's middle on the wall: -y finger at z < 1, +y at z > 1
    frac = seen_finger_fractions(T[None], [v], HAND, TOL)
    assert frac.shape == (1, 2)
    assert frac[0].tolist() == [1.0, 0.0]


@pytest.fixture(scope="module")
def box_view():
    """A 60 x 60 x 40 mm box alone on the table, seen by the cell's camera."""
    from cell.config import load_config
    from cell.experiment.sim.scenes import capture_scene
    from cell.perception import process_frame

    cfg = load_config(
        overrides=[
            'scene.protocol="single"',
            'scene.object_set="primitives"',
            'scene.object_names=["box_60x60x40"]',
            "scene.seed=0",
        ]
    )
    frame, _ = capture_scene(cfg)
    per = process_frame(frame, cfg.perception)
    assert per.ok, per.reason
    assert len(per.views) == 1
    return per


def _top_face(per) -> np.ndarray:
    pts = per.cloud.points
    return pts[pts[:, 2] > pts[:, 2].max() - 0.005]


def _top_grasp(per, closing: np.ndarray, far_gap: float | None) -> np.ndarray:
    """A top-down grasp over the box, the hand bottom at its top face (the fingers reach 37.5 mm
    down), closing along ``closing`` (horizontal), centred on the top face. With ``far_gap`` the
    +y finger's inner face lies that far past the top face's last point along ``closing``."""
    face = _top_face(per)
    centre = np.array([*np.median(face[:, :2], axis=0), float(np.median(face[:, 2]))])
    if far_gap is not None:
        far = float(np.max(face @ closing))
        centre += (far + far_gap - HAND.max_width / 2 - centre @ closing) * closing
    T = np.eye(4)
    T[:3, :3] = rotation_from_axes(np.array([0.0, 0.0, -1.0]), closing)
    T[:3, 3] = centre
    return T


def _box_axes_from_camera(per) -> tuple[np.ndarray, np.ndarray]:
    """The box's horizontal edge directions (the top face's principal axes): the one nearer the
    line of sight, pointing away from the camera, then the other."""
    xy = _top_face(per)[:, :2]
    _, vecs = np.linalg.eigh(np.cov((xy - xy.mean(axis=0)).T))
    cam = per.views[0].T_world_camera[:3, 3]
    sight = xy.mean(axis=0) - cam[:2]
    axes = sorted(vecs.T, key=lambda e: -abs(e @ sight))
    away = axes[0] * np.sign(axes[0] @ sight)
    return np.array([*away, 0.0]), np.array([*axes[1], 0.0])


def test_a_finger_in_the_boxs_shadow_was_not_seen_free(box_view) -> None:
    away, across = _box_axes_from_camera(box_view)
    # the far finger's inner face 2 mm past the box's far side: in the shadow the box casts
    shadowed = _top_grasp(box_view, away, far_gap=0.002)
    # the same finger 40 mm past it: the camera sees the table there
    clear = _top_grasp(box_view, away, far_gap=0.04)
    # closing across the line of sight: both fingers beside the box, in view
    beside = _top_grasp(box_view, across, far_gap=None)
    frac = seen_finger_fractions(np.stack([shadowed, clear, beside]), box_view.views, HAND, TOL)
    assert frac[0, 0] >= 0.75 and frac[0, 1] <= 0.25, frac
    assert frac[1, 1] >= 0.75, frac
    assert frac[2].min() >= 0.75, frac


def test_the_sampler_drops_candidates_with_a_hidden_finger(box_view) -> None:
    # steep hands are where a finger hides (12 hidden-finger candidates on this box; with
    # max_approach_tilt_deg = 60, 1): the check matters without a tilt limit
    cfg = SamplingConfig()
    per = box_view

    def run(views, c: SamplingConfig) -> tuple[list, dict]:
        st: dict[str, int] = {}
        return sample_grasps(per.cloud, per.plane, HAND, c, np.random.default_rng(0), stats=st, views=views), st

    with_views, st = run(per.views, cfg)
    without, st0 = run((), cfg)
    off, _ = run(per.views, cfg.model_copy(update={"min_seen_finger_face": 0.0}))
    assert st["unseen_finger_rejected"] > 0 and st0["unseen_finger_rejected"] == 0
    assert len(with_views) < len(without) == len(off)
    Ts = np.stack([g.T_world_grasp for g in with_views])
    frac = seen_finger_fractions(Ts, per.views, HAND, cfg.seen_free_tolerance)
    assert (frac.min(axis=1) >= cfg.min_seen_finger_face).all()
    assert all(g.info["seen_finger_face"] >= cfg.min_seen_finger_face for g in with_views)


def test_closing_gap_fractions_count_each_pads_way_in() -> None:
    """A pad's way in runs from the open finger to the nearest observed point between the fingers:
    in front of the wall it was seen free, behind it not; a way in under 2 mm counts as seen."""
    from cell.grasping.visibility import closing_gap_fractions

    v = flat_view(1.0)
    T = np.eye(4)
    T[:3, :3] = rotation_from_axes(np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]))  # closing along z
    T[:3, 3] = [0.0, 0.0, 1.0]  # -y pad's way in at z < 1 (in front), +y pad's at z > 1 (behind)
    half = HAND.max_width / 2
    near = np.array([[-0.01, 0.01], [-0.01, half - 0.001]])  # the second: the +y pad 1 mm from the cloud
    frac = closing_gap_fractions(np.stack([T, T]), near, [v], HAND, TOL)
    assert frac.tolist() == [[1.0, 0.0], [1.0, 1.0]]
    # the way in straddling the wall: the planes in front of it are seen, the ones behind are not
    T2 = T.copy()
    T2[2, 3] = 1.0 - 0.02
    part = closing_gap_fractions(T2[None], np.array([[-0.01, 0.0]]), [v], HAND, TOL)[0, 1]
    assert 0.0 < part < 1.0


def test_the_sampler_drops_candidates_whose_way_in_was_not_seen(box_view) -> None:
    per = box_view
    def run(c: SamplingConfig, st: dict[str, int]) -> list:
        return sample_grasps(per.cloud, per.plane, HAND, c, np.random.default_rng(0), stats=st, views=per.views)

    st: dict[str, int] = {}
    st0: dict[str, int] = {}
    kept, base = run(SamplingConfig(min_seen_closing_gap=0.9), st), run(SamplingConfig(), st0)
    assert st["unseen_gap_rejected"] > 0 and st0["unseen_gap_rejected"] == 0
    assert 0 < len(kept) < len(base)
