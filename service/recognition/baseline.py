"""Standard baselines the pole classifier is compared against, computed on the same windows.

* Statistical features + k-nearest neighbours: RMS, kurtosis, crest factor of each window
  (the textbook vibration-severity trio), standardised, k = 5 neighbours.
* Envelope spectrum (CWRU only): band-pass 1.5-5.5 kHz around the structural resonances, Hilbert
  envelope, amplitude spectrum; feature = the largest envelope line within +-3 % of each bearing
  defect frequency (BPFO, BPFI, 2 x BSF, FTF), in dB over the median envelope level between 10
  and 500 Hz; then k-NN as above.

Defect frequencies (multiples of the shaft frequency f_r) of a bearing with n rolling elements of
diameter d on pitch diameter D, contact angle a (Harris):

    BPFO = n/2 (1 - d/D cos a),  BPFI = n/2 (1 + d/D cos a),
    BSF = D/(2d) (1 - (d/D cos a)^2),  FTF = 1/2 (1 - d/D cos a).

CWRU drive end: SKF 6205-2RS JEM, n = 9, d = 0.3126 in, D = 1.537 in, a = 0 (the geometry the data
centre publishes), giving BPFO 3.585, BPFI 5.415, BSF 2.357, FTF 0.398 x f_r.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal, stats

from schemas.optional import require

CWRU_DE_BEARING = dict(n=9, d=0.3126, D=1.537, angle_rad=0.0)


def defect_orders(n: int, d: float, D: float, angle_rad: float = 0.0) -> dict[str, float]:
    """Bearing defect frequencies as multiples of the shaft frequency (equations in module doc)."""
    r = d / D * np.cos(angle_rad)
    return {
        "bpfo": n / 2 * (1 - r),
        "bpfi": n / 2 * (1 + r),
        "bsf": D / (2 * d) * (1 - r * r),
        "ftf": 0.5 * (1 - r),
    }


def stat_features(win: np.ndarray) -> np.ndarray:
    """(windows, 3): RMS [signal units], excess kurtosis [-], crest factor max|x|/RMS [-]."""
    win = np.atleast_2d(np.asarray(win, dtype=float))
    x = win - win.mean(axis=1, keepdims=True)
    rms = np.sqrt(np.mean(x**2, axis=1))
    kurt = stats.kurtosis(x, axis=1, fisher=True)
    crest = np.max(np.abs(x), axis=1) / np.where(rms > 0, rms, np.inf)
    return np.column_stack([rms, kurt, crest])


def envelope_features(win: np.ndarray, fs: float, shaft_hz: float, band_hz: tuple[float, float] = (1500.0, 5500.0),
                      bearing: dict | None = None, tol: float = 0.03) -> np.ndarray:
    """(windows, 4): envelope-spectrum peak [dB over median] at BPFO, BPFI, 2 BSF, FTF."""
    win = np.atleast_2d(np.asarray(win, dtype=float))
    if not 0 < band_hz[0] < band_hz[1] < fs / 2:
        raise ValueError(f"envelope band {band_hz} Hz must lie inside (0, fs/2 = {fs / 2})")
    orders = defect_orders(**(bearing or CWRU_DE_BEARING))
    targets = shaft_hz * np.array([orders["bpfo"], orders["bpfi"], 2 * orders["bsf"], orders["ftf"]])
    sos = signal.butter(4, band_hz, btype="bandpass", fs=fs, output="sos")
    xb = signal.sosfiltfilt(sos, win - win.mean(axis=1, keepdims=True), axis=1)
    env = np.abs(signal.hilbert(xb, axis=1))
    env -= env.mean(axis=1, keepdims=True)
    n = win.shape[1]
    spec = np.abs(np.fft.rfft(env * np.hanning(n), axis=1))
    freq = np.fft.rfftfreq(n, 1 / fs)
    ref_band = (freq >= 10) & (freq <= 500)
    ref = np.median(spec[:, ref_band], axis=1) + 1e-300
    out = np.empty((win.shape[0], len(targets)))
    df = freq[1]
    for j, ft in enumerate(targets):
        m = np.abs(freq - ft) <= max(tol * ft, df)
        out[:, j] = 20 * np.log10(spec[:, m].max(axis=1) / ref + 1e-300)
    return out


@dataclass
class KnnBaseline:
    """Standardise, then k-nearest-neighbours (sklearn) on the rows of a feature matrix."""

    k: int = 5

    def fit(self, x: np.ndarray, y: list[str]) -> KnnBaseline:
        KNeighborsClassifier = require("sklearn.neighbors").KNeighborsClassifier
        from sklearn.pipeline import make_pipeline
        from sklearn.preprocessing import StandardScaler

        x = np.asarray(x, dtype=float)
        self.model_ = make_pipeline(StandardScaler(), KNeighborsClassifier(n_neighbors=min(self.k, len(x))))
        self.model_.fit(x, np.asarray(y))
        return self

    def predict(self, x: np.ndarray) -> list[str]:
        return [str(v) for v in self.model_.predict(np.asarray(x, dtype=float))]
