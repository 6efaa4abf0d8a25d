"""Identification core: recursive AR/ARX pole estimation with confidence ellipses.

Entry points: :func:`identify_window` (per window, vectorised over channels) and
:func:`identify_frame` / :func:`identify_frames` (wire windows -> pole frames, with the one carry /
reset rule of :mod:`.frame`; the worker and the edge identifier call these). Building blocks that
others call directly: :mod:`.rls` (sufficient-statistics EWLS), :mod:`.batch` (Burg, Yule-Walker,
covariance, modified covariance), :mod:`.poles` (roots, covariance, f/zeta, ellipses),
:mod:`.order`, :mod:`.tracking`, :mod:`.angle` (keyphasor -> shaft angle), :mod:`.io` (records).
"""
from service.ident.core import (
    ChannelEstimate,
    IdentConfig,
    IdentState,
    WindowArrays,
    identify_arrays,
    identify_window,
)
from service.ident.failures import Failure
from service.ident.frame import PointCarry, identify_frame, identify_frames  # needs core first

__all__ = ["IdentConfig", "identify_window", "ChannelEstimate", "IdentState", "identify_arrays", "WindowArrays",
           "identify_frame", "identify_frames", "PointCarry", "Failure"]
