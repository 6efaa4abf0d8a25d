"""Bearing geometry and defect frequencies against the data centre's published table."""
from __future__ import annotations

import pytest

from service.recognition.bearing import CATALOG, parse_bearing


def test_cwru_drive_end_orders_match_the_published_table():
    # CWRU Bearing Data Center, drive end 6205-2RS JEM: BPFI 5.4152, BPFO 3.5848, FTF 0.39828,
    # BSF 4.7135 x running speed (the page's BSF counts both race contacts: 2 x the spin rate)
    o = CATALOG["cwru-de-6205"].orders()
    assert o["bpfi"] == pytest.approx(5.4152, rel=2e-4) and o["bpfo"] == pytest.approx(3.5848, rel=2e-4)
    assert o["ftf"] == pytest.approx(0.39828, rel=2e-4) and 2 * o["bsf"] == pytest.approx(4.7135, rel=2e-4)
    # fan end 6203-2RS JEM: BPFI 4.9469, BPFO 3.0530, FTF 0.3817, BSF 3.9874
    o = CATALOG["cwru-fe-6203"].orders()
    assert o["bpfi"] == pytest.approx(4.9469, rel=5e-4) and o["bpfo"] == pytest.approx(3.0530, rel=5e-4)
    assert o["ftf"] == pytest.approx(0.3817, rel=5e-4) and 2 * o["bsf"] == pytest.approx(3.9874, rel=5e-4)


def test_geometry_text_and_units():
    a = parse_bearing("n=9,d=0.3126in,D=1.537in")
    b = parse_bearing("n=9, d=7.94004mm, D=39.0398mm, angle=0deg")
    assert a.orders() == pytest.approx(CATALOG["cwru-de-6205"].orders())
    assert b.orders() == pytest.approx(a.orders(), rel=1e-6)
    f = a.frequencies(30.0)
    assert f["bpfo"] + f["bpfi"] == pytest.approx(9 * 30.0) and f["shaft"] == 30.0  # BPFO + BPFI = n f_r
    angled = parse_bearing("n=9,d=0.3126in,D=1.537in,angle=15deg").orders()
    assert angled["bpfo"] > a.orders()["bpfo"]  # a contact angle shortens the effective d/D


@pytest.mark.parametrize("text,msg", [("n=9,d=7mm", "lacks"), ("n=9,d=7,D=39mm", "needs a unit"),
                                      ("n=9,d=40mm,D=39mm", "0 < d < D"), ("nope", "unknown bearing"),
                                      ("n=x,d=7mm,D=39mm", "not an integer")])
def test_bad_geometry_is_named(text, msg):
    with pytest.raises(ValueError, match=msg):
        parse_bearing(text)
