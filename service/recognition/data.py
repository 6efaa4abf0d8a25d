"""Loading the measured records in ``<shared>/data/measured/`` and cutting them into windows.

The shared folder sits beside the project root (``<repo>/../shared``); the environment variable
``POLEWATCH_SHARED`` overrides that root. Nothing is copied into the project.

Two sources (see the README in the data folder):

* CWRU bearing data: one ``.npz`` per record, drive-end (``de``) and fan-end (``fe``) acceleration
  in g at 12 kHz, ``meta`` a JSON string with label, fault size, motor load and speed.
* WuHan rotor rig: ``wuhan_dev.npz`` with ``x`` (records x 1024 samples at 2048 Hz) and ``label``
  1..4.

Classes are by fault *location* only for CWRU (``normal``, ``inner_race``, ``ball``,
``outer_race``): the fault size is kept in :attr:`Record.meta` but never used as a label, so a size
not seen in training still has a class to fall into.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

REPO_ROOT = Path(__file__).resolve().parents[2]

CWRU_CLASSES = ("normal", "inner_race", "ball", "outer_race")
# The source does not name the WuHan classes; the data README infers these from the spectra.
WUHAN_CLASSES = {1: "normal", 2: "rub", 3: "unbalance", 4: "misalignment"}


def shared_root() -> Path:
    """The shared folder: ``$POLEWATCH_SHARED`` if set, else ``<repo>/../shared``."""
    env = os.environ.get("POLEWATCH_SHARED")
    return Path(env) if env else REPO_ROOT.parent / "shared"


def measured_dir() -> Path:
    return shared_root() / "data" / "measured"


@dataclass
class Record:
    """One measured record: a 1-D signal [g or source units] sampled at ``fs`` [Hz]."""

    name: str
    label: str
    x: np.ndarray
    fs: float
    shaft_hz: float
    meta: dict = field(default_factory=dict)


def load_cwru_file(path: str | Path, channel: str = "de") -> Record:
    """Read one CWRU ``.npz`` record.

    Raises ``ValueError`` naming the file when the array or metadata the format promises is missing.
    """
    path = Path(path)
    with np.load(path, allow_pickle=False) as d:
        if channel not in d.files or "meta" not in d.files:
            raise ValueError(f"{path}: expected arrays {channel!r} and 'meta', found {d.files}")
        x = np.asarray(d[channel], dtype=float).ravel()
        meta = json.loads(str(d["meta"]))
    for key in ("fs_hz", "rpm"):
        if key not in meta:
            raise ValueError(f"{path}: meta has no {key!r}")
    return Record(
        name=path.stem,
        label=str(meta.get("label", "unknown")),
        x=x,
        fs=float(meta["fs_hz"]),
        shaft_hz=float(meta["rpm"]) / 60.0,
        meta=meta,
    )


def load_cwru(folder: str | Path | None = None, channel: str = "de") -> list[Record]:
    """All CWRU records in ``folder`` (default ``<measured>/cwru``), sorted by file name."""
    folder = Path(folder) if folder else measured_dir() / "cwru"
    files = sorted(folder.glob("*.npz"))
    if not files:
        raise FileNotFoundError(f"no CWRU .npz records in {folder}")
    return [load_cwru_file(p, channel) for p in files]


def load_wuhan_file(path: str | Path) -> list[Record]:
    """Read a WuHan ``.npz`` (``x`` records x samples, optional ``label`` 1..4, ``meta``)."""
    path = Path(path)
    with np.load(path, allow_pickle=False) as d:
        if "x" not in d.files:
            raise ValueError(f"{path}: expected array 'x' (records x samples), found {d.files}")
        x = np.atleast_2d(np.asarray(d["x"], dtype=float))
        labels = np.asarray(d["label"]) if "label" in d.files else np.zeros(len(x), dtype=int)
        meta = json.loads(str(d["meta"])) if "meta" in d.files else {}
    if len(labels) != len(x):
        raise ValueError(f"{path}: {len(labels)} labels for {len(x)} records")
    fs = float(meta.get("fs_hz", 2048.0))
    shaft = float(meta.get("shaft_hz_approx", 20.0))
    return [
        Record(
            name=f"{path.stem}[{i}]",
            label=WUHAN_CLASSES.get(int(lab), "unknown"),
            x=row,
            fs=fs,
            shaft_hz=shaft,
            meta={"index": i, "label_code": int(lab)},
        )
        for i, (row, lab) in enumerate(zip(x, labels))
    ]


def load_wuhan(folder: str | Path | None = None) -> list[Record]:
    """All WuHan records in ``folder`` (default ``<measured>/wuhan``)."""
    folder = Path(folder) if folder else measured_dir() / "wuhan"
    files = sorted(folder.glob("*.npz"))
    if not files:
        raise FileNotFoundError(f"no WuHan .npz file in {folder}")
    return [r for p in files for r in load_wuhan_file(p)]


def detect_dataset(path: str | Path) -> str:
    """``'cwru'`` or ``'wuhan'`` for a file or folder, judged by the arrays it holds."""
    path = Path(path)
    files = sorted(path.glob("*.npz")) if path.is_dir() else [path]
    if not files:
        raise FileNotFoundError(f"no .npz files in {path}")
    with np.load(files[0], allow_pickle=False) as d:
        if "de" in d.files:
            return "cwru"
        if "x" in d.files:
            return "wuhan"
        raise ValueError(f"{files[0]}: neither a CWRU ('de') nor a WuHan ('x') record: {d.files}")


def load_any(path: str | Path) -> tuple[str, list[Record]]:
    """Load a file or folder of either source; returns ``(dataset, records)``."""
    path = Path(path)
    kind = detect_dataset(path)
    if kind == "cwru":
        recs = load_cwru(path) if path.is_dir() else [load_cwru_file(path)]
    else:
        recs = load_wuhan(path) if path.is_dir() else load_wuhan_file(path)
    return kind, recs


def windows(x: np.ndarray, n: int, hop: int | None = None, max_windows: int | None = None) -> np.ndarray:
    """Split ``x`` into windows of ``n`` samples every ``hop`` samples (default ``n``).

    With ``max_windows`` the windows are taken evenly spread over the record rather than only
    from its start. Returns an array (windows x n). Raises ``ValueError`` when ``x`` is shorter
    than one window.
    """
    x = np.asarray(x, dtype=float).ravel()
    hop = hop or n
    if len(x) < n:
        raise ValueError(f"record of {len(x)} samples is shorter than one window of {n}")
    starts = np.arange(0, len(x) - n + 1, hop)
    if max_windows is not None and len(starts) > max_windows:
        starts = starts[np.linspace(0, len(starts) - 1, max_windows).round().astype(int)]
    return np.stack([x[s : s + n] for s in starts])
