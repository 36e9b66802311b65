"""The hand search's inner loop (``cell.grasping.gpg._push``) compiled with numba: one pass over
the (angle x slide x point) grid instead of some fifteen numpy passes over temporary arrays.

It computes exactly what the numpy expression computes (tests/test_gpg_kernel.py compares them
bit for bit): the same float32 values and comparisons in the same order, constants rounded to
float32 as numpy rounds a Python float next to a float32 array, the height tests done by the
caller in float64. Without numba, ``_push`` runs the numpy expression.
"""

from __future__ import annotations

import numpy as np

try:
    from numba import njit
except ImportError:  # numba is optional: the numpy expression is the reference
    njit = None


def _push_grid(
    X: np.ndarray,
    Y: np.ndarray,
    in_closing_slab: np.ndarray,
    in_finger_slab: np.ndarray,
    slides: np.ndarray,
    consts: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """(bottom (O x K) float32, points between the fingers (O x K)) for X, Y (O x M) float32.

    ``consts`` (float32): b0, closing half width, finger band low, finger band high, palm half
    width, the finger / closing / palm offsets, finger length."""
    b0, c_close, f_lo, f_hi, c_palm, off_f, off_c, off_p, length = (
        consts[0],
        consts[1],
        consts[2],
        consts[3],
        consts[4],
        consts[5],
        consts[6],
        consts[7],
        consts[8],
    )
    n_o, n_m = X.shape
    n_k = slides.shape[0]
    inf = np.float32(np.inf)
    bottom = np.empty((n_o, n_k), dtype=np.float32)
    n_in = np.zeros((n_o, n_k), dtype=np.int64)
    for o in range(n_o):
        for k in range(n_k):
            s = slides[k]
            best = inf
            for m in range(n_m):
                x = X[o, m]
                xa = x if b0 <= x else inf  # points behind the start never stop the push
                yr = abs(Y[o, m] - s)
                if in_finger_slab[m] and yr >= f_lo and yr <= f_hi:
                    lim = xa - off_f
                elif in_closing_slab[m] and yr <= c_close:
                    lim = xa - off_c
                elif yr <= c_palm:
                    lim = xa - off_p
                else:
                    lim = inf
                if lim < best:
                    best = lim
            bottom[o, k] = best
            reach = best + length
            count = 0
            for m in range(n_m):
                if in_closing_slab[m] and abs(Y[o, m] - s) <= c_close:
                    x = X[o, m]
                    xa = x if b0 <= x else inf
                    if xa <= reach:
                        count += 1
            n_in[o, k] = count
    return bottom, n_in


push_grid = njit(cache=True, nogil=True)(_push_grid) if njit is not None else None


def _push_all(
    pts: np.ndarray,
    samples: np.ndarray,
    frames: np.ndarray,
    ok: np.ndarray,
    ca: np.ndarray,
    sa: np.ndarray,
    slides: np.ndarray,
    consts: np.ndarray,
    slabs: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """``gpg._push`` of every sample at once: (bottom (S x A x K), points between the fingers) for
    the cloud ``pts`` (N x 3), ``samples`` (S x 3), their hand frames (S x [x0, y0, z0] x 3), the
    angles each may use (``ok``, S x A; others stay inf / 0), cos / sin of the angles (float32).
    ``slabs``: half height and squared radius of the region around a sample, the fingers' half
    width and that plus the pad. The same arithmetic in the same order as ``gpg._push``."""
    n_s, n_a, n_k, n = samples.shape[0], ca.shape[0], slides.shape[0], pts.shape[0]
    half_z, r_xy2, slab_f, slab_fp = slabs[0], slabs[1], slabs[2], slabs[3]
    bottom = np.full((n_s, n_a, n_k), np.float32(np.inf), dtype=np.float32)
    n_in = np.zeros((n_s, n_a, n_k), dtype=np.int64)
    u = np.empty(n, dtype=np.float32)
    v = np.empty(n, dtype=np.float32)
    zf = np.empty(n, dtype=np.bool_)
    zfp = np.empty(n, dtype=np.bool_)
    X = np.empty((n_a, n), dtype=np.float32)
    Y = np.empty((n_a, n), dtype=np.float32)
    for s in range(n_s):
        x0, y0, z0 = frames[s, 0], frames[s, 1], frames[s, 2]
        m = 0
        for j in range(n):
            d0, d1, d2 = pts[j, 0] - samples[s, 0], pts[j, 1] - samples[s, 1], pts[j, 2] - samples[s, 2]
            wz = d0 * z0[0] + d1 * z0[1] + d2 * z0[2]
            uu = d0 * x0[0] + d1 * x0[1] + d2 * x0[2]
            vv = d0 * y0[0] + d1 * y0[1] + d2 * y0[2]
            if abs(wz) <= half_z and uu * uu + vv * vv <= r_xy2:
                u[m], v[m] = np.float32(uu), np.float32(vv)
                zf[m], zfp[m] = abs(wz) <= slab_f, abs(wz) <= slab_fp
                m += 1
        rows = np.flatnonzero(ok[s])
        for r in range(rows.shape[0]):
            c, sn = ca[rows[r]], sa[rows[r]]
            for j in range(m):
                X[r, j] = c * u[j] + sn * v[j]
                Y[r, j] = -sn * u[j] + c * v[j]
        b, k = push_grid(X[: rows.shape[0], :m], Y[: rows.shape[0], :m], zf[:m], zfp[:m], slides, consts)
        for r in range(rows.shape[0]):
            bottom[s, rows[r]] = b[r]
            n_in[s, rows[r]] = k[r]
    return bottom, n_in


push_all = njit(cache=True, nogil=True)(_push_all) if njit is not None else None
