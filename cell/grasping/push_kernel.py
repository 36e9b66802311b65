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
