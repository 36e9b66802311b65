"""The planning scene's broad phase for one robot state: each robot geometry's axis-aligned box
from its corners, then which (world object, geometry) and (geometry, geometry) pairs overlap.

Every state a path checks goes through this before fcl's exact test, and in numpy it is a dozen
small array operations (about 0.1 ms of the 0.33 ms a state cost on the bench's frames). The
compiled loop makes the same comparisons on the same corners (min, max and <= are exact), so it
returns the same pairs in the same order; numpy's expression stays as the reference and the
fallback without numba.
"""

from __future__ import annotations

import numpy as np

from robots.types import FloatArray

try:
    from numba import njit
except ImportError:  # numba is optional: the numpy expression is the reference
    njit = None


def boxes_and_pairs_numpy(
    cw: FloatArray, elo: FloatArray, ehi: FloatArray, emask: np.ndarray, pi: np.ndarray, pj: np.ndarray
) -> tuple[FloatArray, FloatArray, np.ndarray, np.ndarray, np.ndarray]:
    """(lo, hi) of the corners ``cw`` (G x 8 x 3); the overlapping (world object, geometry) pairs
    allowed by ``emask`` (E x G), world objects outer; the indices k of the overlapping self pairs
    (pi[k], pj[k])."""
    lo, hi = cw.min(axis=1), cw.max(axis=1)
    near = emask & ((lo[None, :, :] <= ehi[:, None, :]) & (hi[None, :, :] >= elo[:, None, :])).all(axis=2)
    env_e, env_g = np.nonzero(near)
    self_k = np.flatnonzero(((lo[pi] <= hi[pj]) & (hi[pi] >= lo[pj])).all(axis=1))
    return lo, hi, env_e, env_g, self_k


def _overlap(alo: FloatArray, ahi: FloatArray, blo: FloatArray, bhi: FloatArray) -> bool:
    """Boxes [alo, ahi] and [blo, bhi] overlap (touching counts; a NaN bound never overlaps)."""
    for a in range(3):  # noqa: SIM110 (a loop numba compiles; all() of a generator it does not)
        if not (alo[a] <= bhi[a] and ahi[a] >= blo[a]):
            return False
    return True


if njit is not None:
    _overlap = njit(cache=True, nogil=True, inline="always")(_overlap)


def _boxes_and_pairs(
    cw: FloatArray, elo: FloatArray, ehi: FloatArray, emask: np.ndarray, pi: np.ndarray, pj: np.ndarray
) -> tuple[FloatArray, FloatArray, np.ndarray, np.ndarray, np.ndarray]:
    g_n, c_n = cw.shape[0], cw.shape[1]
    lo = np.empty((g_n, 3))
    hi = np.empty((g_n, 3))
    for g in range(g_n):
        for a in range(3):
            mn = mx = cw[g, 0, a]
            nan = mn != mn
            for c in range(1, c_n):
                v = cw[g, c, a]
                if v < mn:
                    mn = v
                if v > mx:
                    mx = v
                nan = nan or v != v
            lo[g, a] = np.nan if nan else mn  # as numpy's min and max: a NaN corner makes NaN bounds
            hi[g, a] = np.nan if nan else mx
    e_n = elo.shape[0]
    env_e = np.empty(e_n * g_n, dtype=np.int64)
    env_g = np.empty(e_n * g_n, dtype=np.int64)
    n = 0
    for e in range(e_n):
        for g in range(g_n):
            if emask[e, g] and _overlap(lo[g], hi[g], elo[e], ehi[e]):
                env_e[n] = e
                env_g[n] = g
                n += 1
    self_k = np.empty(len(pi), dtype=np.int64)
    m = 0
    for k in range(len(pi)):
        if _overlap(lo[pi[k]], hi[pi[k]], lo[pj[k]], hi[pj[k]]):
            self_k[m] = k
            m += 1
    return lo, hi, env_e[:n], env_g[:n], self_k[:m]


boxes_and_pairs = njit(cache=True, nogil=True)(_boxes_and_pairs) if njit is not None else boxes_and_pairs_numpy
