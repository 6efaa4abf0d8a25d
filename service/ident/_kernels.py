"""Compiled inner loop of the windowed sufficient statistics (numba, one pass over the samples).

``gram_t(ext_t, x, w, start, p, want2)`` takes the window time-major, ``ext_t[(p + N), C]`` (the p
lag samples carried from the previous window, then the N new ones), and returns the blocks of

    R[c]  = sum_{j >= start[c]} w_j   z_j z_j^T        R2[c] = sum_{j >= start[c]} w_j^2 z_j z_j^T

for ``z_j = [y_{j-1}, ..., y_{j-p}, x_j, y_j]``: ``YY (p+1, p+1, C)`` over the lag/y columns (local
index a = 0..p-1 is lag a+1, a = p is y) and ``YX (p+1, E, C)``. The exogenous x exogenous block does
not depend on the channel and is summed in numpy. Time-major order makes the innermost loop run
over channels with unit stride, which the compiler vectorises: this is what serves thousands of
channels at once. Real data only; complex channels use the numpy path of :mod:`.rls`.
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def gram_t(ext_t, x, w, start, p, want2):
    L, C = ext_t.shape
    N = L - p
    E = x.shape[1]
    ny = p + 1
    YY = np.zeros((ny, ny, C))
    YX = np.zeros((ny, E, C))
    if want2:
        YY2 = np.zeros((ny, ny, C))
        YX2 = np.zeros((ny, E, C))
    else:
        YY2 = np.zeros((1, 1, 1))
        YX2 = np.zeros((1, 1, 1))
    mask = np.ones(C)
    for j in range(N):
        wj = w[j]
        if wj == 0.0:
            continue
        w2 = wj * wj
        if j < p:
            for c in range(C):
                mask[c] = 1.0 if j >= start[c] else 0.0
        for a in range(ny):
            ra = p + j - 1 - a if a < p else p + j
            for b in range(a, ny):
                rb = p + j - 1 - b if b < p else p + j
                if j >= p:
                    if want2:
                        for c in range(C):
                            t = ext_t[ra, c] * ext_t[rb, c]
                            YY[a, b, c] += wj * t
                            YY2[a, b, c] += w2 * t
                    else:
                        for c in range(C):
                            YY[a, b, c] += wj * (ext_t[ra, c] * ext_t[rb, c])
                else:
                    for c in range(C):
                        t = mask[c] * ext_t[ra, c] * ext_t[rb, c]
                        YY[a, b, c] += wj * t
                        if want2:
                            YY2[a, b, c] += w2 * t
            for e in range(E):
                xe = wj * x[j, e]
                xe2 = w2 * x[j, e]
                if j >= p:
                    for c in range(C):
                        YX[a, e, c] += xe * ext_t[ra, c]
                    if want2:
                        for c in range(C):
                            YX2[a, e, c] += xe2 * ext_t[ra, c]
                else:
                    for c in range(C):
                        v = mask[c] * ext_t[ra, c]
                        YX[a, e, c] += xe * v
                        if want2:
                            YX2[a, e, c] += xe2 * v
    return YY, YX, YY2, YX2
