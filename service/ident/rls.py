"""Exponentially weighted recursive least squares for AR / ARX, as per-window sufficient statistics.

Model for one channel (``p`` lags, ``E`` exogenous regressors ``x_t``):

    y_t = sum_{k=1..p} phi_k y_{t-k} + sum_e theta_e x_{t,e} + e_t,   e_t white, variance sigma^2

The state holds the weighted Gram matrix of the augmented regressor ``z_t = [y_{t-1..t-p}, x_t, y_t]``

    R_n  = sum_{t<=n} lambda^(n-t)     z_t^* z_t^T      (lambda-weighted)
    R2_n = sum_{t<=n} lambda^(2(n-t))  z_t^* z_t^T      (lambda^2-weighted, for the sandwich)

A window of N samples updates ``R <- lambda^N R + sum_j lambda^(N-1-j) z_j^* z_j^T`` (and R2 with
lambda^2): exactly the exponentially weighted least-squares problem over the whole record, with no
per-sample covariance recursion to drift (textbook RLS loses symmetry/positivity by round-off; this
form cannot, and it vectorises over channels as batched matrix products).

Solving the statistics (normal equations, sandwich covariance): :mod:`service.ident.solve`.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["EwlsState", "new_state", "exogenous", "update", "update_stacked", "reset_channels"]


@dataclass
class EwlsState:
    """Sufficient statistics of C channels. Column order of R: lags 1..p, exogenous, y."""

    p: int                 # lags held (the maximum order)
    n_exo: int             # exogenous regressors
    lam: float
    R: np.ndarray          # (C, m, m), m = p + n_exo + 1
    R2: np.ndarray | None  # (C, m, m), None when lam == 1 (then R2 == R)
    sw: np.ndarray         # (C,) sum of weights
    sw2: np.ndarray        # (C,) sum of squared weights
    rows: np.ndarray       # (C,) int, regression rows accumulated since the last reset
    tail: np.ndarray       # (C, p) last p samples (lags for the next window)
    tail_ok: np.ndarray    # (C,) bool: tail continues into the next window
    extra: dict = field(default_factory=dict)

    @property
    def channels(self) -> int:
        return self.R.shape[0]


def new_state(channels: int, p: int, n_exo: int, lam: float, dtype=np.float64) -> EwlsState:
    """An empty state for ``channels`` channels (all statistics zero, no lag history)."""
    if not (0.0 < lam <= 1.0):
        raise ValueError(f"forgetting factor must be in (0, 1], got {lam}")
    if p < 0 or n_exo < 0:
        raise ValueError("order and exogenous count must be >= 0")
    m = p + n_exo + 1
    z = np.zeros((channels, m, m), dtype=dtype)
    return EwlsState(
        p=p, n_exo=n_exo, lam=float(lam), R=z, R2=None if lam == 1.0 else z.copy(),
        sw=np.zeros(channels), sw2=np.zeros(channels), rows=np.zeros(channels, dtype=np.int64),
        tail=np.zeros((channels, p), dtype=dtype), tail_ok=np.zeros(channels, dtype=bool),
    )


def reset_channels(state: EwlsState, which: np.ndarray) -> None:
    """Forget everything for the channels selected by the boolean mask ``which`` (in place)."""
    which = np.asarray(which, bool)
    state.R[which] = 0
    if state.R2 is not None:
        state.R2[which] = 0
    state.sw[which] = 0
    state.sw2[which] = 0
    state.rows[which] = 0
    state.tail[which] = 0
    state.tail_ok[which] = False


def exogenous(angle: np.ndarray | None, n: int, harmonics: int, intercept: bool,
              lags: int = 0, angle_before: np.ndarray | None = None) -> np.ndarray:
    """Exogenous regressors ``(n, E)``: ``[1]`` if intercept, then for j = 0..lags and k = 1..K
    ``cos(k angle_{t-j}), sin(k angle_{t-j})`` (j-outer order). angle [rad] per sample (required when
    harmonics > 0); angle_before: the ``lags`` angles preceding the window (default: extrapolated
    back at the speed of the first two samples).

    lags = 0 is the input model ``A(q) y = sum_k (a_k cos + b_k sin)(k angle_t) + e`` (unbalance as a
    force through the same dynamics). lags = p also makes an *additive* harmonic (runout) exact
    during speed changes: ``A(q) [c cos(k angle_t + d)]`` is a fixed combination of the lagged
    cos/sin terms, while with lags = 0 its coefficients would drift with the speed."""
    cols = []
    if intercept:
        cols.append(np.ones(n))
    if harmonics > 0:
        if angle is None:
            raise ValueError("harmonic regressors need the shaft angle")
        a = np.asarray(angle, float)
        if lags:
            if angle_before is None or len(angle_before) != lags:
                step = np.unwrap(a[:2])[1] - a[0] if a.size >= 2 else 0.0
                angle_before = a[0] - step * np.arange(lags, 0, -1)
            a = np.concatenate([np.asarray(angle_before, float), a])
        for j in range(lags + 1):
            aj = a[lags - j:lags - j + n]
            for k in range(1, harmonics + 1):
                cols.append(np.cos(k * aj))
                cols.append(np.sin(k * aj))
    if not cols:
        return np.zeros((n, 0))
    return np.stack(cols, axis=1)


def _window_weights(lam: float, N: int) -> np.ndarray:
    """Row weights ``w_j = lam^(N-1-j)`` of an N-sample window (read-only, cached: the worker's
    windows all have one length)."""
    key = (lam, N)
    w = _WEIGHTS.get(key)
    if w is None:
        w = lam ** np.arange(N - 1, -1, -1, dtype=float) if lam != 1.0 else np.ones(N)
        w.flags.writeable = False
        if len(_WEIGHTS) > 64:
            _WEIGHTS.clear()
        _WEIGHTS[key] = w
    return w


_WEIGHTS: dict = {}


def update(state: EwlsState, y: np.ndarray, x: np.ndarray, good: np.ndarray | None = None,
           row_ok: np.ndarray | None = None, use_kernel: bool = True,
           screen=None) -> np.ndarray:
    """Add one window to the state, in place.

    y: ``(C, N)`` samples (real or complex, as the state), x: ``(N, E)`` exogenous regressors shared
    by all channels, good: ``(C,)`` channels to update (others are left untouched except that their
    lag history is broken), row_ok: ``(N,)`` rows to use (e.g. where the shaft angle is known),
    use_kernel: the compiled one-pass loop (real data) instead of batched matrix products (the two
    agree to round-off; the numpy path is the reference and serves complex data), screen:
    optional ``screen(finite, span, scale) -> good`` applied to per-channel window statistics (all
    samples finite, largest excursion from the first sample, largest magnitude) that the kernel
    path computes in the same pass; channels it rejects are not updated.
    Returns the mask of channels that were updated.
    """
    C, N = y.shape
    p, E = state.p, state.n_exo
    if x.shape != (N, E):
        raise ValueError(f"exogenous regressors must be ({N}, {E}), got {x.shape}")
    good = np.ones(C, bool) if good is None else np.asarray(good, bool)
    lam = state.lam
    fast = use_kernel and not np.iscomplexobj(y) and not np.iscomplexobj(state.R)
    # rows j of the window: w_j = lam^(N-1-j); masked rows (no lag history, unknown angle) get 0
    w = _window_weights(lam, N)
    if row_ok is not None:
        w = w * np.asarray(row_ok, bool)
    if fast:
        return _update_kernel(state, y, np.ascontiguousarray(x, dtype=float)[:, :, None], w, C, good, screen)
    if screen is not None:
        fin = np.isfinite(y).all(axis=1)
        with np.errstate(invalid="ignore", over="ignore"):
            yz = np.where(np.isfinite(y), y, 0)
            span = np.abs(yz - yz[:, :1]).max(axis=1) if N else np.zeros(C)
            scale = np.abs(yz).max(axis=1) if N else np.zeros(C)
        good = good & screen(fin, span, scale)
    yy = np.where(good[:, None], y, 0).astype(state.R.dtype, copy=False)
    ext = np.concatenate([state.tail, yy], axis=1)           # (C, p + N)
    head = ~state.tail_ok & good                                  # channels without lag history

    def channel_weights():
        cw = np.broadcast_to(w, (C, N)).copy()
        if p > 0 and head.any():
            cw[head, :p] = 0.0
        cw[~good] = 0.0
        return cw

    def gram(weight):
        # offset o = 0..p of the sliding view is lag p - o; the last (o = p) is y_t itself
        Y = np.lib.stride_tricks.sliding_window_view(ext, N, axis=1)  # (C, p+1, N) view, no copy
        sq = np.sqrt(weight) if weight is not None else None
        Ys = Y * sq[:, None, :]
        YY = np.conj(Ys) @ np.swapaxes(Ys, 1, 2)                    # (C, p+1, p+1)
        if E:
            Xs = x[None, :, :] * sq[:, :, None]                   # (C, N, E)
            YX = np.conj(Ys) @ Xs                                 # (C, p+1, E)
            XX = np.swapaxes(Xs, 1, 2) @ Xs                       # (C, E, E)
        else:
            YX = np.zeros((C, p + 1, 0), dtype=YY.dtype)
            XX = np.zeros((C, 0, 0))
        return YY, YX, XX

    def assemble(YY, YX, XX):
        # reorder to [lag 1..p, exo, y]
        m = p + E + 1
        out = np.empty((C, m, m), dtype=state.R.dtype)
        lag_idx = np.r_[np.arange(p - 1, -1, -1), p]  # offsets for lag1..lagp, then y
        L = YY[:, lag_idx][:, :, lag_idx]
        out[:, :p, :p] = L[:, :p, :p]
        out[:, :p, m - 1] = L[:, :p, p]
        out[:, m - 1, :p] = L[:, p, :p]
        out[:, m - 1, m - 1] = L[:, p, p]
        if E:
            YXr = YX[:, lag_idx]
            out[:, :p, p:p + E] = YXr[:, :p]
            out[:, m - 1, p:p + E] = YXr[:, p]
            out[:, p:p + E, :p] = np.conj(np.swapaxes(YXr[:, :p], 1, 2))
            out[:, p:p + E, m - 1] = np.conj(YXr[:, p])
            out[:, p:p + E, p:p + E] = XX
        return out

    cw = channel_weights()
    Rw = assemble(*gram(cw))
    R2w = assemble(*gram(cw * cw)) if state.R2 is not None else None
    return _accumulate(state, y, w, good, head, Rw, R2w)


def update_stacked(state: EwlsState, y: np.ndarray, xt: np.ndarray, channels: int,
                   screen=None) -> np.ndarray:
    """:func:`update` for W windows of ``channels`` channels each, with their own regressors, in one
    compiled pass (the worker's batch of points): the same numbers as W calls of update.

    state: the W windows' states stacked (``W * channels`` channels, window k owning channels
    ``k*channels .. (k+1)*channels - 1``), updated in place; y: ``(W * channels, N)`` real samples;
    xt: ``(N, E, W)`` window k's exogenous regressors ``x (N, E)`` in ``xt[:, :, k]``; every row used
    (no row_ok: windows with unknown angle rows go through update). Returns the updated channels.
    """
    G, N = y.shape
    if channels < 1 or G % channels or xt.shape != (N, state.n_exo, G // channels):
        raise ValueError(f"update_stacked: y {y.shape} and xt {xt.shape} do not fit {channels} channels per window")
    if np.iscomplexobj(y) or np.iscomplexobj(state.R):
        raise ValueError("update_stacked: real data only")
    return _update_kernel(state, y, xt, _window_weights(state.lam, N), channels, np.ones(G, bool), screen)


def _update_kernel(state, y, xt, w, C, good, screen):
    """The compiled path of :func:`update` / :func:`update_stacked` (see those)."""
    from service.ident._kernels import gram_many

    p = state.p
    start = np.where(state.tail_ok, 0, p).astype(np.int64)
    Rw, R2w, fin, span, scale = gram_many(
        y if y.dtype == np.float64 else y.astype(np.float64), np.ascontiguousarray(state.tail),
        np.ascontiguousarray(xt, dtype=float), w, start, C, state.R2 is not None)
    good = good & (screen(fin, span, scale) if screen is not None else fin)
    if not good.all():
        Rw[~good] = 0.0
        if state.R2 is not None:
            R2w[~good] = 0.0
    head = ~state.tail_ok & good
    return _accumulate(state, y, w, good, head, Rw, R2w if state.R2 is not None else None)


def _accumulate(state, y, w, good, head, Rw, R2w):
    """``R <- lam^N R + Rw`` (R2 with lam^2N), weight sums, row counts and lag tail for the updated
    channels ``good`` (``head``: those starting without lag history); returns good less the
    channels whose statistics overflowed (those are reset)."""
    N = y.shape[1]
    p, lam = state.p, state.lam
    dec = np.where(good, lam ** N, 1.0)
    with np.errstate(over="ignore", invalid="ignore"):
        state.R *= dec[:, None, None]
        state.R += Rw
        if state.R2 is not None:
            state.R2 *= (dec**2)[:, None, None]
            state.R2 += R2w
    hp = min(p, N)
    w_all, w_head = w.sum(), w[:hp].sum()
    w2_all, w2_head = (w * w).sum(), (w[:hp] ** 2).sum()
    n_all, n_head = int((w > 0).sum()), int((w[:hp] > 0).sum())
    state.sw = state.sw * dec + np.where(good, w_all - head * w_head, 0.0)
    state.sw2 = state.sw2 * dec**2 + np.where(good, w2_all - head * w2_head, 0.0)
    state.rows = state.rows + np.where(good, n_all - head * n_head, 0)
    if p > 0:
        if N >= p:
            last = y[:, N - p:]
        else:
            last = np.concatenate([state.tail, y], axis=1)[:, -p:]
        state.tail = np.where(good[:, None], last, state.tail)
    # a window that was skipped breaks the lag history; a too-short window continues it only
    # when the tail was already valid
    state.tail_ok = good & (state.tail_ok | (N >= p))
    # samples so large that their products overflow would poison the statistics for good
    blown = good & ~np.isfinite(state.R).all(axis=(1, 2))
    if blown.any():
        reset_channels(state, blown)
        good = good & ~blown
    return good
