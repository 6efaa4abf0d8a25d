"""Displacement units at the edges of PoleWatch, one table for every reader.

Inside PoleWatch displacement is in metres; a record or a recording in another unit is converted
once, where it is read (``service.ident.io.to_metres`` for ``polewatch identify``,
``edge.sources.base.to_metres`` for the edge agent, which also takes volts with a probe
sensitivity). Both use :data:`DISPLACEMENT_TO_M`:

    x_m = v * DISPLACEMENT_TO_M[unit]      (mil = 25.4 um, the API 670 probe scale unit)
"""
from __future__ import annotations

__all__ = ["DISPLACEMENT_TO_M"]

DISPLACEMENT_TO_M: dict[str, float] = {
    "m": 1.0,
    "mm": 1e-3,
    "um": 1e-6,
    "µm": 1e-6,
    "micron": 1e-6,
    "mil": 25.4e-6,
    "nm": 1e-9,
}

