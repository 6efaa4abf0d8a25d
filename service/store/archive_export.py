"""A :class:`~service.store.archive.RunRecord` as file bytes in the ``polewatch identify`` /
``polewatch diagnose --measured`` input format (:func:`service.ident.io.read_record` reads both):
CSV with a header row, or Parquet with one float64 column each (t [s], x, y [m], key, angle [rad];
NaN where the run has a gap). Parquet also carries the record's fs, t0_ns, run id, point and the
column units as schema metadata.

CSV numbers are written with 17 significant digits, so float64 values (and thus the archived
float32 samples) survive the text round trip exactly; a gap is ``nan``.
"""
from __future__ import annotations

import io
import json

import numpy as np

from schemas.archive import RECORD_COLUMNS
from schemas.optional import require
from service.store.archive import RunRecord

__all__ = ["record_csv", "record_parquet"]


def record_csv(rec: RunRecord) -> bytes:
    cols = rec.columns()
    names = list(RECORD_COLUMNS)
    data = np.column_stack([cols[c] for c in names])
    buf = io.StringIO()
    np.savetxt(buf, data, fmt="%.17g", delimiter=",", header=",".join(names), comments="")
    return buf.getvalue().encode()


def record_parquet(rec: RunRecord) -> bytes:
    pa = require("pyarrow")
    pq = require("pyarrow.parquet")
    cols = rec.columns()
    meta = {"polewatch": json.dumps({"run_id": rec.run_id, "point": rec.point, "fs_hz": rec.fs, "t0_ns": rec.t0_ns,
                                     "units": RECORD_COLUMNS, "windows": len(rec.window_ids)})}
    table = pa.table({c: pa.array(np.asarray(cols[c], np.float64)) for c in RECORD_COLUMNS}).replace_schema_metadata(meta)
    buf = io.BytesIO()
    pq.write_table(table, buf, compression="zstd")
    return buf.getvalue()
