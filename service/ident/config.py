"""The types of identification: :class:`IdentConfig` (the estimator), :class:`ChannelEstimate` (one
channel's result), :class:`IdentState` (carried from window to window), :class:`WindowArrays` (the
array form of one window's result). Functions live in :mod:`.core` (entry points), :mod:`.steps`
(the steps shared with :mod:`.many`) and :mod:`.estimates` (results as Pole objects).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from schemas.poles import Pole
from service.ident import rls
from service.ident.failures import Failure
from service.ident.tracking import ModeTracker

__all__ = ["IdentConfig", "ChannelEstimate", "IdentState", "WindowArrays"]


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
    reason: str | None                    # why not ok (detail text); see failure
    order: int
    poles: list[Pole]
    # additions
    failure: Failure | None = None        # why not ok (typed)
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
    trackers: list[ModeTracker]
    windows: int = 0
    angle_tail: np.ndarray | None = None   # last harmonic_lags angles (lagged harmonic regressors)

    def matches(self, config: IdentConfig, fs: float, channels: int, is_complex: bool) -> bool:
        return ((self.config is config or self.config == config) and self.fs == fs and self.channels == channels
                and self.complex_ == is_complex)


@dataclass
class WindowArrays:
    """Array form of one window's result for C channels (``r`` = roots per channel = order).

    Entries of channels that are not ok are nan. Pole arrays hold all roots of the chosen order,
    including real ones and the lower conjugate of each pair; ``report`` marks those that are modes.
    With order="auto" channels may differ in order; arrays are padded with nan to the largest.
    """

    ok: np.ndarray          # (C,) bool
    reason: list            # (C,) str | None
    failure: list           # (C,) Failure | None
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
