"""Nominal seed-a vs the seed's measured 44.0 Hz (horizontal) / 42.7 Hz (vertical); see docs/model_vs_seed.md."""
import numpy as np
import pytest

from service.physics.seed_compare import anisotropy_ratio_for_split, first_mode_hv, measured_seed_poles, seed_comparison

try:
    measured_seed_poles()
    HAVE = True
except FileNotFoundError:
    HAVE = False


@pytest.mark.skipif(not HAVE, reason="../shared/data/measured/seed_poles.csv not found (set POLEWATCH_SHARED)")
def test_nominal_model_is_isotropic_and_below_the_measured_frequency():
    cmp = seed_comparison()
    assert cmp["measured_hz"] == {"horizontal": 44.0, "vertical": 42.7}
    fh, fv = cmp["model_hz"]["horizontal"], cmp["model_hz"]["vertical"]
    assert fh == fv  # isotropic supports: the measured 1.3 Hz split needs an extension
    assert -0.25 < cmp["rel_error"]["horizontal"] < 0  # documented: the geometry gives ~37 Hz


def test_anisotropy_ratio_reproduces_the_measured_split():
    r = anisotropy_ratio_for_split(ratio_hv=44.0 / 42.7)
    fh, fv = first_mode_hv("seed-a", [f"support_anisotropy:ratio={r}"])
    np.testing.assert_allclose(fh / fv, 44.0 / 42.7, rtol=1e-4)
    assert r > 1.0
