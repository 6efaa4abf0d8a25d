"""File replay: CSV, NPZ, Parquet, WAV and TDMS recordings as an acquisition source.

Every format is read into named columns (float64 arrays of equal length) and a sampling frequency:

    format   columns                          fs from
    csv      header row names                 column ``t`` [s] (uniform), else the fs option
    npz      array names                      array ``fs``, else column ``t``, else the option
    parquet  column names                     schema metadata ``fs``, else column ``t``, else the option
    wav      channel index "0", "1", ...      the file header
    tdms     channel names of one group       channel property ``wf_increment`` [s], else ``t``

:class:`ChannelMap` says which column is x, y and the keyphasor and in which unit x and y are
recorded (m, mm, um, mil, or V with a probe sensitivity in V/mm). Integer WAV samples are scaled
to +-1 full scale times ``wav_full_scale`` (in the channel's unit) before unit conversion.

:func:`write_table` writes the same layouts, for tests and for recording simulator runs.
"""
from __future__ import annotations

import csv
import json
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from edge.sources.base import Chunk, to_metres
from schemas.optional import require

FORMATS = ("csv", "npz", "parquet", "wav", "tdms")
_SUFFIX = {".csv": "csv", ".txt": "csv", ".npz": "npz", ".parquet": "parquet", ".pq": "parquet", ".wav": "wav", ".tdms": "tdms"}


class ReplayError(ValueError):
    """A recording that cannot be replayed; the message names the file and the problem."""


def detect_format(path: str | Path, fmt: str | None = None) -> str:
    if fmt:
        if fmt not in FORMATS:
            raise ReplayError(f"unknown replay format {fmt!r}; use one of {', '.join(FORMATS)}")
        return fmt
    suffix = Path(path).suffix.lower()
    if suffix not in _SUFFIX:
        raise ReplayError(f"cannot tell the format of {path} from its suffix; pass the format ({', '.join(FORMATS)})")
    return _SUFFIX[suffix]


@dataclass(frozen=True)
class Table:
    columns: dict[str, np.ndarray]
    fs: float | None


def _fs_from_time(t: np.ndarray, where: str) -> float:
    if len(t) < 2:
        raise ReplayError(f"{where}: a time column needs at least two samples")
    dt = np.diff(t)
    step = float(np.median(dt))
    if not step > 0:
        raise ReplayError(f"{where}: time column is not increasing")
    if np.max(np.abs(dt - step)) > 0.01 * step:
        raise ReplayError(f"{where}: time column is not uniformly sampled (jitter above 1 % of {step:g} s)")
    return 1.0 / step


def _read_csv(path: Path) -> Table:
    with open(path, newline="") as fh:
        header = next(csv.reader(fh), None)
    if not header:
        raise ReplayError(f"{path}: empty CSV, expected a header row of column names")
    names = [h.strip() for h in header]
    try:
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2, dtype=np.float64)
    except ValueError as exc:
        raise ReplayError(f"{path}: {exc}") from None
    if data.shape[1] != len(names):
        raise ReplayError(f"{path}: {len(names)} header names but {data.shape[1]} columns of data")
    return Table({n: data[:, i] for i, n in enumerate(names)}, None)


def _read_npz(path: Path) -> Table:
    with np.load(path, allow_pickle=False) as z:
        cols = {k: np.asarray(z[k], dtype=np.float64) for k in z.files
                if k != "fs" and np.asarray(z[k]).ndim == 1 and np.asarray(z[k]).dtype.kind in "fiub"}
        fs = float(z["fs"]) if "fs" in z.files else None
    return Table(cols, fs)


def _read_parquet(path: Path) -> Table:
    pq = require("pyarrow.parquet")

    table = pq.read_table(path)
    meta = table.schema.metadata or {}
    fs = float(meta[b"fs"]) if b"fs" in meta else None
    return Table({name: table.column(name).to_numpy().astype(np.float64) for name in table.column_names}, fs)


def _read_wav(path: Path, full_scale: float) -> Table:
    from scipy.io import wavfile

    fs, data = wavfile.read(path)
    data = np.asarray(data)
    if data.ndim == 1:
        data = data[:, None]
    if data.dtype.kind in "iu":
        info = np.iinfo(data.dtype)
        mid = (int(info.max) + int(info.min) + 1) / 2.0
        values = (data.astype(np.float64) - mid) / (info.max - mid + 1) * full_scale
    else:
        values = data.astype(np.float64) * full_scale
    return Table({str(i): values[:, i] for i in range(values.shape[1])}, float(fs))


def _read_tdms(path: Path, group: str | None) -> Table:
    TdmsFile = require("nptdms").TdmsFile

    f = TdmsFile.read(path)
    groups = f.groups()
    if not groups:
        raise ReplayError(f"{path}: TDMS file has no groups")
    if group is None:
        g = groups[0]
    else:
        names = [gr.name for gr in groups]
        if group not in names:
            raise ReplayError(f"{path}: no TDMS group {group!r}; groups are {names}")
        g = f[group]
    cols, fs = {}, None
    for ch in g.channels():
        cols[ch.name] = np.asarray(ch[:], dtype=np.float64)
        inc = ch.properties.get("wf_increment")
        if fs is None and inc:
            fs = 1.0 / float(inc)
    return Table(cols, fs)


def read_table(path: str | Path, fmt: str | None = None, *, group: str | None = None, wav_full_scale: float = 1.0) -> Table:
    """Columns and sampling frequency (None if the file does not say) of a recording."""
    path = Path(path)
    fmt = detect_format(path, fmt)
    if not path.is_file():
        raise ReplayError(f"replay file {path} does not exist")
    try:
        if fmt == "csv":
            return _read_csv(path)
        if fmt == "npz":
            return _read_npz(path)
        if fmt == "parquet":
            return _read_parquet(path)
        if fmt == "wav":
            return _read_wav(path, wav_full_scale)
        return _read_tdms(path, group)
    except ReplayError:
        raise
    except Exception as exc:  # noqa: BLE001 (a corrupt file in any of five libraries: name it, do not crash the agent)
        raise ReplayError(f"{path}: cannot read as {fmt}: {exc}") from None


def write_table(path: str | Path, columns: Mapping[str, np.ndarray], fs: float, fmt: str | None = None, *,
                wav_full_scale: float = 1.0, wav_dtype: str = "float32") -> Path:
    """Write ``columns`` (equal-length 1-D arrays) at ``fs`` [Hz] in the layout :func:`read_table` reads.

    CSV gets a leading ``t`` column (sample index / fs) unless one is given; WAV channels are written
    in the order of ``columns`` as ``wav_dtype`` (float32 or int16, scaled by ``wav_full_scale``).
    """
    path = Path(path)
    fmt = detect_format(path, fmt)
    cols = {k: np.asarray(v, dtype=np.float64) for k, v in columns.items()}
    lengths = {len(v) for v in cols.values()}
    if len(lengths) != 1:
        raise ValueError(f"columns differ in length: { {k: len(v) for k, v in cols.items()} }")
    (n,) = lengths
    path.parent.mkdir(parents=True, exist_ok=True)
    if fmt == "csv":
        if "t" not in cols:
            cols = {"t": np.arange(n) / fs, **cols}
        with open(path, "w", newline="") as fh:
            fh.write(",".join(cols) + "\n")
            np.savetxt(fh, np.column_stack(list(cols.values())), delimiter=",", fmt="%.17g")
    elif fmt == "npz":
        np.savez(path, fs=np.float64(fs), **cols)
    elif fmt == "parquet":
        pa, pq = require("pyarrow"), require("pyarrow.parquet")

        table = pa.table(cols).replace_schema_metadata({"fs": repr(float(fs))})
        pq.write_table(table, path)
    elif fmt == "wav":
        from scipy.io import wavfile

        if abs(fs - round(fs)) > 1e-9:
            raise ValueError(f"WAV needs an integer sampling rate, not {fs}")
        data = np.column_stack(list(cols.values())) / wav_full_scale
        if wav_dtype == "int16":
            out = np.clip(np.round(data * 32768.0), -32768, 32767).astype(np.int16)
        elif wav_dtype == "float32":
            out = data.astype(np.float32)
        else:
            raise ValueError(f"wav_dtype must be float32 or int16, not {wav_dtype!r}")
        wavfile.write(path, int(round(fs)), out)
    else:
        nptdms = require("nptdms")
        ChannelObject, TdmsWriter = nptdms.ChannelObject, nptdms.TdmsWriter

        with TdmsWriter(path) as w:
            w.write_segment([ChannelObject("run", k, v, properties={"wf_increment": 1.0 / fs}) for k, v in cols.items()])
    return path


@dataclass(frozen=True)
class ChannelMap:
    """Which columns are x, y and the keyphasor, and the unit x and y were recorded in."""

    x: str = "x"
    y: str = "y"
    key: str = "key"
    unit: str = "m"
    sensitivity_v_per_mm: float | None = None
    time: str = "t"

    @classmethod
    def parse(cls, spec: str | None, **kw) -> ChannelMap:
        """From ``"x=col,y=col,key=col"`` (any subset) plus keyword options."""
        fields = {}
        for part in (spec or "").split(","):
            if not part.strip():
                continue
            name, sep, col = part.partition("=")
            name = name.strip()
            if not sep or name not in ("x", "y", "key", "t"):
                raise ValueError(f"channel mapping {part!r} must be x=COL, y=COL, key=COL or t=COL")
            fields["time" if name == "t" else name] = col.strip()
        return cls(**fields, **{k: v for k, v in kw.items() if v is not None})


class ReplaySource:
    """A recording replayed as a source, in chunks of ``chunk`` samples (pace it with ``paced``)."""

    def __init__(self, path: str | Path, mapping: ChannelMap = ChannelMap(), *, fmt: str | None = None, fs: float | None = None,
                 chunk: int = 1024, group: str | None = None, wav_full_scale: float = 1.0):
        self.path = Path(path)
        table = read_table(path, fmt, group=group, wav_full_scale=wav_full_scale)
        missing = [c for c in (mapping.x, mapping.y, mapping.key) if c not in table.columns]
        if missing:
            raise ReplayError(f"{path}: no column(s) {missing}; the file has {sorted(table.columns)}"
                              " (map them with x=...,y=...,key=...)")
        if fs is None:
            fs = table.fs
        if fs is None and mapping.time in table.columns:
            fs = _fs_from_time(table.columns[mapping.time], str(path))
        if fs is None:
            raise ReplayError(f"{path}: the file gives no sampling frequency (no fs, no time column {mapping.time!r}); pass fs")
        if not (np.isfinite(fs) and fs > 0):
            raise ReplayError(f"{path}: sampling frequency {fs!r} is not a positive number of Hz")
        self.fs = float(fs)
        self.mapping = mapping
        self.x = to_metres(table.columns[mapping.x], mapping.unit, mapping.sensitivity_v_per_mm)
        self.y = to_metres(table.columns[mapping.y], mapping.unit, mapping.sensitivity_v_per_mm)
        self.key = table.columns[mapping.key]
        self._chunk = int(chunk)
        if self._chunk <= 0:
            raise ValueError(f"chunk size must be positive, not {chunk}")

    def __len__(self) -> int:
        return len(self.x)

    def chunks(self) -> Iterator[Chunk]:
        for i in range(0, len(self.x), self._chunk):
            s = slice(i, i + self._chunk)
            yield Chunk(self.x[s], self.y[s], self.key[s])

    def describe(self) -> str:
        return json.dumps({"file": str(self.path), "fs": self.fs, "samples": len(self), "map": self.mapping.__dict__})
