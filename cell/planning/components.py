"""Connected components of a point cloud: points closer than a radius are neighbours.

The held object's observed points are those connected to the points between the jaws
(``cell.planning.grasp_motion``). Compiled with numba: the points sorted into cells one radius
wide, each cell compared with itself and its 13 forward neighbours, neighbours joined in a
union-find; without numba, one k-d tree pair query and scipy's graph labelling (the same
partition: tests/test_hang_lift.py compares both with the step-by-step growth).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from robots.types import FloatArray

try:
    from numba import njit
except ImportError:  # numba is optional: scipy's labelling is the reference
    njit = None


def _root(parent: np.ndarray, i: int) -> int:
    while parent[i] != i:
        parent[i] = parent[parent[i]]  # path halving
        i = parent[i]
    return i


def _join_cells(
    p: np.ndarray, r: float, cells: np.ndarray, start: np.ndarray, end: np.ndarray, ny: int, nz: int
) -> np.ndarray:
    """Root of each point of ``p`` (sorted by cell; ``cells`` the distinct cell keys, ``start`` /
    ``end`` their ranges in ``p``)."""
    n, nc, r2 = p.shape[0], cells.shape[0], r * r
    parent = np.arange(n)
    for c in range(nc):
        for dx in range(2):
            for dy in range(-1, 2):
                for dz in range(-1, 2):
                    off = dx * ny * nz + dy * nz + dz
                    if off < 0:
                        continue  # each pair of cells once: the 13 forward neighbours and itself
                    o = c if off == 0 else np.searchsorted(cells, cells[c] + off)
                    if o >= nc or cells[o] != cells[c] + off:
                        continue
                    for a in range(start[c], end[c]):
                        for b in range(a + 1 if o == c else start[o], end[o]):
                            d0, d1, d2 = p[a, 0] - p[b, 0], p[a, 1] - p[b, 1], p[a, 2] - p[b, 2]
                            if d0 * d0 + d1 * d1 + d2 * d2 <= r2:
                                ra, rb = _root(parent, a), _root(parent, b)
                                if ra != rb:
                                    parent[max(ra, rb)] = min(ra, rb)
    for a in range(n):
        parent[a] = _root(parent, a)
    return parent


if njit is not None:
    _root = njit(cache=True, nogil=True)(_root)
    _join_cells_compiled = njit(cache=True, nogil=True)(_join_cells)
else:
    _join_cells_compiled = None


def _labels_compiled(points: FloatArray, radius: float) -> np.ndarray:
    assert _join_cells_compiled is not None
    cell = np.floor((points - points.min(axis=0)) / radius).astype(np.int64)
    ny, nz = int(cell[:, 1].max()) + 3, int(cell[:, 2].max()) + 3  # a margin cell on each side
    key = (cell[:, 0] + 1) * ny * nz + (cell[:, 1] + 1) * nz + (cell[:, 2] + 1)
    order = np.argsort(key, kind="stable")
    cells, start = np.unique(key[order], return_index=True)
    end = np.append(start[1:], len(order))
    roots = _join_cells_compiled(np.ascontiguousarray(points[order]), float(radius), cells, start, end, ny, nz)
    labels = np.empty(len(points), dtype=np.int64)
    labels[order] = roots
    return labels


def _labels_graph(points: FloatArray, radius: float) -> np.ndarray:
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    pairs = cKDTree(points).query_pairs(radius, output_type="ndarray")
    n = len(points)
    graph = coo_matrix((np.ones(len(pairs), dtype=bool), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return connected_components(graph, directed=False)[1].astype(np.int64)


def point_components(points: FloatArray, radius: float, *, compiled: bool = True) -> np.ndarray:
    """The label of each point's component. ``compiled=False``: the scipy labelling even where
    numba is installed."""
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(points) == 0:
        return np.zeros(0, dtype=np.int64)
    if compiled and _join_cells_compiled is not None:
        return _labels_compiled(points, radius)
    return _labels_graph(points, radius)
