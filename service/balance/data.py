"""The balancing campaign's features table: conditions with their averaged 1X response vectors.

A row is one 8 s acquisition (columns as ``features_dev.csv``, see
shared/data/measured/rk4/README.md). A condition (``condition_id``: one mounting of given
masses) is the independent unit: its repeats at one dwell speed (``speed_id``) are averaged as
complex numbers. Used per probe: ``<probe>_resp_re/_im`` [mil], the 1X minus the balanced
condition's mean at that speed (the response to the added masses). Labels ``U1_re, U1_im, U2_re,
U2_im`` [g mm] may be empty (sealed rows): the condition is then unlabelled.
Units inside: responses [m] (1 mil = 25.4e-6 m), unbalance [kg m] (1 g mm = 1e-6 kg m).
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["GMM", "MIL", "PROBES", "Condition", "read_conditions"]

PROBES = ("plane1_x", "plane1_y", "plane2_x", "plane2_y")
MIL = 25.4e-6  # [m]
GMM = 1e-6  # [kg m]


@dataclass
class Condition:
    condition_id: str
    speeds: dict  # speed_id -> {"rpm": float, "r": (4,) complex mean response [m], "n": repeats, "rows": (n, 4)}
    U: np.ndarray | None  # (2,) complex applied unbalance [kg m], None when unlabelled
    config: str = ""
    block: str = ""
    extra: dict = field(default_factory=dict)

    @property
    def labelled(self) -> bool:
        return self.U is not None


def _num(v: str | None) -> float:
    if v is None or v.strip() == "":
        return math.nan
    return float(v)


def read_conditions(path) -> list[Condition]:
    """Conditions of a features CSV, repeats complex-averaged per dwell speed (see module docstring)."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"{p}: no such file")
    with p.open(newline="") as fh:
        reader = csv.DictReader(fh)
        cols = set(reader.fieldnames or [])
        need = {"condition_id", "speed_id", "rpm"} | {f"{q}_resp_{c}" for q in PROBES for c in ("re", "im")}
        missing = sorted(need - cols)
        if missing:
            raise ValueError(f"{p}: missing column(s) {', '.join(missing)}")
        rows = list(reader)
    if not rows:
        raise ValueError(f"{p}: no rows")
    groups: dict[str, list[dict]] = {}
    for row in rows:
        groups.setdefault(row["condition_id"], []).append(row)
    out = []
    for cid, rs in groups.items():
        speeds: dict = {}
        for sid in sorted({r["speed_id"] for r in rs}):
            sel = [r for r in rs if r["speed_id"] == sid]
            try:
                R = np.array([[_num(r[f"{q}_resp_re"]) + 1j * _num(r[f"{q}_resp_im"]) for q in PROBES] for r in sel]) * MIL
                rpm = float(np.mean([_num(r["rpm"]) for r in sel]))
            except ValueError as e:
                raise ValueError(f"{p}: condition {cid}: non-numeric response ({e})") from None
            R = R[np.all(np.isfinite(R), axis=1)]
            if len(R) == 0 or not np.isfinite(rpm):
                continue
            speeds[sid] = {"rpm": rpm, "r": R.mean(axis=0), "n": len(R), "rows": R}
        if not speeds:
            raise ValueError(f"{p}: condition {cid} has no usable response row")
        lab = [_num(rs[0].get(c)) for c in ("U1_re", "U1_im", "U2_re", "U2_im")]
        labelled = str(rs[0].get("labeled", "1")).strip() not in ("0", "") and not all(math.isnan(v) for v in lab)
        U = None
        if labelled:
            lab = [0.0 if math.isnan(v) else v for v in lab]  # an unloaded disk's angle is empty
            U = np.array([lab[0] + 1j * lab[1], lab[2] + 1j * lab[3]]) * GMM
        out.append(Condition(cid, speeds, U, rs[0].get("config", ""), rs[0].get("block", "")))
    return out
