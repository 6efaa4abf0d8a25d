"""Compiled inner loop of the windowed sufficient statistics (numba).

:func:`gram_many` reads windows ``y (W*C, N)`` (W windows of C channels) once, tile by tile: 128
channels at a time are transposed into a small time-major buffer (lag samples carried from the
previous window first) that stays in cache, and accumulated with the innermost loop running over
channels with unit stride, which the compiler vectorises. It returns, per channel c of window k,

    R[c]  = sum_{j >= start[c]} w_j   z_j z_j^T        R2[c] = sum_{j >= start[c]} w_j^2 z_j z_j^T

for ``z_j = [y_{j-1}, ..., y_{j-p}, x_{k,j}, y_j]`` in the column order [lag 1..p, exogenous, y],
plus the per-channel screening statistics. One window (W = 1) is :func:`service.ident.rls.update`;
many are :func:`service.ident.rls.update_stacked`. Real data only; complex channels use the numpy
path of :mod:`.rls`, which computes the same sums with batched matrix products (the tests hold the
two equal).
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, inline="always")
def _add_exogenous_row(XX, XX2, xt, j, wj, want2):
    """``XX[:, :, k] += w_j x_{k,j} x_{k,j}^T`` for every window k of ``xt (N, E, W)``, and
    ``XX2`` likewise with ``w_j^2`` if want2: one row's terms of the exogenous block, window
    innermost (unit stride, vectorised). Inlined, so gram_many runs the loops it ran before."""
    E = xt.shape[1]
    W = xt.shape[2]
    w2 = wj * wj
    for a in range(E):
        for b in range(E):
            for k in range(W):
                XX[a, b, k] += wj * xt[j, a, k] * xt[j, b, k]
            if want2:
                for k in range(W):
                    XX2[a, b, k] += w2 * xt[j, a, k] * xt[j, b, k]


@njit(cache=True, nogil=True)
def gram_many(y, tail, xt, w, start, C, want2):
    """Gram matrices of W windows in one pass (see the module docstring).

    y (W*C, N) the channels of W windows, window k owning rows k*C .. k*C+C-1 (any strides); tail
    (W*C, p) lag samples; xt (N, E, W) each window's exogenous regressors (time-major, window
    innermost, so that the exogenous block vectorises over windows); w (N,) row weights shared by
    all windows; start (W*C,) first row per channel (p without lag history). Non-finite samples
    count as 0 (their channels are flagged and dropped by the caller). Returns the full Gram
    matrices ``R, R2 (W*C, m, m)`` (R2 a (1, 1, 1) dummy unless want2) of every channel, and per
    channel: all samples finite, the largest excursion from the first sample, the largest
    magnitude (the flat-line test). A channel's sums do not depend on the other windows of the
    call: each is formed over the same products in the same order whatever W is, so stacking
    windows gives the same numbers as one window per call, not just close ones.
    """
    G, N = y.shape
    p = tail.shape[1]
    E = xt.shape[1]
    W = xt.shape[2]
    ny = p + 1
    m = p + E + 1
    R = np.zeros((G, m, m))
    R2 = np.zeros((G, m, m)) if want2 else np.zeros((1, 1, 1))
    finite = np.ones(G, dtype=np.bool_)
    span = np.zeros(G)
    scale = np.zeros(G)
    # exogenous block per window: sum_j w_j x_j x_j^T, and over the first p rows (no lag history)
    XX = np.zeros((E, E, W))
    XXh = np.zeros((E, E, W))
    XX2 = np.zeros((E, E, W))
    XXh2 = np.zeros((E, E, W))
    for j in range(N):
        wj = w[j]
        if wj == 0.0:
            continue
        _add_exogenous_row(XX, XX2, xt, j, wj, want2)
        if j < p:   # the same terms again, over the rows a channel without lag history skips
            _add_exogenous_row(XXh, XXh2, xt, j, wj, want2)
    pos = np.empty(ny, dtype=np.int64)
    for a in range(p):
        pos[a] = a
    pos[p] = m - 1
    T = 128
    buf = np.empty((p + N, T))
    mask = np.ones(T)
    xb = np.empty((E, T))
    win = np.empty(T, dtype=np.int64)
    for c0 in range(0, G, T):
        c1 = min(G, c0 + T)
        nt = c1 - c0
        for i in range(nt):
            c = c0 + i
            win[i] = c // C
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
            for e in range(E):
                for i in range(nt):
                    xb[e, i] = xt[j, e, win[i]]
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
                    if j >= p:
                        for i in range(nt):
                            accx[a, e, i] += (wj * xb[e, i]) * buf[ra, i]
                        if want2:
                            for i in range(nt):
                                accx2[a, e, i] += (w2 * xb[e, i]) * buf[ra, i]
                    else:
                        for i in range(nt):
                            v = mask[i] * buf[ra, i]
                            accx[a, e, i] += (wj * xb[e, i]) * v
                            if want2:
                                accx2[a, e, i] += (w2 * xb[e, i]) * v
        for i in range(nt):
            c = c0 + i
            k = win[i]
            h = start[c] > 0
            for a in range(ny):
                for b in range(a, ny):
                    v = acc[a, b, i]
                    R[c, pos[a], pos[b]] = v
                    R[c, pos[b], pos[a]] = v
                    if want2:
                        v = acc2[a, b, i]
                        R2[c, pos[a], pos[b]] = v
                        R2[c, pos[b], pos[a]] = v
                for e in range(E):
                    v = accx[a, e, i]
                    R[c, pos[a], p + e] = v
                    R[c, p + e, pos[a]] = v
                    if want2:
                        v = accx2[a, e, i]
                        R2[c, pos[a], p + e] = v
                        R2[c, p + e, pos[a]] = v
            for a in range(E):
                for b in range(E):
                    R[c, p + a, p + b] = XX[a, b, k] - XXh[a, b, k] if h else XX[a, b, k]
                    if want2:
                        R2[c, p + a, p + b] = XX2[a, b, k] - XXh2[a, b, k] if h else XX2[a, b, k]
    return R, R2, finite, span, scale


@njit(cache=True, nogil=True)
def unwrapped_turn(a):
    """``u[-1] - u[0]`` of ``u = np.unwrap(a[k])`` [rad] for each row of the finite angles
    ``a (W, N)``, N >= 2, formed as numpy forms it: the wrapped differences ``dd`` corrected by
    ``mod(dd + pi, 2 pi) - pi - dd`` where ``|dd| >= pi`` (``+pi`` where that lands on ``-pi`` with
    dd > 0), the corrections summed in order (np.cumsum), ``u[-1] = a[-1] + sum``. fmod is exact and
    the rest are the same IEEE operations in the same order: the same numbers as np.unwrap."""
    W, N = a.shape
    period = 2 * np.pi
    hi = period / 2
    lo = -hi
    out = np.empty(W)
    for k in range(W):
        acc = 0.0
        first = True
        for j in range(N - 1):
            dd = a[k, j + 1] - a[k, j]
            c = 0.0
            if not abs(dd) < hi:
                m = np.fmod(dd - lo, period)   # numpy's float mod: fmod (exact), shifted into [0, period)
                if m != 0.0:
                    if m < 0.0:
                        m += period
                else:
                    m = 0.0
                dm = m + lo
                if dm == lo and dd > 0:
                    dm = hi
                c = dm - dd
            acc = c if first else acc + c
            first = False
        out[k] = (a[k, N - 1] + acc) - a[k, 0]
    return out
