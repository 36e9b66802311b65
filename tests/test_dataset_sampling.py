"""Antipodal sampling on meshes: grasp frames, hand collision (fcl), balancing, crops, rendering."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from cell.dataset.mesh import MeshQuery, MeshRejected, prepare_mesh
from cell.dataset.quality import antipodal_gamma, q_fc_level
from cell.dataset.render import ObjectRenderer, apply_depth_noise, fuse
from cell.dataset.sampling import HandCollision, grasp_frames, sample_candidates, select_balanced
from cell.grasping.crop import closing_area_mask, grasp_crop, to_grasp_frame
from cell.grasping.hand import ROBOTIQ_2F85 as HAND
from robots.settings.devices import CameraConfig


@pytest.fixture(scope="module")
def box() -> MeshQuery:
    return MeshQuery.build(trimesh.creation.box(extents=[0.04, 0.05, 0.03]))


def test_grasp_frames_follow_the_paper_frame(box: MeshQuery) -> None:
    rng = np.random.default_rng(0)
    c = sample_candidates(box, 60, 3, rng, HAND, cone_deg=40.0, contact_depth=(0.01, 0.03))
    assert len(c) > 60
    R = c.T[:, :3, :3]
    np.testing.assert_allclose(R.transpose(0, 2, 1) @ R, np.tile(np.eye(3), (len(c), 1, 1)), atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-9)
    for i in range(len(c)):
        # contacts on the closing axis y, symmetric, at a depth along the pads; z = 0
        q1, q2 = to_grasp_frame(np.stack([c.p1[i], c.p2[i]]), c.T[i])
        np.testing.assert_allclose(q1[[0, 2]], q2[[0, 2]], atol=1e-9)
        assert q1[1] == pytest.approx(-0.5 * c.width[i]) and q2[1] == pytest.approx(0.5 * c.width[i])
        assert 0.01 - 1e-9 <= q1[0] <= 0.03 + 1e-9 and abs(q1[2]) < 1e-9
    assert np.all(c.width <= HAND.max_width)


def test_hand_collision_on_a_box(box: MeshQuery) -> None:
    coll = HandCollision(box, HAND)
    # approach from +z (x axis = -z), closing along world y across the 50 mm sides
    R = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # columns x, y, z
    assert np.allclose(np.cross(R[:, 0], R[:, 1]), R[:, 2])

    def pose(depth: float) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = [0.0, 0.0, 0.015 + 0.0] - depth * R[:, 0] + np.array([0, 0, -0.005])
        return T

    free = pose(0.012)  # contacts 12 mm into the pads, 5 mm below the top face
    assert not coll.collides(free, 0.05, 0.05, 5, 0.002, depth=0.012)
    # the palm pushed into the box: hand bottom below the top face
    deep = pose(-0.01)
    assert coll.collides(deep, 0.05, 0.05, 5, 0.002, depth=0.02)
    # fully inside the box (the BVH alone would miss it)
    inside = np.eye(4)
    inside[:3, :3] = R
    inside[:3, 3] = [0.0, 0.0, 0.0]
    small = MeshQuery.build(trimesh.creation.box(extents=[0.3, 0.3, 0.3]))
    assert HandCollision(small, HAND).collides(inside, 0.05, 0.0, 1, 0.002)
    # a grasp narrower than the object: closing jaws meet the box before the contacts
    assert coll.collides(free, 0.03, 0.05, 5, 0.002, depth=0.012)


def test_whole_pad_sweep_rejects_tilted_contacts_that_the_line_model_keeps() -> None:
    coll = HandCollision(MeshQuery.build(trimesh.creation.box(extents=[0.04, 0.05, 0.06])), HAND)
    a = np.deg2rad(30.0)  # closing line tilted 30 degrees in the y-z plane across the 50 mm faces
    y = np.array([0.0, np.cos(a), np.sin(a)])
    off = np.array([0.01, 0.0, 0.0])  # 10 mm inside the +x face, approached from +x
    p1, p2 = off - 0.025 / np.cos(a) * y * 0.999, off + 0.025 / np.cos(a) * y * 0.999
    T = grasp_frames(p1[None], p2[None], np.array([0.0]), np.array([[-1.0, 0.0, 0.0]]), np.array([0.012]))[0]
    w = float(np.linalg.norm(p2 - p1))
    hits_line = coll.collides(T, w, 0.0, 1, 0.002, depth=0.012, line_radius=0.001)
    hits_pad = coll.collides(T, w, 0.0, 1, 0.002, depth=0.012, line_radius=None)
    assert hits_pad and not hits_line
    assert antipodal_gamma(p1, p2, [0, -1, 0], [0, 1, 0]) == pytest.approx(0.8)  # tan 30 = 0.58


def test_select_balanced_spreads_over_levels() -> None:
    rng = np.random.default_rng(0)
    levels = np.array([0] * 50 + [1] * 5 + [2] * 50)
    chosen = select_balanced(levels, 3, 30, lambda i: i % 2 == 0, rng)
    counts = np.bincount(levels[chosen], minlength=3)
    assert len(chosen) == 30 and all(i % 2 == 0 for i in chosen)
    assert counts[1] == 3 and abs(counts[0] - counts[2]) <= 1  # the scarce level gives all it has


def test_stratified_tilts_reach_every_friction_level(box: MeshQuery) -> None:
    gammas = (0.4, 0.45, 0.5, 0.8, 1.2, 1.6, 2.0)
    c = sample_candidates(box, 800, 1, np.random.default_rng(3), HAND, cone_deg=75.0, gammas=gammas)
    lv = np.bincount(q_fc_level(antipodal_gamma(c.p1, c.p2, c.n1, c.n2, gammas), gammas), minlength=8)
    assert np.all(lv > 0), lv


def test_prepare_mesh_rejects_with_reasons() -> None:
    with pytest.raises(MeshRejected, match="watertight"):
        prepare_mesh(trimesh.Trimesh(*_open_box()), HAND)
    with pytest.raises(MeshRejected, match="too large for the gripper"):
        prepare_mesh(trimesh.creation.box(extents=[0.12, 0.12, 0.12]), HAND)
    with pytest.raises(MeshRejected, match="degenerate"):
        prepare_mesh(trimesh.creation.box(extents=[0.05, 0.05, 0.001]), HAND)
    ok = prepare_mesh(trimesh.creation.box(extents=[0.05, 0.05, 0.05]), HAND)
    assert ok.is_watertight
    # closed but with one non-manifold edge (two boxes touching along an edge, as in YCB scans
    # where two sheets meet): accepted, trimesh would call it not watertight
    a = trimesh.creation.box(extents=[0.03, 0.03, 0.03])
    b = trimesh.creation.box(extents=[0.03, 0.03, 0.03])
    b.apply_translation([0.03, 0.03, 0.0])
    pair = trimesh.util.concatenate([a, b])
    pair.merge_vertices()
    assert not pair.is_watertight
    assert len(prepare_mesh(pair, HAND).faces) == 24


def _open_box() -> tuple[np.ndarray, np.ndarray]:
    """A bowl: the lower half of a sphere (a large hole that hole filling cannot close)."""
    b = trimesh.creation.icosphere(subdivisions=3, radius=0.03)
    return np.asarray(b.vertices), np.asarray(b.faces)[b.triangles_center[:, 2] < 0]


def test_rendered_views_lie_on_the_mesh_and_crops_fit_the_closing_area(box: MeshQuery) -> None:
    cam = CameraConfig(width=160, height=120, depth_noise=False)
    with ObjectRenderer(cam) as r:
        views = r.views(box.mesh, 3, np.random.default_rng(0), (0.3, 0.35), (30.0, 60.0))
        again = r.views(box.mesh, 3, np.random.default_rng(0), (0.3, 0.35), (30.0, 60.0))
    for v, w in zip(views, again, strict=True):
        np.testing.assert_array_equal(v.points, w.points)  # deterministic
        assert len(v.points) > 100
        cp, _ = box.closest(v.points)
        assert np.median(np.linalg.norm(cp - v.points, axis=1)) < 0.002
    assert len(fuse(views, 0.0)) == sum(len(v.points) for v in views)
    full = fuse(views, 0.003)
    assert 0 < len(full) < sum(len(v.points) for v in views)
    keys = np.floor(full / 0.003).astype(np.int64)
    assert len(np.unique(keys, axis=0)) > 0.8 * len(full)  # about one point per 3 mm voxel
    c = sample_candidates(box, 20, 1, np.random.default_rng(1), HAND, contact_depth=(0.01, 0.02))
    n_ok = 0
    for i in range(len(c)):
        crop = grasp_crop(full, c.T[i], HAND, 200, np.random.default_rng(i), min_points=10)
        if crop is not None:
            n_ok += 1
            assert crop.shape == (200, 3) and crop.dtype == np.float32
            assert closing_area_mask(crop.astype(float), HAND).all()
    assert n_ok > 0


def test_depth_noise_grows_with_distance() -> None:
    cam = CameraConfig(depth_noise=True, depth_noise_std=0.002, depth_quantisation=0.0)
    rng = np.random.default_rng(0)
    near = apply_depth_noise(np.full((100, 100), 0.5), cam, rng) - 0.5
    far = apply_depth_noise(np.full((100, 100), 1.5), cam, rng) - 1.5
    assert far.std() > 5 * near.std()
    z = apply_depth_noise(np.array([[0.0, 0.5]]), CameraConfig(depth_noise=True), rng)
    assert z[0, 0] == 0.0  # no return stays no return


FOUR = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\n"


@pytest.mark.parametrize("text", [FOUR + "f 2 3 99", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2", FOUR + "f 2 3 -9"])
def test_a_mesh_its_reader_cannot_read_is_rejected_naming_the_file(tmp_path, text: str) -> None:
    """A face index past the vertices raised trimesh's IndexError through `cell dataset generate`:
    a traceback naming neither object nor file, and a dataset that could never finish."""
    from cell.dataset.mesh import MeshRejected, load_object_mesh

    (tmp_path / "bad.obj").write_text(text + "\n")
    urdf = tmp_path / "bad.urdf"
    urdf.write_text(
        "<robot><link name='a'><visual><geometry><mesh filename='bad.obj'/></geometry></visual></link></robot>"
    )
    with pytest.raises(MeshRejected, match="bad.obj: cannot be read as a mesh"):
        load_object_mesh(urdf)
