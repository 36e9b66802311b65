"""Grasp quality of a two-jaw grasp: the paper's Eq. 1, Q = Q_fc + beta * Q_gws.

Q_fc (friction sweep). The jaws push along the line between the contacts p1 -> p2. The grasp is
antipodal at friction gamma when the inward normal at each contact lies within the friction
cone (half-angle atan(gamma)) of that line. gamma rises through the configured sweep (paper:
0.4, 0.45, 0.5, 0.8, 1.2, 1.6, 2.0); Q_fc = 1/gamma at the first antipodal value, 0 when none.

Q_gws (friction-less grasp wrench space, the paper's simplified R^3 variant). Two friction-less
point contacts never resist a general load (their forces span a line), so epsilon would be zero
for every grasp. Here each jaw contact is modelled as a contact *patch*: the object surface
under a pad disc of radius r (``patch_radius``, 5 mm by default: well inside the 22 mm pad),
sampled at the contact point and ``patch_points`` points on a ring of radius r projected onto
the mesh. Each sample pushes with a unit force along its own inward surface normal (no
friction). Q_gws is the Ferrari-Canny epsilon of these forces in R^3: the radius of the largest
origin-centred ball inside their convex hull (scipy ConvexHull), 0 when the origin is not
strictly inside. It rewards contacts whose surface curvature under the pads lets normal forces
push in a spread of directions around a well-centred closing line, and is 0 for flat faces
(friction-less flat pads cannot resist a sliding load). Forces only (no torques) are used,
which is why no object length is needed: with torques, the normals of a centred grasp on a
sphere all pass through its centre, so the 6-D hull of friction-less wrenches is flat and
epsilon is 0 for exactly the grasps that should score best. Units: epsilon of unit forces,
in [0, 1].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from cell.config.dataset import PAPER_GAMMAS
from robots.types import FloatArray


def _unit(v: FloatArray) -> FloatArray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def required_friction(p1: FloatArray, p2: FloatArray, n1: FloatArray, n2: FloatArray) -> FloatArray:
    """tan of the larger angle between a contact's inward normal and the closing line
    (vectorised over leading axes; n1, n2 outward). inf when a normal points away."""
    v = _unit(np.asarray(p2, float) - np.asarray(p1, float))
    c1 = np.sum(-_unit(np.asarray(n1, float)) * v, axis=-1)  # jaw 1 pushes along +v
    c2 = np.sum(-_unit(np.asarray(n2, float)) * -v, axis=-1)
    c = np.minimum(np.clip(c1, -1, 1), np.clip(c2, -1, 1))
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.sqrt(np.maximum(1.0 - c * c, 0.0)) / c
    return np.where(c > 0, t, np.inf)


def antipodal_gamma(
    p1: FloatArray, p2: FloatArray, n1: FloatArray, n2: FloatArray, gammas: tuple[float, ...] = PAPER_GAMMAS
) -> FloatArray:
    """The lowest gamma of the sweep at which the grasp is antipodal (inf when none)."""
    need = np.atleast_1d(required_friction(p1, p2, n1, n2))
    g = np.asarray(gammas, float)
    # a tiny tolerance so that exactly-parallel or exactly-45-degree normals land on their level
    ok = need[:, None] <= g[None, :] * (1 + 1e-9) + 1e-12
    idx = np.where(ok.any(axis=1), ok.argmax(axis=1), -1)
    out = np.where(idx >= 0, g[np.maximum(idx, 0)], np.inf)
    return out if np.ndim(required_friction(p1, p2, n1, n2)) else out[0]


def q_fc_from_gamma(gamma: FloatArray) -> FloatArray:
    g = np.asarray(gamma, float)
    with np.errstate(divide="ignore"):
        return np.where(np.isfinite(g), 1.0 / g, 0.0)


def q_fc_level(gamma: FloatArray, gammas: tuple[float, ...] = PAPER_GAMMAS) -> np.ndarray:
    """Index of gamma in the sweep, len(gammas) for no force closure (the balancing buckets)."""
    g = np.atleast_1d(np.asarray(gamma, float))
    lv = np.full(g.shape, len(gammas), np.int64)
    for i, v in enumerate(gammas):
        lv[np.isclose(g, v)] = i
    return lv


def ferrari_canny_epsilon(forces: FloatArray) -> float:
    """Radius of the largest origin-centred ball inside the convex hull of ``forces`` (K x 3);
    0 when the hull is flat or the origin is not strictly inside."""
    f = np.asarray(forces, float)
    if len(f) < 4:
        return 0.0
    try:
        hull = ConvexHull(f)
    except QhullError:
        return 0.0  # coplanar / collinear: no interior
    # equations: n . x + d <= 0 inside, |n| = 1; distance of the origin to a facet is -d
    eps = float(np.min(-hull.equations[:, -1]))
    return max(eps, 0.0)


def _tangent_basis(n: FloatArray) -> tuple[FloatArray, FloatArray]:
    a = np.where(np.abs(n[..., :1]) < 0.9, np.array([1.0, 0, 0]), np.array([0, 1.0, 0]))
    t1 = _unit(np.cross(n, a))
    return t1, np.cross(n, t1)


def patch_samples(p: FloatArray, n: FloatArray, radius: float, k: int) -> FloatArray:
    """(N, k+1, 3): the contact point and k points on a ring of ``radius`` in its tangent plane."""
    p, n = np.atleast_2d(p), _unit(np.atleast_2d(n))
    t1, t2 = _tangent_basis(n)
    phi = 2 * np.pi * np.arange(k) / k
    ring = p[:, None] + radius * (np.cos(phi)[None, :, None] * t1[:, None] + np.sin(phi)[None, :, None] * t2[:, None])
    return np.concatenate([p[:, None], ring], axis=1)


@dataclass(frozen=True)
class GraspScore:
    gamma: FloatArray  # inf = no force closure in the sweep
    q_fc: FloatArray
    q_gws: FloatArray
    quality: FloatArray


def score_contacts(
    query: object,
    p1: FloatArray,
    p2: FloatArray,
    n1: FloatArray,
    n2: FloatArray,
    *,
    gammas: tuple[float, ...] = PAPER_GAMMAS,
    gws_weight: float = 0.01,
    patch_radius: float = 0.005,
    patch_points: int = 8,
) -> GraspScore:
    """Scores of N contact pairs on a mesh (``query``: a cell.dataset.mesh.MeshQuery)."""
    p1, p2, n1, n2 = (np.atleast_2d(np.asarray(a, float)) for a in (p1, p2, n1, n2))
    gamma = np.atleast_1d(antipodal_gamma(p1, p2, n1, n2, gammas))
    q_fc = q_fc_from_gamma(gamma)
    n = len(p1)
    samples = np.concatenate(
        [patch_samples(p1, n1, patch_radius, patch_points), patch_samples(p2, n2, patch_radius, patch_points)], axis=1
    )  # (N, 2(k+1), 3)
    _, faces = query.closest(samples.reshape(-1, 3))  # type: ignore[attr-defined]
    normals = query.normals[faces].reshape(n, -1, 3)  # type: ignore[attr-defined]
    q_gws = np.array([ferrari_canny_epsilon(-normals[i]) for i in range(n)])
    return GraspScore(gamma, q_fc, q_gws, q_fc + gws_weight * q_gws)
