"""Envelope analysis in the band the AR poles point to, and defect-line features that do not
depend on the defect's size.

A local bearing defect strikes at a repetition rate (BPFO, BPFI, 2 BSF, see :mod:`.bearing`); each
strike rings the structure's resonances. The AR poles of a window locate those resonances; the
bands around them are where the impacts show (the most impulsive one, largest kurtosis, is the
band reported; the line prominences are taken as the largest over the pole bands, see
:func:`analyse_window`). A band's squared-envelope spectrum shows the repetition rate and its harmonics
(Randall & Antoni 2011, "Rolling element bearing diagnostics - a tutorial", sec. 3):

    e(t) = |x_b(t) + j H[x_b](t)|^2,   E(f) = |FFT(w (e - mean e))| * 2 / sum(w)

with x_b the band-passed window and w a Hann window. An inner-race defect passes in and out of the
load zone once per shaft turn, so its lines carry sidebands at +-f_r; a ball defect is modulated
by the cage rate (+-FTF).

Features that do not change with defect size (the size moves the *amplitude* of the lines, not
*which* lines stand out): for every defect family the prominence of its lines over the local noise
floor, in dB,

    P = mean_h 20 log10(E(h f_d) / floor(h f_d)),   h = 1..H

where f_d is the family's rate found by a harmonic comb search within +-``tol`` of the kinematic
value (slip), floor is the median of E over +-``floor_hz`` around the line (the line bins left out),
and the prominence is soft-limited, P_s = c tanh(P / c): a line 20 dB and one 35 dB over the floor
both say "this defect is present", which is what a class should learn, not the size.
The *amplitude* of the strongest family's first line [signal units, e.g. g] and the damping of
the chosen pole are the severity (:func:`severity`), kept apart from the class.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal, stats

# feature names (order of the feature vector); each is a soft-limited prominence [dB]
FAMILIES = ("bpfo", "bpfi", "bpfi_sb", "bsf2", "bsf2_sb", "shaft")


@dataclass(frozen=True)
class EnvelopeConfig:
    """Envelope-analysis settings.

    harmonics: lines per family; tol: relative search range around each kinematic rate (slip);
    floor_hz: half width of the noise-floor neighbourhood [Hz]; cap_db: soft limit c of the
    prominence [dB]; band_min_hz: smallest band width [Hz] (must pass the sidebands of the highest
    harmonic); band_zeta: band half width in units of the pole's half-power bandwidth 2 zeta f;
    f_min_hz: poles below this are not resonances a defect rings [Hz]; band_rule: ``"max"``
    (prominence = largest over the pole bands) or ``"kurtosis"`` (of the most impulsive band only).
    """

    harmonics: int = 3
    tol: float = 0.03
    floor_hz: float = 25.0
    cap_db: float = 12.0
    band_min_hz: float = 1200.0
    band_zeta: float = 3.0
    f_min_hz: float = 600.0
    band_rule: str = "max"


def candidate_bands(pole_f_hz: np.ndarray, pole_zeta: np.ndarray, fs: float, cfg: EnvelopeConfig
                    ) -> list[tuple[float, float, int]]:
    """(f_lo, f_hi [Hz], pole index) around every pole above ``f_min_hz``: centre f, half width
    max(band_min/2, band_zeta 2 zeta f), clipped inside (f_min/2, 0.45 fs)."""
    out = []
    for j, (f, z) in enumerate(zip(np.asarray(pole_f_hz, float), np.asarray(pole_zeta, float))):
        if not (np.isfinite(f) and np.isfinite(z)) or f < cfg.f_min_hz or f > 0.45 * fs:
            continue
        half = max(cfg.band_min_hz / 2, cfg.band_zeta * 2 * abs(z) * f)
        lo, hi = max(f - half, cfg.f_min_hz / 2), min(f + half, 0.45 * fs)
        if hi - lo >= cfg.band_min_hz / 2:
            out.append((float(lo), float(hi), j))
    return out


def band_pass(x: np.ndarray, fs: float, band: tuple[float, float]) -> np.ndarray:
    """Zero-phase 4th-order Butterworth band-pass of the rows of ``x``."""
    sos = signal.butter(4, band, btype="bandpass", fs=fs, output="sos")
    return signal.sosfiltfilt(sos, x, axis=-1)


def envelope_spectrum(xb: np.ndarray, fs: float) -> tuple[np.ndarray, np.ndarray]:
    """(freq [Hz], amplitude spectrum of the squared envelope [signal units^2]) of a band-passed
    1-D signal (module doc equation; a line of amplitude A reads A)."""
    xb = np.asarray(xb, dtype=float)
    e = np.abs(signal.hilbert(xb)) ** 2
    e = e - e.mean()
    w = np.hanning(len(e))
    return np.fft.rfftfreq(len(e), 1 / fs), np.abs(np.fft.rfft(e * w)) * 2 / w.sum()


def _interp(freq: np.ndarray, spec: np.ndarray, f: np.ndarray) -> np.ndarray:
    return np.interp(f, freq, spec, left=0.0, right=0.0)


def comb_rate(freq: np.ndarray, spec: np.ndarray, f0: float, tol: float, harmonics: int) -> float:
    """Repetition rate [Hz] near ``f0``.

    Coarse: the r in [f0 (1 - tol), f0 (1 + tol)] maximising sum_h E(h r) (h = 1..harmonics, E
    linearly interpolated, grid a tenth of a bin of the highest harmonic). Fine: at every harmonic
    the peak bin nearest h r is interpolated by a parabola through the log amplitudes of it and its
    neighbours (the quadratic peak interpolation of a windowed spectrum), giving f_h; the rate is
    the amplitude-weighted mean of f_h / h over the harmonics whose peak stays within half a bin
    times h of h r."""
    df = freq[1] - freq[0]
    step = df / (10 * harmonics)
    r = np.arange(f0 * (1 - tol), f0 * (1 + tol) + step, step)
    h = np.arange(1, harmonics + 1)
    s = _interp(freq, spec, r[:, None] * h[None, :]).sum(1)
    coarse = float(r[int(np.argmax(s))])
    est, wts = [], []
    for k in h:
        i = round(k * coarse / df)
        lo, hi = max(i - 1, 1), min(i + 1, len(spec) - 2)
        i = lo + int(np.argmax(spec[lo:hi + 1]))
        a, b, c = np.log(spec[i - 1:i + 2] + 1e-300)
        den = a - 2 * b + c
        delta = 0.5 * (a - c) / den if den < 0 else 0.0
        fk = (i + float(np.clip(delta, -0.5, 0.5))) * df
        if abs(fk - k * coarse) <= 0.5 * df * k + df:
            est.append(fk / k)
            wts.append(spec[i])
    return float(np.average(est, weights=wts)) if est else coarse


def line(freq: np.ndarray, spec: np.ndarray, f: float, floor_hz: float, tol_hz: float) -> tuple[float, float]:
    """(peak amplitude within +-tol_hz of f, median noise floor over +-floor_hz with the peak
    region left out). Both in the units of ``spec``."""
    df = freq[1] - freq[0]
    near = np.abs(freq - f) <= max(tol_hz, df)
    hood = (np.abs(freq - f) <= floor_hz) & ~(np.abs(freq - f) <= max(tol_hz, df) + 2 * df)
    if not near.any() or hood.sum() < 4:
        return 0.0, np.inf
    return float(spec[near].max()), float(np.median(spec[hood]))


@dataclass
class EnvelopeResult:
    """Envelope features of one window."""

    band: tuple[float, float]
    pole_f_hz: float
    pole_zeta: float
    kurtosis: float
    prominence_db: dict[str, float]   # raw (not soft-limited) prominences per family
    rate_hz: dict[str, float]         # comb-search rates of the line families
    amplitude: dict[str, float]       # first-line amplitude per family [signal units^2 of the envelope]

    def features(self, cap_db: float) -> np.ndarray:
        """Soft-limited prominences in :data:`FAMILIES` order [dB]."""
        p = np.array([self.prominence_db[k] for k in FAMILIES])
        return cap_db * np.tanh(p / cap_db)


def family_lines(freq: np.ndarray, spec: np.ndarray, defect_hz: dict[str, float], cfg: EnvelopeConfig
                 ) -> tuple[dict[str, float], dict[str, float], dict[str, float]]:
    """(prominence [dB], rate [Hz], first-line amplitude) of every family in :data:`FAMILIES`.

    ``defect_hz`` holds bpfo, bpfi, bsf, ftf, shaft [Hz] (:meth:`.bearing.Bearing.frequencies`).
    Sidebands: bpfi_sb at h BPFI +- f_r, bsf2_sb at h 2 BSF +- FTF (h = 1..2), located from the
    comb rate of their carrier."""
    df = freq[1] - freq[0]
    fr = defect_hz["shaft"]
    carriers = {"bpfo": defect_hz["bpfo"], "bpfi": defect_hz["bpfi"], "bsf2": 2 * defect_hz["bsf"], "shaft": fr}
    prom, rate, amp = {}, {}, {}
    for k, f0 in carriers.items():
        r = comb_rate(freq, spec, f0, cfg.tol, cfg.harmonics)
        rate[k] = r
        vals = []
        for h in range(1, cfg.harmonics + 1):
            a, fl = line(freq, spec, h * r, cfg.floor_hz, 2 * df)
            vals.append(20 * np.log10((a + 1e-300) / (fl + 1e-300)))
            if h == 1:
                amp[k] = a
        prom[k] = float(np.mean(vals))
    for k, carrier, mod in (("bpfi_sb", "bpfi", fr), ("bsf2_sb", "bsf2", defect_hz["ftf"])):
        vals = []
        for h in (1, 2):
            for s in (-1, 1):
                a, fl = line(freq, spec, h * rate[carrier] + s * mod, cfg.floor_hz, 2 * df)
                vals.append(20 * np.log10((a + 1e-300) / (fl + 1e-300)))
        prom[k] = float(np.mean(vals))
    return prom, rate, amp


def analyse_window(x: np.ndarray, fs: float, defect_hz: dict[str, float], pole_f_hz: np.ndarray,
                   pole_zeta: np.ndarray, cfg: EnvelopeConfig = EnvelopeConfig()) -> EnvelopeResult:
    """Envelope features of one window ``x`` [signal units] at ``fs`` [Hz].

    Every candidate band of the AR poles (:func:`candidate_bands`) is band-passed and its envelope
    analysed. The band whose signal has the largest excess kurtosis (the resonance the impacts
    ring hardest) gives the rates, the line amplitudes, the pole (f, zeta) and the band of the
    result; the prominences are that band's (``band_rule="kurtosis"``) or, by default
    (``band_rule="max"``), the largest over all pole bands, since different defects ring different
    resonances. With no usable pole the band is [f_min/2, 0.45 fs]."""
    x = np.asarray(x, dtype=float)
    x = x - x.mean()
    bands = candidate_bands(pole_f_hz, pole_zeta, fs, cfg) or [(cfg.f_min_hz / 2, 0.45 * fs, -1)]
    best, prom_max = None, None
    for lo, hi, j in bands:
        xb = band_pass(x, fs, (lo, hi))
        k = float(stats.kurtosis(xb))
        lines = family_lines(*envelope_spectrum(xb, fs), defect_hz, cfg)
        prom_max = lines[0] if prom_max is None else {q: max(v, lines[0][q]) for q, v in prom_max.items()}
        if best is None or k > best[0]:
            best = (k, (lo, hi), j, lines)
    assert best is not None and prom_max is not None  # bands is never empty
    kurt, band, j, (prom, rate, amp) = best
    if cfg.band_rule == "max":
        prom = prom_max
    elif cfg.band_rule != "kurtosis":
        raise ValueError(f"band_rule must be 'max' or 'kurtosis', got {cfg.band_rule!r}")
    pf, pz = np.asarray(pole_f_hz, float), np.asarray(pole_zeta, float)
    return EnvelopeResult(band, float(pf[j]) if j >= 0 else float("nan"), float(pz[j]) if j >= 0 else float("nan"),
                          kurt, prom, rate, amp)
