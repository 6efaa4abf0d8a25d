"""Identification results as Python objects: the reported roots of one or many windows as flat
lists (:class:`Columns`), turned into :class:`~service.ident.config.ChannelEstimate` with tracked
mode ids and :class:`~schemas.poles.Pole` objects (:func:`estimates`; identify_window and
identify_many share it).

Pole objects are built with ``model_copy(update=...)`` of a template (:func:`make_pole`): pydantic's
public, unvalidated copy, as cheap as writing the instance state directly and ~2.5x cheaper than
``model_construct`` (a Python loop over the fields) or validation; the values are plain floats and
lists the solver made, so there is nothing to validate (docs/ident.md, "Pole objects").
"""
from __future__ import annotations

import math

import numpy as np

from schemas.poles import Pole
from service.ident.config import ChannelEstimate, IdentConfig, IdentState

__all__ = ["Columns", "estimates", "make_pole"]

_TEMPLATE = Pole.model_construct(mode=0, f_hz=0.0, zeta=0.0, re=0.0, im=0.0, f_sd=0.0, zeta_sd=0.0, harmonic=0,
                                 cov_z=[[0.0, 0.0], [0.0, 0.0]], cov_fz=[[0.0, 0.0], [0.0, 0.0]])


def make_pole(mode: int, harmonic: int, d: dict) -> Pole:
    """``Pole.model_construct(mode=mode, harmonic=harmonic, **d)`` for ``d`` holding the eight other
    fields: the same instance state, fields set and dump (tests/ident/test_many.py). ``d`` becomes
    the update (mode and harmonic are written into it): the caller's dict, not copied again."""
    d["mode"] = mode
    d["harmonic"] = harmonic
    return _TEMPLATE.model_copy(update=d)


class Columns:
    """The per-channel results that become Python objects, as flat Python lists (bulk ``tolist``
    of only the roots that are reported: the per-channel loop of :func:`estimates` then touches
    no numpy scalars), for the channels of one window or of many windows stacked. Reported roots
    of channel c are ``start[c] .. start[c+1] - 1`` (ascending root index), its real roots
    ``rstart[c] .. rstart[c+1] - 1``."""

    __slots__ = ("ok", "reason", "failure", "order", "sigma2", "theta", "start", "f", "zeta", "re", "im", "f_sd", "zeta_sd",
                 "cz", "cf", "stable", "rstart", "real")

    def __init__(self, ok, reason, failure, order, report, z, cov_z, f, zeta, cov_fz, sigma2, theta,
                 stable, is_complex=False):
        G = ok.shape[0]
        self.failure = failure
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


def _fhz(item) -> float:
    return item[0]["f_hz"]


def estimates(cols: Columns, c0: int, st: IdentState, config: IdentConfig, speed: float) -> list[ChannelEstimate]:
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
            out.append(ChannelEstimate(ok=False, reason=cols.reason[c], failure=cols.failure[c], order=q, poles=[],
                                       speed_rpm=speed))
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
        out.append(ChannelEstimate(ok=True, reason=None, order=q, poles=[make_pole(m, h, d) for d, m, h, _ in items],
                                   real_poles=cols.real[cols.rstart[c]:cols.rstart[c + 1]],
                                   stable=[it[3] for it in items] if stable is not None else None,
                                   sigma2=cols.sigma2[c], speed_rpm=speed, theta=cols.theta[c].copy()))
    return out
