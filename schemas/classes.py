"""Reference classes: a Gaussian (mean, covariance) over named pole features.

A class describes where the poles of one condition (``healthy``, ``rub``, ``oil_whirl``, ...) lie.
Distance of an observation x with covariance C_obs from class (m, C_class):

    d^2 = (x - m)^T (C_class + C_obs)^-1 (x - m)

and nearest-class assignment (smallest d^2) names the fault. The math is in
``service.alarms.classes``; this module only defines the exchange format (classes.json is a JSON
list of these objects).

Feature names: a pole field ``f_hz``, ``zeta`` (from cov_fz), ``re``, ``im`` (from cov_z) of the
pole a rule looks at, or ``<field>@<mode>`` (``f_hz@1``, ``zeta@2``) for the pole of a given tracked
mode in the same frame, which builds longer vectors over several modes.
"""
from __future__ import annotations

import math

from pydantic import BaseModel, ConfigDict, Field, model_validator

POLE_FEATURES = ("f_hz", "zeta", "re", "im")


def parse_feature(name: str) -> tuple[str, int | None]:
    """'zeta@2' -> ('zeta', 2); 'f_hz' -> ('f_hz', None). Raises ValueError naming the problem."""
    field, _, mode = name.partition("@")
    if field not in POLE_FEATURES:
        raise ValueError(f"feature {name!r}: field must be one of {POLE_FEATURES}")
    if not mode:
        return field, None
    try:
        return field, int(mode)
    except ValueError:
        raise ValueError(f"feature {name!r}: mode after '@' must be an integer") from None


class ReferenceClass(BaseModel):
    model_config = ConfigDict(extra="forbid")

    name: str = Field(min_length=1, max_length=128, description="condition name, e.g. 'healthy', 'rub'")
    features: list[str] = Field(min_length=1, description="feature names, see module docstring")
    mean: list[float]
    cov: list[list[float]] = Field(description="feature covariance, symmetric positive semi-definite")
    n: int = Field(ge=1, description="observations the class was estimated from")
    source: str = Field("", max_length=256, description="where it came from: 'gmm:machine=3 ...', 'sim:rub'")

    @model_validator(mode="after")
    def _check(self) -> ReferenceClass:
        k = len(self.features)
        for f in self.features:
            parse_feature(f)
        if len(set(self.features)) != k:
            raise ValueError(f"duplicate features in {self.features}")
        if len(self.mean) != k:
            raise ValueError(f"mean has {len(self.mean)} entries for {k} features")
        if len(self.cov) != k or any(len(row) != k for row in self.cov):
            raise ValueError(f"cov must be {k}x{k} for features {self.features}")
        values = [*self.mean, *(v for row in self.cov for v in row)]
        if not all(math.isfinite(v) for v in values):
            raise ValueError("mean and cov must be finite")
        for i in range(k):
            if self.cov[i][i] < 0:
                raise ValueError(f"cov[{i}][{i}] = {self.cov[i][i]} is negative")
            for j in range(i):
                a, b = self.cov[i][j], self.cov[j][i]
                if abs(a - b) > 1e-9 * max(1.0, abs(a), abs(b)):
                    raise ValueError(f"cov is not symmetric at ({i}, {j}): {a} vs {b}")
        return self


class ClassAssignment(BaseModel):
    """Result of nearest-class assignment of one observation."""

    name: str
    d2: float = Field(description="squared Mahalanobis distance to the class")
    d2_all: dict[str, float] = Field(default_factory=dict, description="d^2 to every candidate class")


class LearnClassesRequest(BaseModel):
    """Learn reference classes from a machine's stored poles with a Gaussian mixture."""

    model_config = ConfigDict(extra="forbid")

    machine_id: int
    mode: int = Field(description="tracked mode the plain feature names refer to")
    features: list[str] = Field(default_factory=lambda: ["f_hz", "zeta"], min_length=1)
    n_components: int = Field(1, ge=1, le=20)
    names: list[str] | None = Field(None, description="class names, one per component; default '<prefix><k>'")
    prefix: str = "class"
    t_from_ns: int | None = None
    t_to_ns: int | None = None
    rpm_min: float | None = None
    rpm_max: float | None = None
    channel: str | None = None
    save: bool = True
