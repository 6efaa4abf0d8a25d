"""Record readers for `polewatch identify`: CSV (header row), NPZ and Parquet with named columns.

``read_record(path) -> dict[str, np.ndarray]`` gives one float64 array per column, all of the same
length. ``record_fs(t)`` checks that the time column is uniform and returns fs [Hz]. Column names
are kept as written (``t``, ``x``, ``y``, ``key``, ...). Bad files raise :class:`RecordError` with a
message naming the problem (missing file, unknown format, ragged columns, non-numeric values).
"""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from schemas.optional import require
from schemas.units import DISPLACEMENT_TO_M

__all__ = ["RecordError", "read_record", "record_fs", "to_metres"]



class RecordError(ValueError):
    """A record that cannot be read or used; the message names the problem."""


def _read_csv(path: Path) -> dict[str, np.ndarray]:
    with path.open(newline="") as fh:
        reader = csv.reader(fh)
        try:
            header = next(reader)
        except StopIteration:
            raise RecordError(f"{path}: empty file") from None
        header = [h.strip() for h in header]
        if len(set(header)) != len(header) or any(not h for h in header):
            raise RecordError(f"{path}: header must name every column once, got {header}")
        rows = []
        for i, row in enumerate(reader, start=2):
            if not row or all(not c.strip() for c in row):
                continue
            if len(row) != len(header):
                raise RecordError(f"{path}: line {i} has {len(row)} fields, header has {len(header)}")
            rows.append(row)
    if not rows:
        raise RecordError(f"{path}: no data rows")
    try:
        data = np.array([[float(c) if c.strip() else np.nan for c in r] for r in rows], dtype=float)
    except ValueError as exc:
        raise RecordError(f"{path}: non-numeric value ({exc})") from None
    return {h: data[:, j].copy() for j, h in enumerate(header)}


def _read_npz(path: Path) -> dict[str, np.ndarray]:
    out = {}
    with np.load(path, allow_pickle=False) as z:
        for k in z.files:
            a = z[k]
            if a.ndim == 1 and a.dtype.kind in "fiub":
                out[k] = a.astype(float)
    return out


def _read_parquet(path: Path) -> dict[str, np.ndarray]:
    pq = require("pyarrow.parquet")

    table = pq.read_table(path)
    out = {}
    for name in table.column_names:
        col = table.column(name)
        try:
            out[name] = np.asarray(col.to_numpy(zero_copy_only=False), dtype=float)
        except (TypeError, ValueError):
            continue  # non-numeric columns are not signals
    return out


def read_record(path: str | Path) -> dict[str, np.ndarray]:
    """Read a CSV / NPZ / Parquet record into ``{column: float64 array}`` (all the same length)."""
    path = Path(path)
    if not path.is_file():
        raise RecordError(f"{path}: no such file")
    suffix = path.suffix.lower()
    try:
        if suffix in (".csv", ".txt"):
            cols = _read_csv(path)
        elif suffix == ".npz":
            cols = _read_npz(path)
        elif suffix in (".parquet", ".pq"):
            cols = _read_parquet(path)
        else:
            raise RecordError(f"{path}: unknown format {suffix!r} (csv, npz, parquet)")
    except RecordError:
        raise
    except Exception as exc:  # noqa: BLE001 (a corrupt file of a known format)
        raise RecordError(f"{path}: cannot read ({type(exc).__name__}: {exc})") from None
    if not cols:
        raise RecordError(f"{path}: no numeric columns")
    lengths = {k: v.size for k, v in cols.items()}
    if len(set(lengths.values())) != 1:
        raise RecordError(f"{path}: columns of different lengths {lengths}")
    return cols


def record_fs(t: np.ndarray, rtol: float = 1e-3) -> float:
    """Sampling frequency [Hz] of a uniform time column t [s]; RecordError when t is not finite,
    not increasing, or any step deviates from the median step by more than ``rtol``."""
    t = np.asarray(t, float)
    if t.size < 2:
        raise RecordError("time column needs at least two samples")
    if not np.isfinite(t).all():
        raise RecordError("time column contains nan or inf")
    dt = np.diff(t)
    if not (dt > 0).all():
        raise RecordError("time column is not strictly increasing")
    med = float(np.median(dt))
    worst = float(np.max(np.abs(dt - med)) / med)
    if worst > rtol:
        i = int(np.argmax(np.abs(dt - med)))
        raise RecordError(f"time column is not uniform: step {dt[i]:.6g} s at sample {i} vs median "
                          f"{med:.6g} s (relative deviation {worst:.3g} > {rtol})")
    return float((t.size - 1) / (t[-1] - t[0]))


def to_metres(values: np.ndarray, units: str) -> np.ndarray:
    """Convert displacement from ``units`` (:data:`schemas.units.DISPLACEMENT_TO_M`) to metres."""
    try:
        return np.asarray(values, float) * DISPLACEMENT_TO_M[units.strip()]
    except KeyError:
        raise RecordError(f"unknown displacement unit {units!r} (one of {sorted(DISPLACEMENT_TO_M)})") from None
