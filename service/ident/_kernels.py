"""Compiled inner loops of the windowed sufficient statistics (numba).

:func:`fused_gram` reads a window ``y (C, N)`` once, tile by tile: 128 channels at a time are
transposed into a small time-major buffer (lag samples carried from the previous window first)
that stays in cache, and accumulated with the innermost loop running over channels with unit
stride, which the compiler vectorises. It returns, per channel c, the blocks of

    R[c]  = sum_{j >= start[c]} w_j   z_j z_j^T        R2[c] = sum_{j >= start[c]} w_j^2 z_j z_j^T

for ``z_j = [y_{j-1}, ..., y_{j-p}, x_j, y_j]``: ``YY (p+1, p+1, C)`` over the lag/y columns
(local index a = 0..p-1 is lag a+1, a = p is y) and ``YX (p+1, E, C)``, plus the per-channel
screening statistics. :func:`assemble` adds the channel-independent exogenous block and lays the
blocks out as full matrices. Real data only; complex channels use the numpy path of :mod:`.rls`,
which computes the same sums with batched matrix products (the tests hold the two equal).
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def assemble(YY, YX, x, w, start, good, p):
    """Full Gram matrices ``R (C, m, m)`` in the column order [lag 1..p, exogenous, y] from the
    blocks of :func:`fused_gram` (upper triangles), plus the channel-independent exogenous block
    ``sum_j w_j x_j x_j^T`` over each channel's rows ``j >= start[c]``; bad channels are zero."""
    ny, _, C = YY.shape
    E = x.shape[1]
    N = x.shape[0]
    m = p + E + 1
    R = np.zeros((C, m, m))
    XX = np.zeros((E, E))
    XXh = np.zeros((E, E))
    for j in range(N):
        wj = w[j]
        if wj == 0.0:
            continue
        for a in range(E):
            for b in range(E):
                t = wj * x[j, a] * x[j, b]
                XX[a, b] += t
                if j < p:
                    XXh[a, b] += t
    pos = np.empty(ny, dtype=np.int64)
    for a in range(p):
        pos[a] = a
    pos[p] = m - 1
    for c in range(C):
        if not good[c]:
            continue
        for a in range(ny):
            for b in range(a, ny):
                v = YY[a, b, c]
                R[c, pos[a], pos[b]] = v
                R[c, pos[b], pos[a]] = v
            for e in range(E):
                v = YX[a, e, c]
                R[c, pos[a], p + e] = v
                R[c, p + e, pos[a]] = v
        h = start[c] > 0
        for a in range(E):
            for b in range(E):
                R[c, p + a, p + b] = XX[a, b] - XXh[a, b] if h else XX[a, b]
    return R


@njit(cache=True, nogil=True)
def fused_gram(y, tail, x, w, start, want2):
    """Gram blocks of one window, one pass over the samples (see the module docstring).

    y (C, N) window (any strides), tail (C, p) lag samples, x (N, E), w (N,) row weights,
    start (C,) first row per channel (p when there is no lag history). Non-finite samples count
    as 0 (their channels are flagged and dropped by the caller). Returns YY, YX, YY2, YX2 (the
    upper triangles of the YY blocks are filled) and per channel: all samples finite, the largest
    excursion from the first sample, the largest magnitude (the flat-line test).
    """
    C, N = y.shape
    p = tail.shape[1]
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
    finite = np.ones(C, dtype=np.bool_)
    span = np.zeros(C)
    scale = np.zeros(C)
    T = 128
    buf = np.empty((p + N, T))
    mask = np.ones(T)
    for c0 in range(0, C, T):
        c1 = min(C, c0 + T)
        nt = c1 - c0
        for i in range(nt):
            c = c0 + i
            for k in range(p):
                buf[k, i] = tail[c, k]
            f0 = 0.0
            if N:
                f0 = y[c, 0]
                if not np.isfinite(f0):
                    f0 = 0.0
            sp = 0.0
            sc = 0.0
            ok = True
            for j in range(N):
                v = y[c, j]
                if np.isfinite(v):
                    d = abs(v - f0)
                    if d > sp:
                        sp = d
                    a = abs(v)
                    if a > sc:
                        sc = a
                else:
                    ok = False
                    v = 0.0
                buf[p + j, i] = v
            finite[c] = ok
            span[c] = sp
            scale[c] = sc
        acc = np.zeros((ny, ny, nt))
        accx = np.zeros((ny, E, nt))
        acc2 = np.zeros((ny, ny, nt))
        accx2 = np.zeros((ny, E, nt))
        for j in range(N):
            wj = w[j]
            if wj == 0.0:
                continue
            w2 = wj * wj
            if j < p:
                for i in range(nt):
                    mask[i] = 1.0 if j >= start[c0 + i] else 0.0
            for a in range(ny):
                ra = p + j - 1 - a if a < p else p + j
                for b in range(a, ny):
                    rb = p + j - 1 - b if b < p else p + j
                    if j >= p:
                        if want2:
                            for i in range(nt):
                                t = buf[ra, i] * buf[rb, i]
                                acc[a, b, i] += wj * t
                                acc2[a, b, i] += w2 * t
                        else:
                            for i in range(nt):
                                acc[a, b, i] += wj * (buf[ra, i] * buf[rb, i])
                    else:
                        for i in range(nt):
                            t = mask[i] * buf[ra, i] * buf[rb, i]
                            acc[a, b, i] += wj * t
                            if want2:
                                acc2[a, b, i] += w2 * t
                for e in range(E):
                    xe = wj * x[j, e]
                    xe2 = w2 * x[j, e]
                    if j >= p:
                        for i in range(nt):
                            accx[a, e, i] += xe * buf[ra, i]
                        if want2:
                            for i in range(nt):
                                accx2[a, e, i] += xe2 * buf[ra, i]
                    else:
                        for i in range(nt):
                            v = mask[i] * buf[ra, i]
                            accx[a, e, i] += xe * v
                            if want2:
                                accx2[a, e, i] += xe2 * v
        for a in range(ny):
            for b in range(ny):
                for i in range(nt):
                    YY[a, b, c0 + i] = acc[a, b, i]
                    if want2:
                        YY2[a, b, c0 + i] = acc2[a, b, i]
            for e in range(E):
                for i in range(nt):
                    YX[a, e, c0 + i] = accx[a, e, i]
                    if want2:
                        YX2[a, e, c0 + i] = accx2[a, e, i]
    return YY, YX, YY2, YX2, finite, span, scale
