"""Which cloud points may lie in oriented boxes, for many hand poses at once: a uniform grid of
the cloud, and per pose and box the grid cells under the box's world bounding box, each of their
points tested in the box's frame (with a small margin) by a loop compiled with numba.

It returns every point inside each box and those within about ``MARGIN`` of one (a superset, as
the k-d tree query of balls around the boxes' cells that it replaces,
``HandCollisionChecker._gather_indices``, returns); the callers apply
the exact box tests to what comes back, so a different superset gives the same results
(tests/test_box_query.py). The ball query gathered 2-4 times the points inside and ran in a
sparse distance matrix between the cloud's tree and the balls' tree. Without numba the ball
query is what runs.
"""

from __future__ import annotations

import numpy as np

from robots.types import FloatArray

try:
    from numba import njit
except ImportError:  # numba is optional: the k-d tree query is the reference
    njit = None

MARGIN = 1e-7  # m a point may lie outside a box and still come back: rounding only
MAX_CELLS = 1 << 22  # the grid's cells at most: a far-flung cloud gets coarser cells


def _pairs(
    pts: np.ndarray,
    order: np.ndarray,
    start: np.ndarray,
    origin: np.ndarray,
    cell: float,
    dims: np.ndarray,
    rot: np.ndarray,
    pos: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    margin: float,
) -> tuple[np.ndarray, np.ndarray]:
    """(pose index, point index) of the points (``pts`` sorted by cell, ``order`` their original
    indices, ``start`` each cell's first) within ``margin`` of box b (``lo[b]``..``hi[b]`` in the
    pose's frame) for poses ``rot`` (M x 3 x 3, world from pose) and ``pos`` (M x 3)."""
    cap = 1 << 16
    out_p = np.empty(cap, dtype=np.int64)
    out_i = np.empty(cap, dtype=np.int64)
    n = 0
    ny, nz = dims[1], dims[2]
    for m in range(rot.shape[0]):
        R = rot[m]
        for b in range(lo.shape[0]):
            c0 = 0.5 * (lo[b, 0] + hi[b, 0])
            c1 = 0.5 * (lo[b, 1] + hi[b, 1])
            c2 = 0.5 * (lo[b, 2] + hi[b, 2])
            h0 = 0.5 * (hi[b, 0] - lo[b, 0]) + margin
            h1 = 0.5 * (hi[b, 1] - lo[b, 1]) + margin
            h2 = 0.5 * (hi[b, 2] - lo[b, 2]) + margin
            cell_lo = np.empty(3, dtype=np.int64)
            cell_hi = np.empty(3, dtype=np.int64)
            empty = False
            for a in range(3):
                cw = R[a, 0] * c0 + R[a, 1] * c1 + R[a, 2] * c2 + pos[m, a]
                ext = abs(R[a, 0]) * h0 + abs(R[a, 1]) * h1 + abs(R[a, 2]) * h2
                i0 = int(np.floor((cw - ext - origin[a]) / cell))
                i1 = int(np.floor((cw + ext - origin[a]) / cell))
                i0 = max(i0, 0)
                i1 = min(i1, dims[a] - 1)
                if i0 > i1:
                    empty = True
                cell_lo[a] = i0
                cell_hi[a] = i1
            if empty:
                continue
            for ix in range(cell_lo[0], cell_hi[0] + 1):
                for iy in range(cell_lo[1], cell_hi[1] + 1):
                    row = (ix * ny + iy) * nz
                    for k in range(start[row + cell_lo[2]], start[row + cell_hi[2] + 1]):
                        d0 = pts[k, 0] - pos[m, 0]
                        d1 = pts[k, 1] - pos[m, 1]
                        d2 = pts[k, 2] - pos[m, 2]
                        x = R[0, 0] * d0 + R[1, 0] * d1 + R[2, 0] * d2
                        if not (lo[b, 0] - margin <= x <= hi[b, 0] + margin):  # NaN: out
                            continue
                        y = R[0, 1] * d0 + R[1, 1] * d1 + R[2, 1] * d2
                        if not (lo[b, 1] - margin <= y <= hi[b, 1] + margin):  # NaN: out
                            continue
                        z = R[0, 2] * d0 + R[1, 2] * d1 + R[2, 2] * d2
                        if not (lo[b, 2] - margin <= z <= hi[b, 2] + margin):  # NaN: out
                            continue
                        if n == cap:
                            cap *= 2
                            grown_p = np.empty(cap, dtype=np.int64)
                            grown_i = np.empty(cap, dtype=np.int64)
                            grown_p[:n] = out_p[:n]
                            grown_i[:n] = out_i[:n]
                            out_p, out_i = grown_p, grown_i
                        out_p[n] = m
                        out_i[n] = order[k]
                        n += 1
    return out_p[:n], out_i[:n]


_pairs_compiled = njit(cache=True, nogil=True)(_pairs) if njit is not None else None


class PointGrid:
    """The cloud sorted into cubic cells (``cell`` m, coarser where the cloud is too spread for
    ``MAX_CELLS``), each cell's points contiguous: cells along z are consecutive, so one range of
    the sorted points covers a column of cells."""

    def __init__(self, points: FloatArray, cell: float = 0.01) -> None:
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        finite = np.flatnonzero(np.all(np.isfinite(pts), axis=1))  # a non-finite point is in no box
        pts = pts[finite]
        self.size = len(pts)
        self.origin = pts.min(axis=0) if len(pts) else np.zeros(3)
        span = (pts.max(axis=0) - self.origin) if len(pts) else np.zeros(3)
        while np.prod(np.floor(span / cell) + 1) > MAX_CELLS:
            cell *= 2.0
        self.cell = float(cell)
        self.dims = (np.floor(span / cell) + 1).astype(np.int64)
        ijk = np.minimum(np.floor((pts - self.origin) / cell).astype(np.int64), self.dims - 1)
        key = (ijk[:, 0] * self.dims[1] + ijk[:, 1]) * self.dims[2] + ijk[:, 2]
        by_cell = np.argsort(key, kind="stable")
        self.order = finite[by_cell].astype(np.int64)  # indices into the points as given
        self.sorted = np.ascontiguousarray(pts[by_cell])
        self.start = np.searchsorted(key[by_cell], np.arange(int(np.prod(self.dims)) + 1)).astype(np.int64)

    def pairs(self, Ts: FloatArray, lo: FloatArray, hi: FloatArray) -> tuple[np.ndarray, np.ndarray]:
        """(pose index, point index) of the points that may lie in the boxes ``lo``..``hi`` (B x 3,
        each pose's frame) of poses ``Ts`` (M x 4 x 4): every point inside one comes back, with
        the points within ``MARGIN`` of one; pose-major, and within a pose in no set order (a point
        in two boxes twice)."""
        assert _pairs_compiled is not None
        Ts = np.asarray(Ts, dtype=float).reshape(-1, 4, 4)
        if not np.all(np.isfinite(Ts)):
            raise ValueError("PointGrid.pairs needs finite poses (a NaN cell range is undefined)")
        if self.size == 0 or len(Ts) == 0:
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        return _pairs_compiled(
            self.sorted,
            self.order,
            self.start,
            self.origin,
            self.cell,
            self.dims,
            np.ascontiguousarray(Ts[:, :3, :3]),
            np.ascontiguousarray(Ts[:, :3, 3]),
            np.ascontiguousarray(np.asarray(lo, dtype=float).reshape(-1, 3)),
            np.ascontiguousarray(np.asarray(hi, dtype=float).reshape(-1, 3)),
            MARGIN,
        )


def compiled() -> bool:
    return _pairs_compiled is not None
