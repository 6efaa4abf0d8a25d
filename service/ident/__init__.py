"""Identification core: recursive AR/ARX pole estimation with confidence ellipses.

Entry point: :func:`identify_window` (per window, vectorised over channels). Building blocks that
others call directly: :mod:`.rls` (sufficient-statistics EWLS), :mod:`.batch` (Burg, Yule-Walker,
covariance, modified covariance), :mod:`.poles` (roots, covariance, f/zeta, ellipses),
:mod:`.order`, :mod:`.tracking`, :mod:`.angle` (keyphasor -> shaft angle), :mod:`.io` (records).
"""
from service.ident.core import (
    ChannelEstimate, IdentConfig, IdentState, WindowArrays, identify_arrays, identify_window,
)

__all__ = ["IdentConfig", "identify_window", "ChannelEstimate", "IdentState", "identify_arrays", "WindowArrays"]
