"""One displacement unit table for the record reader of `polewatch identify` and the edge's replay."""
import numpy as np
import pytest

from schemas.units import DISPLACEMENT_TO_M
from service.ident.io import RecordError
from service.ident.io import to_metres as record_to_metres

from .edge_modules import edge_module

edge_to_metres = edge_module("sources/base.py").to_metres


@pytest.mark.parametrize("unit", sorted(DISPLACEMENT_TO_M))
def test_both_readers_convert_every_unit_alike(unit):
    v = np.array([1.0, -2.5, 40.0])
    assert np.array_equal(record_to_metres(v, unit), edge_to_metres(v, unit))


def test_known_scales():
    v = np.array([1.0])
    assert record_to_metres(v, "mil")[0] == pytest.approx(25.4e-6, rel=1e-15)   # 1 mil = 0.001 in
    assert edge_to_metres(v, "um")[0] == pytest.approx(1e-6, rel=1e-15)
    assert edge_to_metres(v, "V", 7.87)[0] == pytest.approx(1e-3 / 7.87, rel=1e-15)  # volts: edge only


def test_an_unknown_unit_is_refused_by_both():
    with pytest.raises(RecordError, match="furlong"):
        record_to_metres(np.ones(2), "furlong")
    with pytest.raises(ValueError, match="furlong"):
        edge_to_metres(np.ones(2), "furlong")
