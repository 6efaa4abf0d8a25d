"""The record a job diagnoses: the run's archived samples, with the windows the edge flagged masked.

:func:`service.store.archive.run_record` gives t [s], x, y [m], key from the archive. A window the
edge flagged (``windows.ok`` false: keyphasor lost or with missing/extra pulses, clipping, NaN,
flatline, gap out of range) becomes a NaN gap (key 0) here: ``diagnose_record`` keeps NaN gaps and
drops the speed bands that hold them, so a stretch where the shaft angle is wrong never enters
the 1X phase or the order tracking. A run with fewer than ``MIN_GOOD`` of its windows good is not
diagnosable (a keyphasor lost for most of it, or spurious runs the edge cut out of a noisy speed).
"""
from __future__ import annotations

import numpy as np
from sqlalchemy import select

from service.store import models as m

MIN_GOOD = 0.5


class NotDiagnosable(ValueError):
    """The run's samples cannot make a diagnosis (the text says why)."""


def default_loader(session, run_id: int):
    from service.store.archive import run_record  # the transient archive (helper H1's part of #16)

    return run_record(session, run_id)


def load(session, run_id: int, loader=None) -> dict:
    """{"t", "x", "y", "key", "point", "windows", "windows_masked"} of a run (see module docstring)."""
    rec = (loader or default_loader)(session, run_id)
    t, x, y, key = (np.array(getattr(rec, c), float) for c in ("t", "x", "y", "key"))
    ids = list(getattr(rec, "window_ids", []) or [])
    masked = 0
    if ids:
        rows = session.execute(select(m.Window.t0_ns, m.Window.ok, m.WindowSamples.n)
                               .join(m.WindowSamples, m.WindowSamples.window_id == m.Window.id)
                               .where(m.Window.id.in_(ids))).all()
        for t0, ok, n in rows:
            if ok:
                continue
            s = int(round((t0 - rec.t0_ns) * rec.fs / 1e9))
            sl = slice(max(s, 0), max(s + n, 0))
            x[sl], y[sl], key[sl] = np.nan, np.nan, 0.0
            masked += 1
        if len(rows) and (len(rows) - masked) < MIN_GOOD * len(rows):
            raise NotDiagnosable(f"run {run_id}: only {len(rows) - masked} of {len(rows)} windows are good "
                                 "(the edge flagged the others: keyphasor pulses missing or extra, clipping, ...)")
    return {"t": t, "x": x, "y": y, "key": key, "point": getattr(rec, "point", None), "windows": len(ids),
            "windows_masked": masked}
