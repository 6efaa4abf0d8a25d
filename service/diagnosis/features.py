"""Features of one run: what a model has to reproduce to be called right.

Computed identically from a measured record and from a simulated one, per speed band b (a
contiguous stretch of ``band_s`` seconds) and per direction d (x = horizontal, y = vertical):

* order tracking, k = 1..K: least squares of the probe signal on the shaft angle phi(t)
      s(t) = c0 + sum_k (a_k cos(k phi) + b_k sin(k phi)) + r(t),      H_k = a_k - j b_k  [m]
  so that s ~ Re(H_k exp(j k phi)); |H_k| is the kX amplitude, arg H_k its phase (lag positive
  as -arg). The standard deviation of Re/Im H_k is sqrt(S_r(k f_rot) / T) with S_r the one-sided
  residual PSD [m^2/Hz] near k f_rot and T the band length [s] (a sinusoid of known frequency in
  coloured noise).
* the dominant free-vibration pole of an ARX(p, K) model (the seed's Table 2: phase marker as
  input; harmonic part by the order fit above, AR part by :mod:`service.ident.batch`): frequency
  [Hz] and damping ratio with their standard deviations; poles locked to k x running speed are
  excluded.
* free-mode harmonics: log10 of the residual power within 3 Hz of 2 f_p and of 3 f_p over the
  power within 3 Hz of f_p (f_p the median pole frequency of the direction). A linear rotor has
  none beyond the noise floor; a one-sided support (looseness, preload, partial rub) bends the
  noise-driven free vibration and puts power there.
* shaft centreline shift: the band mean c0 of the order fit minus its median over the run
  (a probe's gap offset drops out), with sd sqrt(S_r(0.5-2 Hz) / T). A linear rotor keeps its
  centre; a one-sided support (looseness opening, preload's hardening spring, a rub contact)
  pushes the mean position as the orbit grows, which is what tells it from support anisotropy
  when both shift the pole frequencies alike.
* subsynchronous content: the share of the residual power r(t) that lies in [0.38, 0.56] x
  running speed, relative to [0.15, 0.95] x running speed (oil whirl sits at ~0.42-0.49 X).

Only t, x, y and the keyphasor go in; the angle comes from the key pulses.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from service.ident.angle import keyphasor_angle
from service.ident.synchronous import complex_orders, order_lsq

__all__ = ["Bands", "Features", "angle_from_key", "make_bands", "extract"]

SUB_BAND = (0.38, 0.56)   # subsynchronous band [x running speed]
SUB_REF = (0.15, 0.95)    # reference band for the subsynchronous share
NL_HALF = 3.0             # [Hz] half width of the bands around f_p, 2 f_p, 3 f_p


def angle_from_key(t: np.ndarray, key: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Shaft angle [rad] (unwrapped) and speed [rad/s] per sample from a once-per-turn pulse train.

    :func:`service.ident.angle.keyphasor_angle` (the project's record decoder: missing and extra
    pulses handled) at the record's sampling rate. Samples where the angle is unknown are NaN.
    """
    t = np.asarray(t, float)
    fs = 1.0 / float(np.median(np.diff(t)))
    kp = keyphasor_angle(_stretch_pulses(np.asarray(key, float)), fs)
    return np.asarray(kp.angle, float), np.asarray(kp.speed_rpm, float) * 2 * np.pi / 60


def _stretch_pulses(key: np.ndarray, duty: float = 0.03) -> np.ndarray:
    """Widen short pulses (forward in time, so the rising edges stay) until they fill ~``duty`` of
    the record: at 10 kHz a one-sample notch fills < 1 % of the samples and a percentile-based
    threshold (the decoder's 1st-99th percentile span) then sees no pulses at all."""
    fin = np.isfinite(key)
    if fin.sum() < 2:
        return key
    lo, hi = np.min(key[fin]), np.max(key[fin])
    if not hi > lo:
        return key
    high = np.where(fin, key, lo) > 0.5 * (lo + hi)
    n_high = int(high.sum())
    rises = int((high[1:] & ~high[:-1]).sum())
    if rises < 2 or n_high >= duty * key.size:
        return key
    width = int(np.ceil(duty * key.size / rises))
    gaps = np.diff(np.flatnonzero(high[1:] & ~high[:-1]))
    width = min(width, max(1, int(np.min(gaps)) // 3))
    out = high.copy()
    for s in range(1, width):
        out[s:] |= high[:-s]
    return np.where(out, hi, lo)


@dataclass(frozen=True)
class Bands:
    """Speed bands: sample slices [start, stop) and the mean running speed of each [rad/s]."""

    start: np.ndarray
    stop: np.ndarray
    omega: np.ndarray

    def __len__(self) -> int:
        return int(self.start.size)


def make_bands(t: np.ndarray, omega: np.ndarray, band_s: float = 2.0, min_hz: float = 8.0,
               valid: np.ndarray | None = None) -> Bands:
    """Cut the record into bands of ``band_s`` seconds with a known running speed >= ``min_hz``.

    ``valid`` (bool per sample): a window holding any invalid sample (a NaN gap) is skipped; the
    other windows keep their places, so the layout is the same as without gaps.

    The seed skips the first 10 s of a startup (contact at low speed); a minimum running speed
    does the same for any speed profile.
    """
    t = np.asarray(t, float)
    fs = 1.0 / np.median(np.diff(t))
    n = max(int(round(band_s * fs)), 16)
    starts, stops, om = [], [], []
    for i0 in range(0, t.size - n + 1, n):
        w = omega[i0:i0 + n]
        if not np.all(np.isfinite(w)) or (valid is not None and not np.all(valid[i0:i0 + n])):
            continue
        wm = float(np.mean(w))
        if wm < 2 * np.pi * min_hz:
            continue
        starts.append(i0)
        stops.append(i0 + n)
        om.append(wm)
    return Bands(np.array(starts, int), np.array(stops, int), np.array(om, float))


@dataclass
class Features:
    """Per band (axis -1) and direction (axis 0: x, y) features of one run; SI units."""

    omega: np.ndarray                 # (B,) running speed [rad/s]
    H: np.ndarray                     # (2, K, B) complex kX amplitude [m]
    H_sd: np.ndarray                  # (2, K, B) sd of Re and of Im H [m]
    f: np.ndarray                     # (2, B) dominant pole frequency [Hz], nan if none
    f_sd: np.ndarray                  # (2, B)
    zeta: np.ndarray                  # (2, B) damping ratio [-]
    zeta_sd: np.ndarray               # (2, B)
    sub: np.ndarray                   # (2, B) subsynchronous power share [-]
    rms: np.ndarray                   # (2, B) residual rms after harmonics [m]
    floor: np.ndarray                 # (2, B) median residual PSD in the top of the band [m^2/Hz]
    nl: np.ndarray                    # (2, 2, B) log10 residual power at 2 f_p and 3 f_p over f_p
    dc: np.ndarray                    # (2, B) centreline shift: band mean minus its run median [m]
    dc_sd: np.ndarray                 # (2, B) its sd [m]
    spectra: dict = field(default_factory=dict)  # band index -> (freq [Hz], |X| x, |X| y) for reports
    # realisation spread of the noise-driven features, per family and direction (set on the measured
    # features by :func:`service.diagnosis.score.realisation_scales`; empty: analytic sd only)
    scales: dict = field(default_factory=dict)
    resid: np.ndarray | None = field(default=None, repr=False)  # (2, B, n) band residuals [m] (keep_residual)

    @property
    def f_rot(self) -> np.ndarray:
        return self.omega / (2 * np.pi)


def extract(t: np.ndarray, x: np.ndarray, y: np.ndarray, angle: np.ndarray, omega: np.ndarray,
            bands: Bands | None = None, *, K: int = 3, order: int = 4, band_s: float = 2.0,
            spectra_every: int = 0, keep_residual: bool = False) -> Features:
    """Features of a run with known shaft angle [rad] and speed [rad/s] per sample.

    ``bands`` fixes the band layout (pass the measured run's bands when extracting the simulated
    run so the two line up); ``order`` the AR order of the free-vibration model; ``spectra_every``
    keeps the amplitude spectrum of every n-th band for the report (0: none).

    Poles: ARX(p, K) in two stages, exact for the harmonic part: the least-squares order fit
    removes c0 + sum_k Re(H_k e^{j k phi}), then :func:`service.ident.batch.ar_fit` (covariance
    method) fits AR(p) to the residual of all bands at once, and :mod:`service.ident.poles` gives
    the roots, f, zeta and their covariance.
    """
    t = np.asarray(t, float)
    fs = 1.0 / float(np.median(np.diff(t)))
    sig = np.vstack([np.asarray(x, float), np.asarray(y, float)])
    if bands is None:
        bands = make_bands(t, omega, band_s)
    B = len(bands)
    if B == 0:
        raise ValueError("no speed band with a known running speed")
    n = int(bands.stop[0] - bands.start[0])
    idx = bands.start[:, None] + np.arange(n)[None, :]          # (B, n)
    phi = angle[idx]                                             # (B, n)
    seg = sig[:, idx]                                            # (2, B, n)
    # the order fit the worker runs per window (service.ident.synchronous), here per band
    coef, resid = order_lsq(phi, seg, K)                         # (2, B, 1 + 2K), (2, B, n)
    H = np.moveaxis(complex_orders(coef), -1, 1).copy()          # (2, K, B)
    T = n / fs
    fr = bands.omega / (2 * np.pi)
    w = np.hanning(n)
    R = np.fft.rfft((resid - resid.mean(-1, keepdims=True)) * w, axis=-1)
    S = 2.0 * np.abs(R) ** 2 / (fs * np.sum(w**2))             # (2, B, F) one-sided PSD [m^2/Hz]
    fq = np.fft.rfftfreq(n, 1.0 / fs)
    df = fq[1]
    H_sd = np.full((2, K, B), np.nan)
    for k in range(1, K + 1):
        near = np.abs(fq[None, :] - k * fr[:, None]) <= max(3.0, 4 * df)   # (B, F)
        cnt = near.sum(-1)
        val = np.where(cnt > 0, (S * near[None]).sum(-1) / np.maximum(cnt, 1), np.nan)
        H_sd[:, k - 1] = np.sqrt(val / T)
        alias = (k * fr > 0.45 * fs) | (cnt == 0)
        H[:, k - 1, alias] = np.nan
        H_sd[:, k - 1, alias] = np.nan
    sb = (fq[None, :] >= SUB_BAND[0] * fr[:, None]) & (fq[None, :] <= SUB_BAND[1] * fr[:, None])
    rb = (fq[None, :] >= SUB_REF[0] * fr[:, None]) & (fq[None, :] <= SUB_REF[1] * fr[:, None])
    tot = (S * rb[None]).sum(-1)
    sub = np.where(tot > 0, (S * sb[None]).sum(-1) / np.where(tot > 0, tot, 1), 0.0)
    rms = resid.std(-1)
    c0 = coef[..., 0]                                            # (2, B) band mean [m]
    dc = c0 - np.median(c0, axis=-1, keepdims=True)
    low = (fq > 0) & (fq <= max(2.0, 4 * df))
    dc_sd = np.sqrt(S[..., low].mean(-1) / T)
    floor = np.median(S[..., fq >= 0.7 * fs / 2], axis=-1)
    spectra = {}
    if spectra_every:
        full = np.fft.rfft((seg - seg.mean(-1, keepdims=True)) * w, axis=-1)
        amp = np.sqrt(2.0 * np.abs(full) ** 2 / (fs * np.sum(w**2)))
        for b in range(0, B, spectra_every):
            spectra[b] = (fq, amp[0, b], amp[1, b])
    f, f_sd, zeta, zeta_sd = _poles(resid, fs, fr, order, K)
    nl = np.full((2, 2, B), np.nan)
    for d in range(2):
        fp = np.nanmedian(f[d]) if np.isfinite(f[d]).any() else np.nan
        if not np.isfinite(fp):
            continue
        p1 = S[d][:, np.abs(fq - fp) <= NL_HALF].sum(-1)
        for j, k in enumerate((2, 3)):
            if k * fp + NL_HALF < fs / 2:
                pk = S[d][:, np.abs(fq - k * fp) <= NL_HALF].sum(-1)
                with np.errstate(divide="ignore", invalid="ignore"):
                    nl[d, j] = np.log10(pk / p1)
    return Features(bands.omega.copy(), H, H_sd, f, f_sd, zeta, zeta_sd, sub, rms, floor, nl, dc, dc_sd, spectra,
                    resid=resid if keep_residual else None)


def _poles(resid: np.ndarray, fs: float, fr: np.ndarray, order: int, K: int = 3):
    """Dominant pole per (direction, band): the least damped oscillatory root that is no harmonic
    (none within 2 % of a running-speed harmonic, no fitted order within its half-power band)."""
    from service.ident import batch
    from service.ident import poles as pm

    fit = batch.ar_fit(resid, order, method="covariance", demean=True)
    z = pm.ar_roots(fit.phi)                                     # (2, B, p)
    cz = pm.root_covariance(z, fit.phi, fit.cov)
    cfz = pm.fzeta_covariance(z, cz, fs)
    fz, zz = pm.z_to_fzeta(z, fs)
    ok = (z.imag > 0) & (fz >= 2.0) & (fz <= 0.45 * fs) & (zz > 0) & (zz < 0.5)
    kk = np.round(fz / fr[None, :, None])
    dist = np.abs(fz - kk * fr[None, :, None])
    # a root within 2 % of any running-speed harmonic is that harmonic; one whose half-power band
    # (half-width zeta f) holds an order the fit removed (1X..KX) cannot be told from what the fit
    # leaves of it (its amplitude changing within the band, e.g. the 1X rising towards a second mode).
    # (A fixed 10 % guard instead was tried: it drops the low-speed bands where 1X-3X pass the mode
    # and sent the calibration's damping search to x4-5 on healthy FE runs.)
    harm = (kk >= 1) & ((dist < 0.02 * fz) | ((kk <= K) & (dist < zz * fz)))
    ok &= ~harm
    score = np.where(ok, zz, np.inf)
    j = np.argmin(score, axis=-1)                                # (2, B)

    def take(a):
        return np.take_along_axis(a, j[..., None], -1)[..., 0]

    good = np.isfinite(take(score))
    f = np.where(good, take(fz), np.nan)
    zeta = np.where(good, take(zz), np.nan)
    vf = np.take_along_axis(cfz[..., 0, 0], j[..., None], -1)[..., 0]
    vz = np.take_along_axis(cfz[..., 1, 1], j[..., None], -1)[..., 0]
    f_sd = np.where(good, np.sqrt(np.abs(vf)), np.nan)
    zeta_sd = np.where(good, np.sqrt(np.abs(vz)), np.nan)
    return f, f_sd, zeta, zeta_sd
