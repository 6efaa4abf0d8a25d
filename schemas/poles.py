"""Pole frames: what an identifier says about one window of one channel.

Published as UTF-8 JSON on ``pw/<site>/<machine>/<point>/poles`` (by the worker, or by an edge agent
that identifies locally for a thin link) and returned by the API. SI units: Hz, dimensionless
damping ratio, z-plane coordinates.
"""
from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from schemas.wire import Quality, TransientState

POLE_FRAME_VERSION = 1


class Pole(BaseModel):
    model_config = ConfigDict(extra="forbid")

    mode: int = Field(description="tracked mode id, stable across windows of one channel")
    f_hz: float = Field(description="natural frequency |s|/(2 pi) [Hz]")
    zeta: float = Field(description="damping ratio -Re(s)/|s| [-]")
    re: float = Field(description="Re(z), z-plane")
    im: float = Field(description="Im(z), z-plane")
    f_sd: float = Field(description="standard deviation of f [Hz]")
    zeta_sd: float = Field(description="standard deviation of zeta [-]")
    harmonic: int = Field(0, description="k when the pole is locked to k x running speed, else 0")
    cov_z: list[list[float]] = Field(description="2x2 covariance of (Re z, Im z)")
    cov_fz: list[list[float]] = Field(description="2x2 covariance of (f [Hz], zeta)")


class PoleFrame(BaseModel):
    model_config = ConfigDict(extra="forbid")

    version: int = POLE_FRAME_VERSION
    site: str
    machine: str
    point: str
    channel: str = Field(description="'x', 'y' or 'xy' (complex x + jy, forward/backward whirl)")
    seq: int
    t0_ns: int
    t1_ns: int
    speed_rpm: float
    state: TransientState = TransientState.unknown
    quality: list[Quality] = Field(default_factory=list)
    order: int
    poles: list[Pole] = Field(default_factory=list)
