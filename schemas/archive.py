"""The transient archive at the API's edge (issue #16): the formats and columns of a run download
(``GET /api/v1/runs/{run_id}/samples``), the ``polewatch identify`` / ``polewatch diagnose --measured``
input format."""
from __future__ import annotations

from enum import Enum

__all__ = ["SampleFormat", "RECORD_COLUMNS", "MEDIA_TYPES"]


class SampleFormat(str, Enum):
    parquet = "parquet"
    csv = "csv"


# column -> unit, in file order: t from the run's first archived sample, key the keyphasor pulse
# train (1 on the sample where the shaft angle wraps), angle the unwrapped shaft angle
RECORD_COLUMNS: dict[str, str] = {"t": "s", "x": "m", "y": "m", "key": "1", "angle": "rad"}

MEDIA_TYPES = {SampleFormat.parquet: "application/vnd.apache.parquet", SampleFormat.csv: "text/csv"}
