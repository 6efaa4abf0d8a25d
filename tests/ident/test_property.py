"""Property test: whatever the samples, identify_window returns one estimate per channel, never
raises, and every ok estimate is finite (poles inside sane ranges, covariances finite)."""
import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from service.ident import IdentConfig, identify_window

floats = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.floats(min_value=-1e-5, max_value=1e-5),
    st.sampled_from([0.0, 1e-300, -1e300, 1e200, 5e-324]),
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    y=st.integers(1, 3).flatmap(lambda c: st.integers(0, 40).flatmap(
        lambda n: arrays(np.float64, (c, n), elements=floats))),
    order=st.sampled_from([1, 2, 4, "auto"]),
    harmonics=st.integers(0, 2),
    lam=st.sampled_from([1.0, 0.95]),
    with_angle=st.booleans(),
)
def test_never_raises_never_garbage(y, order, harmonics, lam, with_angle):
    cfg = IdentConfig(order=order, harmonics=harmonics, forgetting=lam, max_order=6)
    angle = np.linspace(0, 20, y.shape[1]) if with_angle else None
    state = None
    for _ in range(2):
        est, state = identify_window(y, 512.0, angle=angle, config=cfg, state=state)
        assert len(est) == y.shape[0]
        for e in est:
            if not e.ok:
                assert e.reason and e.poles == []
                continue
            for p in e.poles:
                vals = [p.f_hz, p.zeta, p.re, p.im, p.f_sd, p.zeta_sd, *sum(p.cov_z, []), *sum(p.cov_fz, [])]
                assert all(math.isfinite(v) for v in vals)
                assert 0 <= p.f_hz and p.im > 0
                assert p.cov_z[0][0] >= 0 and p.cov_fz[1][1] >= 0
