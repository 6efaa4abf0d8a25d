"""The tie rule and the verdict rule of `diagnose_record` on plain numbers (docs/diagnosis.md, step 5)."""
from __future__ import annotations

import math

from service.diagnosis.diagnose import GAIN_MIN, TIE, pick, significant, verdict


def test_the_largest_gain_wins_when_it_is_not_the_anisotropy():
    assert pick({"support_anisotropy": 0.30, "rub": 0.35}, {"support_anisotropy": 0.4}) == "rub"
    assert pick({}, {}) is None


def test_a_near_tie_goes_to_the_nonlinear_rival_only_when_it_explains_the_harmonics_better():
    g = {"support_anisotropy": 0.40, "looseness": 0.40 - TIE + 0.01, "preload": 0.20}
    assert pick(g, {"support_anisotropy": 0.50, "looseness": 0.45, "preload": 0.40}) == "looseness"
    assert pick(g, {"support_anisotropy": 0.50, "looseness": 0.55, "preload": 0.60}) == "support_anisotropy"
    # beyond the tie margin, or below the naming threshold, a rival cannot take it
    far = {"support_anisotropy": 0.40, "looseness": 0.40 - TIE - 0.01}
    assert pick(far, {"support_anisotropy": 0.5, "looseness": 0.1}) == "support_anisotropy"
    weak = {"support_anisotropy": GAIN_MIN + 0.02, "looseness": GAIN_MIN - 0.01}
    assert pick(weak, {"support_anisotropy": 0.5, "looseness": 0.1}) == "support_anisotropy"
    # the edge: the rival's harmonic error must be lower by more than that fraction
    h = {"support_anisotropy": 0.50, "looseness": 0.48}
    assert pick(g, h, edge=0.05) == "support_anisotropy" and pick(g, h, edge=0.02) == "looseness"
    # without the anisotropy's harmonic error (no features kept) there is nothing to compare
    assert pick(g, {"looseness": 0.1}) == "support_anisotropy"


def test_significance_needs_both_the_gain_and_the_drop():
    assert significant(0.2, 1.0, 0.8, 0.1, 0.08)
    assert not significant(0.05, 1.0, 0.95, 0.1, 0.01)  # gain too small
    assert not significant(0.5, 0.1, 0.05, 0.1, 0.08)  # relative gain, but a drop within the scatter


def test_verdict_rules():
    kw = dict(candidate_below=2.0, calibrated_explains=True)
    assert verdict("rub", 1.0, worse_than_nominal=True, **kw) == ("unexplained", "calibration")
    assert verdict("rub", 1.0, worse_than_nominal=False, **kw) == ("rub", "candidate")
    assert verdict("rub", 3.0, worse_than_nominal=False, **kw) == ("unexplained", "candidate_misfit")
    assert verdict(None, math.inf, worse_than_nominal=False, **kw) == ("none", "calibrated")
    assert verdict(None, math.inf, worse_than_nominal=False, candidate_below=2.0,
                   calibrated_explains=False) == ("unexplained", "no_model")
