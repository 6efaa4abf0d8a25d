"""identify_window contract: shapes, bad channels, state carried across windows."""
import numpy as np

from schemas.poles import Pole
from service.ident import ChannelEstimate, Failure, IdentConfig, identify_window
from service.ident.poles import fzeta_to_z


def _ar2(rng, C, N, f0=44.0, zeta=0.05, fs=512.0):
    z0 = fzeta_to_z(f0, zeta, fs)
    a1, a2 = 2 * z0.real, -abs(z0) ** 2
    e = rng.standard_normal((C, N + 300))
    y = np.zeros_like(e)
    for t in range(2, N + 300):
        y[:, t] = a1 * y[:, t - 1] + a2 * y[:, t - 2] + e[:, t]
    return y[:, 300:] * 1e-6


def test_contract_and_bad_channels():
    rng = np.random.default_rng(1)
    y = _ar2(rng, 5, 512)
    y[1, 7] = np.nan
    y[2] = 1e-4
    y[3, 100] = np.inf
    est, state = identify_window(y, 512.0)
    assert len(est) == 5 and all(isinstance(e, ChannelEstimate) for e in est)
    assert [e.ok for e in est] == [True, False, False, False, True]
    assert "non-finite" in est[1].reason and "flat" in est[2].reason
    assert [e.failure for e in est] == [None, Failure.non_finite, Failure.flat_line, Failure.non_finite, None]
    for e in (est[0], est[4]):
        assert e.order == 2 and len(e.poles) == 1
        p = e.poles[0]
        Pole.model_validate(p.model_dump())
        assert abs(p.f_hz - 44.0) < 5 * p.f_sd
    est2, state2 = identify_window(_ar2(rng, 5, 512), 512.0, state=state)
    assert all(e.ok for e in est2)
    assert est2[0].poles[0].mode == est[0].poles[0].mode


def test_short_window_not_ok():
    est, _ = identify_window(np.random.default_rng(0).standard_normal((2, 3)), 512.0)
    assert not any(e.ok for e in est)
    assert all("too few" in e.reason and e.failure is Failure.too_few_samples for e in est)


def test_auto_order_runs():
    rng = np.random.default_rng(2)
    est, _ = identify_window(_ar2(rng, 3, 1024), 512.0, config=IdentConfig(order="auto", max_order=8))
    assert all(e.ok for e in est)
    assert all(any(abs(p.f_hz - 44) < 2 for p in e.poles) for e in est)
