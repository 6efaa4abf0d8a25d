"""`identify_window`: one window of C channels in, one :class:`ChannelEstimate` per channel out.

The per-window entry point of the worker and of the edge-side identifier. It screens the window
(non-finite samples, flat line, too short), adds it to the channels' exponentially weighted
sufficient statistics (:mod:`service.ident.rls`), solves AR(p) or ARX(p, K), chooses the order
when asked (:mod:`service.ident.order`), turns coefficients into poles with covariance
(:mod:`service.ident.poles`) and tracks them across windows (:mod:`service.ident.tracking`).

Reported poles: the complex poles with ``Im z > 0`` of a real channel (one per conjugate pair;
each pair is one vibration mode). Real poles are not modes (no oscillation: a drift, a DC offset,
coloured noise); they are kept in ``ChannelEstimate.real_poles`` for inspection, never in ``poles``.
For a complex channel (``x + j y``) every complex pole is reported: ``Im z > 0`` is forward whirl,
``Im z < 0`` backward whirl (``f_hz`` stays ``|s| / 2 pi >= 0``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from schemas.poles import Pole
from service.ident import poles as pm
from service.ident import rls

__all__ = ["IdentConfig", "ChannelEstimate", "identify_window", "identify_arrays", "WindowArrays", "IdentState"]


@dataclass(frozen=True)
class IdentConfig:
    order: int | str = 2          # int p, or "auto"
    harmonics: int = 0            # K for ARX cos/sin(k*angle) regressors, 0 = plain AR
    forgetting: float = 1.0       # lambda, state decays by lambda**N per N-sample window
    sigma: float = 3.0            # ellipse size in standard deviations
    reset_on_transient: bool = False
    # additions (optional, defaults keep the contract above)
    intercept: bool = True        # constant regressor: a DC offset (probe gap) must not bias poles
    max_order: int = 16           # upper order for order="auto"
    criterion: str = "mdl"        # "aic" | "mdl" | "aicc" for order="auto"
    track: bool = True            # stable mode ids across windows (Mahalanobis assignment)
    harmonic_tol: float = 0.02    # relative tolerance of |f - k f_rot| for the harmonic flag
    harmonic_lags: int = 0        # also cos/sin(k angle_{t-j}), j = 1..L: additive 1X (runout)
                                  # stays exact while the speed changes (see rls.exogenous)

    def __post_init__(self):
        if isinstance(self.order, str):
            if self.order != "auto":
                raise ValueError(f"order must be an int >= 1 or 'auto', got {self.order!r}")
        elif int(self.order) < 1:
            raise ValueError(f"order must be >= 1, got {self.order}")
        if self.harmonics < 0:
            raise ValueError("harmonics must be >= 0")
        if self.harmonic_lags < 0:
            raise ValueError("harmonic_lags must be >= 0")
        if not 0.0 < self.forgetting <= 1.0:
            raise ValueError(f"forgetting must be in (0, 1], got {self.forgetting}")
        if not self.sigma > 0:
            raise ValueError("sigma must be > 0")
        if self.criterion not in ("aic", "mdl", "aicc"):
            raise ValueError(f"criterion must be aic, mdl or aicc, got {self.criterion!r}")

    @property
    def lags(self) -> int:
        return self.max_order if self.order == "auto" else int(self.order)


@dataclass
class ChannelEstimate:
    ok: bool
    reason: str | None
    order: int
    poles: list[Pole]
    # additions
    real_poles: list[complex] = field(default_factory=list)
    stable: list[bool] | None = None      # order="auto": per pole, found again at orders q+1, q+2
    sigma2: float = float("nan")          # residual variance [m^2]
    speed_rpm: float = float("nan")       # running speed from the angle, nan without angle
    theta: np.ndarray | None = None       # [phi_1..phi_p, exogenous] coefficients


@dataclass
class IdentState:
    """Opaque per-channel-set state carried from window to window."""

    config: IdentConfig
    fs: float
    channels: int
    complex_: bool
    ewls: rls.EwlsState
    trackers: list
    windows: int = 0
    angle_tail: np.ndarray | None = None   # last harmonic_lags angles (lagged harmonic regressors)

    def matches(self, config: IdentConfig, fs: float, channels: int, is_complex: bool) -> bool:
        return ((self.config is config or self.config == config) and self.fs == fs and self.channels == channels
                and self.complex_ == is_complex)


def _new_state(config: IdentConfig, fs: float, C: int, is_complex: bool) -> IdentState:
    from service.ident.tracking import ModeTracker

    n_exo = int(config.intercept) + 2 * config.harmonics * (config.harmonic_lags + 1)
    st = rls.new_state(C, config.lags, n_exo, config.forgetting,
                       dtype=np.complex128 if is_complex else np.float64)
    return IdentState(config=config, fs=fs, channels=C, complex_=is_complex, ewls=st,
                      trackers=[ModeTracker() for _ in range(C)])


def _screen(y: np.ndarray, finite=None, span=None, scale=None) -> tuple[np.ndarray, list]:
    """Per-channel window checks: (good mask, reasons). Not good: any non-finite sample, or a flat
    line (no sample departs from the first by more than 1e-12 of the largest magnitude).
    finite/span/scale may come precomputed from the fused kernel."""
    C, N = y.shape
    reasons: list = [None] * C
    if finite is None:
        finite = np.isfinite(y).all(axis=1)
        with np.errstate(invalid="ignore", over="ignore"):
            yz = np.where(np.isfinite(y), y, 0)
            span = np.abs(yz - yz[:, :1]).max(axis=1) if N else np.zeros(C)
            scale = np.abs(yz).max(axis=1) if N else np.zeros(C)
    flat = finite & ~(span > 1e-12 * np.maximum(scale, 1e-300))
    for c in np.flatnonzero(~finite | flat).tolist():
        if not finite[c]:
            reasons[c] = "non-finite samples (nan/inf) in window"
        elif flat[c]:
            reasons[c] = "flat line: constant signal"
    return finite & ~flat, reasons


def _rotating(angle: np.ndarray) -> bool:
    """True when the angle advances by at least a quarter turn over the window."""
    idx = np.flatnonzero(np.isfinite(angle))
    if idx.size < 2:
        return False
    ua = np.unwrap(angle[idx])
    return bool(abs(ua[-1] - ua[0]) >= np.pi / 2)


def _speed_rpm(angle: np.ndarray | None, fs: float) -> float:
    """Mean speed [rpm] over the window; the angle may be cumulative or wrapped to 2 pi."""
    if angle is None:
        return float("nan")
    a = np.asarray(angle, float)
    idx = np.flatnonzero(np.isfinite(a))
    if idx.size < 2:
        return float("nan")
    ua = np.unwrap(a[idx])
    return float((ua[-1] - ua[0]) / ((idx[-1] - idx[0]) / fs) / (2 * np.pi) * 60.0)


def _begin(y, fs, angle, config, state, transient_start=False, contiguous=True, restart=False):  # noqa: ANN001, ANN202
    """The checked window ``y (C, N)`` (float64 or complex128), angle (float or None) and the state
    it continues (a fresh one when ``state`` is None or belongs to another channel set or
    configuration), with the resets that transient_start / restart / contiguous ask for.
    Raises ValueError for malformed arguments."""
    y = np.asarray(y)
    if y.ndim == 1:
        y = y[None, :]
    if y.ndim != 2:
        raise ValueError(f"y must be (channels, samples), got shape {y.shape}")
    if not (np.isfinite(fs) and fs > 0):
        raise ValueError(f"fs must be a positive number, got {fs}")
    C, N = y.shape
    is_complex = np.iscomplexobj(y)
    y = y.astype(np.complex128 if is_complex else np.float64, copy=False)
    if angle is not None:
        angle = np.asarray(angle, float)
        if angle.shape != (N,):
            raise ValueError(f"angle must have shape ({N},), got {angle.shape}")
    if state is not None and not isinstance(state, IdentState):
        raise ValueError("state must be the object returned by a previous identify_window call")
    if state is None or not state.matches(config, fs, C, is_complex):
        # a state of another channel set / configuration cannot continue: start afresh (a worker
        # whose point changed its channel list must not fail on it)
        st = _new_state(config, fs, C, is_complex)
    else:
        st = state
    if transient_start and config.reset_on_transient:
        rls.reset_channels(st.ewls, np.ones(C, bool))
        for tr in st.trackers:
            tr.reset()
    if restart:
        rls.reset_channels(st.ewls, np.ones(C, bool))
    if not contiguous:
        st.ewls.tail_ok[:] = False
    return y, angle, st


def _regressors(angle, N, fs, cfg, st, contiguous=True, restart=False):  # noqa: ANN001, ANN202
    """(speed [rpm], exogenous regressors x (N, E), rows to use or None) of one window; keeps the
    state's angle tail (lagged harmonic regressors)."""
    speed = _speed_rpm(angle, fs)
    if angle is not None and not _rotating(angle):
        angle = None   # a stopped shaft (the edge sends angle 0): no harmonic regressors this window
    row_ok = None
    L = cfg.harmonic_lags
    if cfg.harmonics > 0 and angle is not None:
        before = st.angle_tail if (L and contiguous and not restart and st.angle_tail is not None) else None
        if L:
            head_ok = np.isfinite(before) if before is not None else np.full(L, bool(np.isfinite(angle[:1]).all()))
            ext_ok = np.concatenate([head_ok, np.isfinite(angle)])
            a_ok = np.ones(N, bool)
            for j in range(L + 1):   # row t needs angle_{t-j} for every lag j
                a_ok &= ext_ok[L - j:L - j + N]
        else:
            a_ok = np.isfinite(angle)
        row_ok = a_ok if not a_ok.all() else None
        x = rls.exogenous(np.where(np.isfinite(angle), angle, 0.0), N, cfg.harmonics, cfg.intercept,
                          lags=L, angle_before=None if before is None else np.where(np.isfinite(before), before, 0.0))
        x = np.where(np.isfinite(x), x, 0.0)
        if L:
            prev = before if before is not None else np.full(L, np.nan)
            st.angle_tail = np.concatenate([prev, angle])[-L:]
    else:
        st.angle_tail = None
        # no angle: harmonic columns are zero in this window; they stay identifiable only through
        # earlier windows of the state, otherwise solve() leaves them out (plain AR)
        x = np.zeros((N, st.ewls.n_exo))
        if cfg.intercept:
            x[:, 0] = 1.0
    return speed, x, row_ok


def _screener(y, reasons):  # noqa: ANN001, ANN202
    """The ``screen`` callback of :func:`service.ident.rls.update`: :func:`_screen`, its reasons
    written into ``reasons``."""
    def screen(fin, span, scale):  # noqa: ANN001, ANN202
        g, r = _screen(y, fin, span, scale)
        reasons[:] = r
        return g
    return screen


def _overflowed(reasons, good) -> None:  # noqa: ANN001
    for c in np.flatnonzero(~good):
        if reasons[c] is None:
            reasons[c] = "samples too large: statistics overflowed, channel state reset"


def _update_window(y, fs, angle, cfg, st, contiguous=True, restart=False):  # noqa: ANN001, ANN202
    """Add the window to the state's statistics: (reasons, updated channels, speed [rpm])."""
    reasons: list = [None] * st.channels
    speed, x, row_ok = _regressors(angle, y.shape[1], fs, cfg, st, contiguous, restart)
    good = rls.update(st.ewls, y, x, row_ok=row_ok, screen=_screener(y, reasons))
    _overflowed(reasons, good)
    st.windows += 1
    return reasons, good, speed


@dataclass
class WindowArrays:
    """Array form of one window's result for C channels (``r`` = roots per channel = order).

    Entries of channels that are not ok are nan. Pole arrays hold all roots of the chosen order,
    including real ones and the lower conjugate of each pair; ``report`` marks those that are modes.
    With order="auto" channels may differ in order; arrays are padded with nan to the largest.
    """

    ok: np.ndarray          # (C,) bool
    reason: list            # (C,) str | None
    order: np.ndarray       # (C,) int
    z: np.ndarray           # (C, r) complex
    cov_z: np.ndarray       # (C, r, 2, 2)
    f_hz: np.ndarray        # (C, r)
    zeta: np.ndarray        # (C, r)
    cov_fz: np.ndarray      # (C, r, 2, 2)
    report: np.ndarray      # (C, r) bool: physical modes (Im z > 0 for real channels)
    theta: np.ndarray       # (C, n) [phi_1..phi_p, exogenous]
    cov_theta: np.ndarray   # (C, n, n)
    sigma2: np.ndarray      # (C,) residual variance [m^2]
    speed_rpm: float
    stable: np.ndarray | None = None   # (C, r) bool, order="auto" only: pole also at orders q+1, q+2


def identify_arrays(y: np.ndarray, fs: float, *, angle: np.ndarray | None = None,
                    config: IdentConfig = IdentConfig(), state: object | None = None,
                    transient_start: bool = False, contiguous: bool = True, restart: bool = False
                    ) -> tuple[WindowArrays, "IdentState"]:
    """:func:`identify_window` without building Pole objects or tracking modes: the vectorised
    core (statistics update, solve, roots, covariances) for throughput-bound callers."""
    y, angle, st = _begin(y, fs, angle, config, state, transient_start, contiguous, restart)
    cfg = config
    C = st.channels
    n_exo = st.ewls.n_exo
    is_complex = st.complex_
    reasons, good, speed = _update_window(y, fs, angle, cfg, st, contiguous, restart)

    # lagged harmonic regressors are collinear at constant speed: a tiny ridge on that block
    ridge = 1e-9 if (cfg.harmonic_lags and cfg.harmonics) else 0.0
    if cfg.order == "auto":
        from service.ident.order import select_order

        orders, _ = select_order(st.ewls, cfg.criterion, max_order=cfg.max_order, exo_ridge=ridge)
    else:
        orders = np.full(C, int(cfg.order))
    r = int(orders.max()) if C else 0
    n_par = r + n_exo
    res = WindowArrays(
        ok=np.zeros(C, bool), reason=list(reasons), order=orders.astype(int),
        z=np.full((C, r), np.nan + 0j), cov_z=np.full((C, r, 2, 2), np.nan),
        f_hz=np.full((C, r), np.nan), zeta=np.full((C, r), np.nan),
        cov_fz=np.full((C, r, 2, 2), np.nan), report=np.zeros((C, r), bool),
        theta=np.full((C, n_par), np.nan, dtype=y.dtype), cov_theta=np.full((C, n_par, n_par), np.nan, dtype=y.dtype),
        sigma2=np.full(C, np.nan), speed_rpm=speed,
    )
    single = cfg.order != "auto"
    for q in np.unique(orders):
        q = int(q)
        sel = np.flatnonzero(orders == q) if not single else slice(None)
        sol = _solve(st.ewls, q, ridge)
        okq = sol.ok[sel] & good[sel]
        z, cz, f, zeta, cfz = _pole_arrays(sol.theta[sel], sol.cov[sel], okq, q, fs)
        res.z[sel, :q], res.cov_z[sel, :q], res.f_hz[sel, :q], res.zeta[sel, :q] = z, cz, f, zeta
        res.cov_fz[sel, :q] = cfz
        res.report[sel, :q] = ((z.imag != 0) if is_complex else (z.imag > 0)) & okq[:, None]
        if single:   # one order for all channels: the solution arrays are the result
            res.theta, res.cov_theta, res.sigma2 = sol.theta, sol.cov, sol.sigma2
        else:
            ix = np.r_[np.arange(q), np.arange(r, r + n_exo)].astype(int)
            res.theta[np.ix_(sel, ix)] = sol.theta[sel]
            res.cov_theta[np.ix_(sel, ix, ix)] = sol.cov[sel]
            res.sigma2[sel] = sol.sigma2[sel]
        res.ok[sel] = okq
        if cfg.order == "auto":
            if res.stable is None:
                res.stable = np.zeros((C, r), bool)
            res.stable[sel, :q] = _stability(st.ewls, sel, q, z, fs, ridge=ridge)
        for c in np.flatnonzero(good & ~sol.ok):
            if single or orders[c] == q:
                res.reason[c] = sol.reason[c]
    return res, st


def _pole_arrays(theta, cov, okq, q, fs):  # noqa: ANN001, ANN202
    """AR roots ``z (C, q)``, their covariance ``(C, q, 2, 2)``, f [Hz], zeta and the (f, zeta)
    covariance from the solved coefficients ``theta (C, n)`` / ``cov (C, n, n)`` of the channels
    ``okq`` (the others nan)."""
    phi = np.where(okq[:, None], theta[:, :q], 0)
    cphi = np.where(okq[:, None, None], cov[:, :q, :q], 0)
    z = pm.ar_roots(phi)
    cz = pm.root_covariance(z, phi, cphi)
    f, zeta = pm.z_to_fzeta(z, fs)
    cfz = pm.fzeta_covariance(z, cz, fs)
    nanc = ~okq
    z[nanc] = np.nan
    for a in (cz, f, zeta, cfz):
        a[nanc] = np.nan
    return z, cz, f, zeta, cfz


def _solve(ew, q, ridge):
    """rls.solve; channels found singular are solved again with the exogenous ridge (lagged
    harmonics at constant speed), so the ridge never touches a well-posed problem."""
    sol = rls.solve(ew, order=q)
    if ridge:
        redo = np.array([not o and r is not None and r.startswith("singular")
                         for o, r in zip(sol.ok, sol.reason)])
        if redo.any():
            s2 = rls.solve(ew, order=q, exo_ridge=ridge)
            for name in ("theta", "cov", "sigma2", "dof", "ok"):
                getattr(sol, name)[redo] = getattr(s2, name)[redo]
            for c in np.flatnonzero(redo):
                sol.reason[c] = s2.reason[c]
    return sol


def _stability(ew, sel, q, z, fs, need=2, ridge=0.0):
    """Stabilisation check for the chosen order q: which of its roots reappear at orders q+1 and
    q+2 of the same statistics (1 % in f, 5 % in zeta; :func:`service.ident.order.stable_poles`).
    A physical pole survives over-ordering; a noise pole moves. Orders above the state's maximum
    are not available: then only those that are (none: all False)."""
    from service.ident.order import stable_poles

    higher = []
    for qq in range(q + 1, min(q + need, ew.p) + 1):
        sol = _solve(ew, qq, ridge)
        phi = np.where(np.isfinite(sol.theta[sel, :qq]), sol.theta[sel, :qq], 0)
        higher.append(pm.ar_roots(phi))
    out = np.zeros(z.shape, bool)
    if not higher:
        return out
    for i in range(len(sel)):
        seq = [h[i] for h in reversed(higher)] + [z[i]]
        out[i] = stable_poles(seq, fs, need=len(higher))[-1]
    return out


def identify_window(y: np.ndarray, fs: float, *, angle: np.ndarray | None = None,
                    config: IdentConfig = IdentConfig(), state: object | None = None,
                    transient_start: bool = False, contiguous: bool = True, restart: bool = False,
                    ) -> tuple[list[ChannelEstimate], object]:
    """Identify one window of C channels.

    y: (C, N) displacement [m] of C real channels (a complex array is the whirl signal x + j y);
    angle: (N,) shaft angle [rad] or None (then no harmonic regressors: plain AR);
    config: the estimator; state: what the previous call for the same channels returned (None on
    the first window); transient_start: this window begins a new startup/coastdown, and with
    ``config.reset_on_transient`` the statistics are cleared first; contiguous: False when samples
    were skipped since the previous window (the lag history is then not carried over); restart:
    discard the accumulated statistics but keep the mode tracks (independent windows, stable ids).

    With forgetting = 1 a carried state keeps everything since the first window (a cumulative
    estimate); pass ``state=None`` for independent windows, or use forgetting < 1 to track.

    Returns one ChannelEstimate per channel and the new opaque state to pass with the next window.
    A bad channel gives ok=False with a reason; it never raises for the other channels. Raises
    ValueError only for malformed arguments (y not 2-D, angle of the wrong length, fs <= 0, a state
    object that no identify_window call made). A state of another channel count, fs or configuration
    is not continued: the window starts a fresh state.
    """
    res, st = identify_arrays(y, fs, angle=angle, config=config, state=state,
                              transient_start=transient_start, contiguous=contiguous, restart=restart)
    cols = _Columns(res.ok, res.reason, res.order, res.report, res.z, res.cov_z, res.f_hz, res.zeta,
                    res.cov_fz, res.sigma2, res.theta, res.stable, st.complex_)
    return _estimates(cols, 0, st, config, res.speed_rpm), st


def _pole_model_construct(mode: int, harmonic: int, d: dict) -> Pole:
    return Pole.model_construct(mode=mode, harmonic=harmonic, **d)


def _pole_direct(mode: int, harmonic: int, d: dict) -> Pole:
    """``Pole.model_construct(mode=mode, harmonic=harmonic, **d)`` for the eight other fields in
    ``d``, without its generic per-field loop (~5x cheaper; the worker makes one per pole): the
    same instance state, checked against model_construct at import (:func:`_pick_pole`)."""
    m = _new(Pole)
    _set(m, "__dict__", {"mode": mode, "f_hz": d["f_hz"], "zeta": d["zeta"], "re": d["re"], "im": d["im"],
                         "f_sd": d["f_sd"], "zeta_sd": d["zeta_sd"], "harmonic": harmonic, "cov_z": d["cov_z"],
                         "cov_fz": d["cov_fz"]})
    _set(m, "__pydantic_fields_set__", set(_POLE_FIELDS))
    _set(m, "__pydantic_extra__", None)
    _set(m, "__pydantic_private__", None)
    return m


_new, _set = object.__new__, object.__setattr__
_POLE_FIELDS = ("mode", "f_hz", "zeta", "re", "im", "f_sd", "zeta_sd", "harmonic", "cov_z", "cov_fz")


def _pick_pole():  # noqa: ANN202
    """_pole_direct when it builds what model_construct builds with this pydantic, else
    model_construct itself."""
    d = dict(f_hz=44.0, zeta=0.05, re=0.9, im=0.4, f_sd=0.1, zeta_sd=0.01, cov_z=[[1.0, 0.0], [0.0, 1.0]],
             cov_fz=[[0.01, 0.0], [0.0, 1e-4]])
    try:
        a, b = _pole_direct(3, 1, dict(d)), _pole_model_construct(3, 1, dict(d))
        same = (tuple(Pole.model_fields) == _POLE_FIELDS and list(a.__dict__.items()) == list(b.__dict__.items())
                and a.model_fields_set == b.model_fields_set and a == b and a.model_dump() == b.model_dump()
                and vars(a).keys() == vars(b).keys() and a.__pydantic_extra__ == b.__pydantic_extra__
                and a.__pydantic_private__ == b.__pydantic_private__ and not Pole.__pydantic_post_init__)
    except Exception:  # noqa: BLE001  (a pydantic whose internals differ: use the public constructor)
        same = False
    return _pole_direct if same else _pole_model_construct


_pole = _pick_pole()


class _Columns:
    """The per-channel results that become Python objects, as flat Python lists (bulk ``tolist``
    of only the roots that are reported: the per-channel loop of :func:`_estimates` then touches
    no numpy scalars), for the channels of one window or of many windows stacked. Reported roots
    of channel c are ``start[c] .. start[c+1] - 1`` (ascending root index), its real roots
    ``rstart[c] .. rstart[c+1] - 1``."""

    __slots__ = ("ok", "reason", "order", "sigma2", "theta", "start", "f", "zeta", "re", "im", "f_sd", "zeta_sd",
                 "cz", "cf", "stable", "rstart", "real")

    def __init__(self, ok, reason, order, report, z, cov_z, f, zeta, cov_fz, sigma2, theta, stable,  # noqa: ANN001
                 is_complex=False):  # noqa: ANN001
        G = ok.shape[0]
        self.ok, self.reason, self.order, self.sigma2, self.theta = ok.tolist(), reason, order.tolist(), sigma2.tolist(), theta
        # a repeated root has no first-order covariance: such roots are not reported
        fin = np.isfinite(cov_fz).all(axis=(-2, -1)) & np.isfinite(cov_z).all(axis=(-2, -1))
        ci, ji = np.nonzero(report & fin & ok[:, None])
        self.start = np.r_[0, np.cumsum(np.bincount(ci, minlength=G))].tolist()
        zc = z[ci, ji]
        self.f, self.zeta, self.re, self.im = f[ci, ji].tolist(), zeta[ci, ji].tolist(), zc.real.tolist(), zc.imag.tolist()
        cf = cov_fz[ci, ji]
        vf, vz = cf[:, 0, 0], cf[:, 1, 1]
        with np.errstate(invalid="ignore"):
            self.f_sd = np.where(vf >= 0, np.sqrt(vf), np.nan).tolist()
            self.zeta_sd = np.where(vz >= 0, np.sqrt(vz), np.nan).tolist()
        self.cz, self.cf = cov_z[ci, ji].tolist(), cf.tolist()
        self.stable = stable[ci, ji].tolist() if stable is not None else None
        # real roots are not modes, kept aside (real channels only)
        if is_complex:
            self.rstart, self.real = [0] * (G + 1), []
        else:
            rc, rj = np.nonzero(~report & (z.imag == 0.0) & ok[:, None])
            self.rstart = np.r_[0, np.cumsum(np.bincount(rc, minlength=G))].tolist()
            self.real = [complex(v, 0.0) for v in z.real[rc, rj].tolist()]


def _fhz(item) -> float:  # noqa: ANN001
    return item[0]["f_hz"]


def _estimates(cols: _Columns, c0: int, st: IdentState, config: IdentConfig, speed: float) -> list[ChannelEstimate]:
    """The ChannelEstimates of the window whose channels are ``c0 .. c0 + st.channels - 1`` of
    ``cols``: reported poles as Pole objects sorted by frequency, mode ids and harmonic flags from
    the channels' trackers (updated), real roots kept aside."""
    f_rot = speed / 60.0 if math.isfinite(speed) else math.nan
    cplx = st.complex_
    stable = cols.stable
    f, zeta, re, im, f_sd, zeta_sd, cz, cf = cols.f, cols.zeta, cols.re, cols.im, cols.f_sd, cols.zeta_sd, cols.cz, cols.cf
    track = config.track
    out: list[ChannelEstimate] = []
    for k in range(st.channels):
        c = c0 + k
        q = cols.order[c]
        if not cols.ok[c]:
            out.append(ChannelEstimate(ok=False, reason=cols.reason[c], order=q, poles=[], speed_rpm=speed))
            continue
        a, b = cols.start[c], cols.start[c + 1]
        cand = [{"f_hz": f[i], "zeta": zeta[i], "re": re[i], "im": im[i], "f_sd": f_sd[i], "zeta_sd": zeta_sd[i],
                 "cov_z": cz[i], "cov_fz": cf[i]} for i in range(a, b)]
        if cplx:
            for d in cand:
                d["f_track"] = math.copysign(d["f_hz"], d["im"])
        stab = [bool(v) for v in stable[a:b]] if stable is not None else [None] * (b - a)
        if track:
            modes, harmonic = st.trackers[k].assign(cand, f_rot, config.harmonic_tol, config.sigma)
        else:
            modes, harmonic = list(range(b - a)), [0] * (b - a)
        items = list(zip(cand, modes, harmonic, stab))
        if len(items) > 1:
            items.sort(key=_fhz)
        if cplx:
            for d, *_ in items:
                del d["f_track"]
        out.append(ChannelEstimate(ok=True, reason=None, order=q, poles=[_pole(m, h, d) for d, m, h, _ in items],
                                   real_poles=cols.real[cols.rstart[c]:cols.rstart[c + 1]],
                                   stable=[it[3] for it in items] if stable is not None else None,
                                   sigma2=cols.sigma2[c], speed_rpm=speed, theta=cols.theta[c].copy()))
    return out
