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
  input) from :func:`service.ident.identify_window`: frequency [Hz] and damping ratio with their
  standard deviations; poles locked to k x running speed are excluded.
* subsynchronous content: the share of the residual power r(t) that lies in [0.38, 0.56] x
  running speed, relative to [0.15, 0.95] x running speed (oil whirl sits at ~0.42-0.49 X).

Only t, x, y and the keyphasor go in; the angle comes from the key pulses.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from service.ident import IdentConfig, identify_window

__all__ = ["Bands", "Features", "angle_from_key", "make_bands", "extract"]

SUB_BAND = (0.38, 0.56)   # subsynchronous band [x running speed]
SUB_REF = (0.15, 0.95)    # reference band for the subsynchronous share


def angle_from_key(t: np.ndarray, key: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Shaft angle [rad] (unwrapped) and speed [rad/s] per sample from a once-per-turn pulse train.

    Uses :func:`service.ident.angle.keyphasor_angle` (the project's keyphasor decoder: missing and
    extra pulses handled), else a linear interpolation of 2 pi per pulse interval. Samples where
    the angle is unknown are NaN.
    """
    t = np.asarray(t, float)
    key = np.asarray(key, float)
    try:  # the identification engineer's decoder is the reference one
        from service.ident.angle import keyphasor_angle
    except ImportError:  # pragma: no cover - only before service.ident.angle existed
        keyphasor_angle = None
    if keyphasor_angle is not None:
        fs = 1.0 / float(np.median(np.diff(t)))
        kp = keyphasor_angle(key, fs)
        return np.asarray(kp.angle, float), np.asarray(kp.speed_rpm, float) * 2 * np.pi / 60
    k = key > 0.5
    rise = np.flatnonzero(k & ~np.concatenate(([False], k[:-1])))
    ang = np.full(t.shape, np.nan)
    spd = np.full(t.shape, np.nan)
    if rise.size < 2:
        return ang, spd
    tp = t[rise]
    turns = np.arange(rise.size) * 2 * np.pi
    inside = (t >= tp[0]) & (t <= tp[-1])
    ang[inside] = np.interp(t[inside], tp, turns)
    w = 2 * np.pi / np.diff(tp)
    tm = 0.5 * (tp[1:] + tp[:-1])
    spd[inside] = np.interp(t[inside], tm, w)
    return ang, spd


@dataclass(frozen=True)
class Bands:
    """Speed bands: sample slices [start, stop) and the mean running speed of each [rad/s]."""

    start: np.ndarray
    stop: np.ndarray
    omega: np.ndarray

    def __len__(self) -> int:
        return int(self.start.size)


def make_bands(t: np.ndarray, omega: np.ndarray, band_s: float = 2.0, min_hz: float = 8.0) -> Bands:
    """Cut the record into bands of ``band_s`` seconds with a known running speed >= ``min_hz``.

    The seed skips the first 10 s of a startup (contact at low speed); a minimum running speed
    does the same for any speed profile.
    """
    t = np.asarray(t, float)
    fs = 1.0 / np.median(np.diff(t))
    n = max(int(round(band_s * fs)), 16)
    starts, stops, om = [], [], []
    for i0 in range(0, t.size - n + 1, n):
        w = omega[i0:i0 + n]
        if not np.all(np.isfinite(w)):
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
    spectra: dict = field(default_factory=dict)  # band index -> (freq [Hz], |X| x, |X| y) for reports

    @property
    def f_rot(self) -> np.ndarray:
        return self.omega / (2 * np.pi)


def _harmonic_fit(s: np.ndarray, phi: np.ndarray, K: int) -> tuple[np.ndarray, np.ndarray]:
    """Coefficients H_k (k = 1..K) and the residual of s = c0 + sum Re(H_k e^{j k phi})."""
    cols = [np.ones_like(phi)]
    for k in range(1, K + 1):
        cols += [np.cos(k * phi), np.sin(k * phi)]
    A = np.stack(cols, axis=1)
    coef, *_ = np.linalg.lstsq(A, s, rcond=None)
    H = coef[1::2] - 1j * coef[2::2]
    return H, s - A @ coef


def _psd(r: np.ndarray, fs: float) -> tuple[np.ndarray, np.ndarray]:
    """One-sided periodogram [m^2/Hz] with a Hann window (scaled for density)."""
    w = np.hanning(r.size)
    R = np.fft.rfft((r - r.mean()) * w)
    S = 2.0 * np.abs(R) ** 2 / (fs * np.sum(w**2))
    return np.fft.rfftfreq(r.size, 1.0 / fs), S


def extract(t: np.ndarray, x: np.ndarray, y: np.ndarray, angle: np.ndarray, omega: np.ndarray,
            bands: Bands | None = None, *, K: int = 3, order: int = 4, band_s: float = 2.0,
            spectra_every: int = 0) -> Features:
    """Features of a run with known shaft angle [rad] and speed [rad/s] per sample.

    ``bands`` fixes the band layout (pass the measured run's bands when extracting the simulated
    run so the two line up); ``order`` the ARX order; ``spectra_every`` keeps the residual
    amplitude spectrum of every n-th band for the report (0: none).
    """
    t = np.asarray(t, float)
    fs = 1.0 / float(np.median(np.diff(t)))
    sig = np.vstack([np.asarray(x, float), np.asarray(y, float)])
    if bands is None:
        bands = make_bands(t, omega, band_s)
    B = len(bands)
    H = np.zeros((2, K, B), complex)
    H_sd = np.zeros((2, K, B))
    f = np.full((2, B), np.nan)
    f_sd = np.full((2, B), np.nan)
    zeta = np.full((2, B), np.nan)
    zeta_sd = np.full((2, B), np.nan)
    sub = np.zeros((2, B))
    rms = np.zeros((2, B))
    floor = np.zeros((2, B))
    spectra = {}
    cfg = IdentConfig(order=order, harmonics=K, track=False)
    for b in range(B):
        sl = slice(bands.start[b], bands.stop[b])
        phi = angle[sl]
        T = (bands.stop[b] - bands.start[b]) / fs
        fr = bands.omega[b] / (2 * np.pi)
        resid = np.empty((2, phi.size))
        for d in range(2):
            Hd, r = _harmonic_fit(sig[d, sl], phi, K)
            H[d, :, b] = Hd
            resid[d] = r
            fq, S = _psd(r, fs)
            df = fq[1]
            for k in range(1, K + 1):
                near = np.abs(fq - k * fr) <= max(3.0, 4 * df)
                if k * fr > 0.45 * fs or not near.any():  # aliased order: not observable
                    H[d, k - 1, b] = np.nan
                    H_sd[d, k - 1, b] = np.nan
                else:
                    H_sd[d, k - 1, b] = np.sqrt(np.mean(S[near]) / T)
            sb = (fq >= SUB_BAND[0] * fr) & (fq <= SUB_BAND[1] * fr)
            rb = (fq >= SUB_REF[0] * fr) & (fq <= SUB_REF[1] * fr)
            tot = S[rb].sum()
            sub[d, b] = S[sb].sum() / tot if tot > 0 else 0.0
            rms[d, b] = float(np.std(r))
            floor[d, b] = float(np.median(S[fq >= 0.7 * fs / 2]))
        if spectra_every and b % spectra_every == 0:
            fq, Sx = _psd(resid[0] + _recompose(H[0, :, b], phi), fs)
            _, Sy = _psd(resid[1] + _recompose(H[1, :, b], phi), fs)
            spectra[b] = (fq, np.sqrt(Sx), np.sqrt(Sy))
        est, _ = identify_window(sig[:, sl], fs, angle=np.mod(phi, 2 * np.pi), config=cfg)
        for d in range(2):
            p = _dominant_pole(est[d], fr, fs)
            if p is not None:
                f[d, b], f_sd[d, b], zeta[d, b], zeta_sd[d, b] = p.f_hz, p.f_sd, p.zeta, p.zeta_sd
    return Features(bands.omega.copy(), H, H_sd, f, f_sd, zeta, zeta_sd, sub, rms, floor, spectra)


def _recompose(Hk: np.ndarray, phi: np.ndarray) -> np.ndarray:
    return sum(np.real(np.nan_to_num(h) * np.exp(1j * (k + 1) * phi)) for k, h in enumerate(Hk))


def _dominant_pole(est, f_rot: float, fs: float):
    """The least damped oscillatory pole that is not a running-speed harmonic, or None."""
    if not est.ok:
        return None
    best = None
    for p in est.poles:
        if not (2.0 <= p.f_hz <= 0.45 * fs) or not (0.0 < p.zeta < 0.5):
            continue
        k = round(p.f_hz / f_rot) if f_rot > 0 else 0
        if k >= 1 and abs(p.f_hz - k * f_rot) < 0.02 * p.f_hz:
            continue
        if best is None or p.zeta < best.zeta:
            best = p
    return best
