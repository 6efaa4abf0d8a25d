"""Order tracking on the API (issue #16): Bode/polar series per run, 1X-filtered orbit per window,
slow-roll runout vectors per machine.

Conventions (the same everywhere in PoleWatch): an order-k vector is the complex amplitude
``H = re + j im`` [m] of the k-X component of one probe signal referred to the keyphasor, so that
the component is ``Re(H exp(j k theta)) = amp cos(k theta - phase)`` with theta the shaft angle
since the keyphasor pulse. ``amp_m`` is zero to peak [m]; ``phase_deg`` is the **phase lag** of the
component's positive peak after the pulse, in [0, 360) k-X degrees (it grows by ~90 deg through a
critical speed). Metres at the API too: multiply by 1e6 for um. Speeds in rpm where a name says
``_rpm``; times in UTC nanoseconds since the epoch (``t_ns``), the store's and the wire's key.
"""
from __future__ import annotations

from datetime import datetime
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

__all__ = ["BodePoint", "BodeSeries", "Orbit", "RunoutVector", "RunoutOut", "RunoutList", "RunoutItemIn",
           "RunoutIn", "SLOW_ROLL_RPM", "ORBIT_POINTS"]

SLOW_ROLL_RPM = (200.0, 600.0)  # default slow-roll band [rpm] the runout is learned in (docs/api.md)
ORBIT_POINTS = 64


class _In(BaseModel):
    model_config = ConfigDict(extra="forbid")


class BodePoint(BaseModel):
    t_ns: int = Field(description="window start [UTC ns]")
    window_id: int = Field(description="the window (its 1X orbit: GET /api/v1/windows/{window_id}/orbit)")
    speed_rpm: float = Field(description="mean shaft speed of the window [rpm]")
    amp_m: float = Field(description="amplitude, zero to peak [m]")
    phase_deg: float = Field(description="phase lag after the keyphasor [deg, 0..360)")
    re_m: float = Field(description="real part of the order vector [m]")
    im_m: float = Field(description="imaginary part of the order vector [m] (phase lag = -arg(re + j im))")
    amp_sd_m: float | None = Field(None, description="standard deviation of the amplitude (and of re, im) [m]")
    phase_sd_deg: float | None = Field(None, description="standard deviation of the phase [deg]")
    ok: bool = Field(description="the window passed the quality checks")


class RunoutVector(BaseModel):
    re_m: float
    im_m: float
    amp_m: float
    phase_deg: float


class BodeSeries(BaseModel):
    """One order of one probe over one run, sorted by time: a Bode plot (amplitude and phase vs
    speed) and a polar plot (re, im) are the same series."""

    run_id: int
    point: str = Field(description="measurement point (the first by name when the request named none)")
    channel: str = Field(description="probe channel: x or y")
    order: int = Field(description="1 for 1X, 2 for 2X")
    compensated: bool = Field(description="the slow-roll runout vector was subtracted from every point")
    runout: RunoutVector | None = Field(None, description="the runout vector subtracted (null: none)")
    points: list[BodePoint]


class Orbit(BaseModel):
    """The order-filtered orbit of one window: the ellipse traced by (x, y) over one shaft turn,
    ``x(theta) = Re(H_x exp(j k theta))`` from the stored vectors (the window mean removed)."""

    window_id: int
    t0_ns: int = Field(description="window start [UTC ns]")
    speed_rpm: float
    order: int
    compensated: bool
    x_m: list[float] = Field(description=f"{ORBIT_POINTS} points over one turn from the keyphasor [m]")
    y_m: list[float] = Field(description=f"{ORBIT_POINTS} points over one turn from the keyphasor [m]")
    key_index: int = Field(0, description="index of the keyphasor mark (theta = 0) in x_m, y_m")


class RunoutOut(BaseModel):
    point: str
    point_id: int
    channel: str
    order: int
    re_m: float
    im_m: float
    amp_m: float
    phase_deg: float
    speed_rpm: float | None = Field(None, description="mean speed of the slow-roll windows averaged [rpm]")
    n: int = Field(description="slow-roll windows averaged (0: set by an engineer)")
    source: str = Field(description="'learned' (by the worker from slow-roll windows) or 'set' (by an engineer)")
    set_by: str | None = None
    updated_at: datetime


class RunoutList(BaseModel):
    machine_id: int
    slow_roll_rpm: tuple[float, float] = Field(description="speed band the worker learns runout in [rpm]")
    items: list[RunoutOut]


class RunoutItemIn(_In):
    """One runout vector to set: amplitude and phase lag (the units of the Bode series), or
    ``learn: true`` to drop a set vector and let the worker learn it again from slow roll."""

    point: str = Field(min_length=1, max_length=64, description="measurement point name")
    channel: Literal["x", "y"] = Field("x", description="probe channel")
    order: int = Field(1, ge=1, le=2, description="1 or 2")
    amp_m: float | None = Field(None, ge=0, le=0.01, description="amplitude, zero to peak [m]")
    phase_deg: float | None = Field(None, ge=-360, le=720, description="phase lag [deg]")
    learn: bool = Field(False, description="forget the vector; the worker learns it from slow-roll windows")

    @model_validator(mode="after")
    def _check(self) -> RunoutItemIn:
        if self.learn and (self.amp_m is not None or self.phase_deg is not None):
            raise ValueError("give either amp_m and phase_deg, or learn: true, not both")
        if not self.learn and (self.amp_m is None or self.phase_deg is None):
            raise ValueError("amp_m and phase_deg are both required (or learn: true)")
        return self


class RunoutIn(_In):
    items: list[RunoutItemIn] = Field(min_length=1, max_length=256)
