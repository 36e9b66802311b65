"""Known-answer checks of the grasp quality (friction sweep Q_fc and friction-less GWS Q_gws)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from cell.dataset.mesh import MeshQuery
from cell.dataset.quality import (
    antipodal_gamma,
    ferrari_canny_epsilon,
    q_fc_from_gamma,
    q_fc_level,
    required_friction,
    score_contacts,
)
from cell.dataset.sampling import sample_contact_pairs
from cell.grasping.hand import ROBOTIQ_2F85


def _wedge() -> trimesh.Trimesh:
    """Right-triangle prism: a vertical face (normal -x) facing a 45-degree slope."""
    a, d = 0.04, 0.03
    pts = [[0, y, 0] for y in (0, d)] + [[a, y, 0] for y in (0, d)] + [[0, y, a] for y in (0, d)]
    return trimesh.convex.convex_hull(np.array(pts, float))


def test_box_across_parallel_faces_is_antipodal_at_lowest_friction() -> None:
    g = antipodal_gamma([-0.025, 0, 0], [0.025, 0, 0], [-1, 0, 0], [1, 0, 0])
    assert g == pytest.approx(0.4)
    assert q_fc_from_gamma(g) == pytest.approx(2.5)
    # the same from pairs sampled on a real box mesh: every ray crosses to the opposite face
    q = MeshQuery.build(trimesh.creation.box(extents=[0.05, 0.04, 0.06]))
    p1, p2, n1, n2 = sample_contact_pairs(q, 200, np.random.default_rng(0), ROBOTIQ_2F85)
    assert len(p1) > 100
    np.testing.assert_allclose(antipodal_gamma(p1, p2, n1, n2), 0.4)


def test_45_degree_normals_need_gamma_at_least_one() -> None:
    c, s = np.cos(np.pi / 4), np.sin(np.pi / 4)
    assert required_friction([0, 0, 0], [0.05, 0, 0], [-c, s, 0], [1, 0, 0]) == pytest.approx(1.0)
    assert antipodal_gamma([0, 0, 0], [0.05, 0, 0], [-c, s, 0], [1, 0, 0]) == pytest.approx(1.2)
    assert antipodal_gamma([0, 0, 0], [0.05, 0, 0], [-c, s, 0], [1, 0, 0], gammas=(0.4, 0.8, 1.0)) == 1.0
    # real mesh: from the vertical face of a wedge the ray meets the 45-degree slope
    q = MeshQuery.build(_wedge(), smoothing_radius=0.0)
    p1, p2, n1, n2 = sample_contact_pairs(q, 400, np.random.default_rng(1), ROBOTIQ_2F85)
    vertical = np.isclose(n1[:, 0], -1.0)
    assert vertical.sum() > 20
    np.testing.assert_allclose(antipodal_gamma(p1[vertical], p2[vertical], n1[vertical], n2[vertical]), 1.2)


def test_no_force_closure_beyond_the_sweep() -> None:
    # normals 70 degrees off the line (tan = 2.75 > 2.0), and a normal pointing away
    a = np.deg2rad(70)
    g = antipodal_gamma(np.zeros((2, 3)), [[0.05, 0, 0]] * 2, [[-np.cos(a), np.sin(a), 0], [1, 0, 0]], [[1, 0, 0]] * 2)
    assert np.all(np.isinf(g))
    np.testing.assert_array_equal(q_fc_from_gamma(g), [0.0, 0.0])
    np.testing.assert_array_equal(q_fc_level([0.4, 2.0, np.inf]), [0, 6, 7])


def test_gws_of_centred_sphere_grasp_is_positive_and_beats_off_centre() -> None:
    r = 0.03
    q = MeshQuery.build(trimesh.creation.icosphere(subdivisions=4, radius=r))

    def score(offset: float) -> float:
        x = np.sqrt(r * r - offset * offset)
        p1, p2 = np.array([[-x, offset, 0.0]]), np.array([[x, offset, 0.0]])
        s = score_contacts(q, p1, p2, p1 / r, p2 / r)
        return float(s.q_gws[0])

    centred, slightly_off, far_off = score(0.0), score(0.003), score(0.012)
    assert centred > 0.05
    assert centred > slightly_off > far_off >= 0.0


def test_flat_box_faces_have_zero_frictionless_gws_and_quality_adds_up() -> None:
    q = MeshQuery.build(trimesh.creation.box(extents=[0.05, 0.05, 0.05]))
    s = score_contacts(q, [[-0.025, 0, 0]], [[0.025, 0, 0]], [[-1, 0, 0]], [[1, 0, 0]], gws_weight=0.01)
    assert s.q_gws[0] == 0.0 and s.q_fc[0] == pytest.approx(2.5)
    np.testing.assert_allclose(s.quality, s.q_fc + 0.01 * s.q_gws)


def test_ferrari_canny_epsilon_of_known_sets() -> None:
    octa = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    assert ferrari_canny_epsilon(octa) == pytest.approx(1 / np.sqrt(3))
    assert ferrari_canny_epsilon(octa + [2.0, 0, 0]) == 0.0  # origin outside
    assert ferrari_canny_epsilon(octa[:4]) == 0.0  # flat
