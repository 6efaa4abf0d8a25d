"""Decimation of a probe record to the diagnosis' working rate (independent of the logger's fs).

The features (an AR(4) pole per 2 s band, 1X-3X order fit) and every model evaluation were tuned
at 512 Hz. At 10 kHz an AR(4) of the residual spends its poles on the sensor-noise shape far
above the rotor (a 391 Hz pole instead of the 43 Hz mode) and each model evaluation would cost
20x more. So a record sampled faster than ``TARGET_FS`` is low-pass filtered and decimated, in
stages of 2-5 (zero-phase FIR, :func:`scipy.signal.decimate`: output sample i is input sample
i q, so the keyphasor angle decoded at the full rate is simply subsampled) while the rate stays
>= ``TARGET_FS``: 1024 -> 512, 2560 -> 512, 10240 -> 512, 25600 -> 512 Hz; 256-1023 Hz: unchanged.

Gaps (NaN samples) are bridged by linear interpolation for the filter only; every output sample
within the filter's reach of a gap is marked bad, so the windows it touches are dropped later.
"""
from __future__ import annotations

import numpy as np
from scipy import signal

__all__ = ["TARGET_FS", "decimation_stages", "decimate"]

TARGET_FS = 512.0  # [Hz]
_FIR_ORDER = 30  # scipy.signal.decimate's default FIR order (20 q + 1 taps below; reach = 10 q)


def decimation_stages(fs: float, target: float = TARGET_FS) -> list[int]:
    """Factors (each 2..5) whose product brings ``fs`` down to no less than ``target``."""
    stages = []
    while True:
        for q in (5, 4, 3, 2):
            if fs / q >= target * (1 - 1e-9):
                stages.append(q)
                fs /= q
                break
        else:
            return stages


def decimate(v: np.ndarray, bad: np.ndarray, stages: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """Decimate ``v`` by ``stages``; returns (decimated v, decimated bad mask).

    ``bad`` marks missing samples (they may be NaN in v): bridged for the filter, then every output
    sample the filter reaches from a bad input is bad.
    """
    v = np.asarray(v, float).copy()
    bad = np.asarray(bad, bool).copy()
    if bad.all():
        raise ValueError("no finite sample to decimate")
    for q in stages:
        if bad.any():
            idx = np.arange(v.size)
            v[bad] = np.interp(idx[bad], idx[~bad], v[~bad])
            reach = 10 * q + 1
            bad = np.convolve(bad.astype(float), np.ones(2 * reach + 1), mode="same") > 0
        v = signal.decimate(v, q, ftype="fir", zero_phase=True)
        bad = bad[::q][: v.size]
    return v, bad
