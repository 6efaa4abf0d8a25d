"""service.store.orders on SQLite and PostgreSQL: runout learning (running mean that forgets after
``cap`` windows, only OK slow-roll rows, never over an engineer's vector), the full re-learn equals
the incremental one, compensation, orbit of a 2X vector, and the errors that name what is missing."""
from __future__ import annotations

import cmath
import math

import numpy as np
import pytest

from schemas.orders import RunoutItemIn
from service.store import models as m
from service.store.orders import (
    bode_series,
    get_runouts,
    insert_order_rows,
    learn_from_rows,
    learn_runouts,
    orbit,
    set_runouts,
)
from service.store.repository import save_window
from tests.helpers.store import window


def _store(session, seq: int, rpm: float, run_id: str | None = "m1:startup:x"):
    h, frames = window(seq, speed_rpm=rpm, run_id=run_id)
    assert save_window(session, h, frames)
    w = session.query(m.Window).filter_by(seq=seq).one()
    return w


def _rows(w, machine_id: int, vectors: dict[tuple[str, int], complex], ok: bool = True) -> list[dict]:
    return [dict(window_id=w.id, machine_id=machine_id, point_id=w.point_id, run_id=w.run_id, t_ns=w.t0_ns, speed_rpm=w.speed_rpm,
                 ok=ok, channel=c, order_n=k, re=h.real, im=h.imag, amp_m=abs(h), phase_rad=(-cmath.phase(h)) % (2 * math.pi),
                 amp_sd=1e-8, phase_sd=1e-8 / max(abs(h), 1e-12))
            for (c, k), h in vectors.items()]


@pytest.fixture
def filled(Session):
    """A run of 8 windows: 5 at slow roll (x 1X = 0, 0, 0, 0, 8 um), one flagged at slow roll, two fast."""
    with Session() as s:
        rows: list[dict] = []
        for seq, (rpm, x1, ok) in enumerate([(300, 0, True), (350, 0, True), (400, 0, True), (450, 0, True),
                                              (500, 8e-6, True), (520, 100e-6, False), (3000, 20e-6, True),
                                              (3100, 21e-6, True)]):
            w = _store(s, seq, float(rpm))
            mid = s.get(m.Point, w.point_id).machine_id
            rows += _rows(w, mid, {("x", 1): complex(x1, 0), ("y", 1): 1e-6j, ("x", 2): 2e-6, ("y", 2): -2e-6j}, ok=ok)
        insert_order_rows(s, rows)
        s.commit()
        run_id = s.query(m.Run.id).scalar()
    return Session, rows, mid, run_id


def test_learned_runout_is_a_running_mean_that_forgets_after_cap_windows(filled):
    Session, rows, mid, _ = filled
    with Session() as s:
        assert learn_from_rows(s, rows, cap=4) == 4  # (x, y) x (1X, 2X) at the one point
        s.commit()
        x1 = next(i for i in get_runouts(s, mid).items if (i.channel, i.order) == ("x", 1))
    # 0, 0, 0, 0 then 8 um with weight 1/min(n, 4): 2 um; the flagged and the fast windows do not count
    assert (x1.n, x1.source) == (5, "learned")
    assert x1.re_m == pytest.approx(2e-6) and x1.im_m == pytest.approx(0.0, abs=1e-18)
    assert x1.speed_rpm == pytest.approx(375.0 + (500.0 - 375.0) / 4)  # the mean of 4, then weight 1/4
    with Session() as s:  # the full re-learn from the stored rows gives the same vector
        assert learn_runouts(s, mid, cap=4) == 4
        s.commit()
        again = next(i for i in get_runouts(s, mid).items if (i.channel, i.order) == ("x", 1))
    assert (again.n, again.re_m) == (5, pytest.approx(2e-6))


def test_an_engineers_vector_is_kept_by_learning_and_subtracted_on_request(filled):
    Session, rows, mid, run_id = filled
    with Session() as s:
        set_runouts(s, mid, [RunoutItemIn(point="p1", channel="x", order=1, amp_m=1e-6, phase_deg=90.0)], "eng")
        learn_from_rows(s, rows)
        s.commit()
        x1 = next(i for i in get_runouts(s, mid).items if (i.channel, i.order) == ("x", 1))
        assert (x1.source, x1.set_by, x1.n) == ("set", "eng", 0)
        assert complex(x1.re_m, x1.im_m) == pytest.approx(-1e-6j)  # lag 90 deg: H = amp e^{-j 90}
        plain = bode_series(s, run_id)
        comp = bode_series(s, run_id, compensate=True)
        with pytest.raises(LookupError, match="has no point 'nde'"):
            set_runouts(s, mid, [RunoutItemIn(point="nde", amp_m=1e-6, phase_deg=0.0)], "eng")
    assert [p.t_ns for p in plain.points] == sorted(p.t_ns for p in plain.points) and len(plain.points) == 7
    assert not plain.compensated and comp.compensated and comp.runout.phase_deg == pytest.approx(90.0)
    for a, b in zip(plain.points, comp.points):
        assert complex(b.re_m, b.im_m) == pytest.approx(complex(a.re_m, a.im_m) + 1e-6j)
    assert comp.points[-1].phase_deg == pytest.approx(math.degrees(-cmath.phase(21e-6 + 1e-6j)) % 360)


def test_orbit_of_a_2x_vector_turns_twice_per_revolution(filled):
    Session, _, _, _ = filled
    with Session() as s:
        wid = s.query(m.Window.id).filter_by(seq=6).scalar()
        o2 = orbit(s, wid, order=2)
        o1 = orbit(s, wid, order=1)
        with pytest.raises(LookupError, match="not found"):
            orbit(s, wid + 100)
    th = 2 * np.pi * np.arange(64) / 64
    assert np.allclose(o2.x_m, 2e-6 * np.cos(2 * th)) and np.allclose(o2.y_m, 2e-6 * np.sin(2 * th))
    assert np.allclose(o1.x_m, 20e-6 * np.cos(th)) and np.allclose(o1.y_m, -1e-6 * np.sin(th))


def test_bode_errors_name_what_is_missing(filled, Session):
    _, _, _, run_id = filled
    with Session() as s:
        _store(s, 50, 1000.0, run_id="m1:coastdown:y")  # a run whose windows had no angle channel
        s.commit()
        other = s.query(m.Run.id).filter_by(run_key="m1:coastdown:y").scalar()
        with pytest.raises(LookupError, match=f"run {run_id + 100} not found"):
            bode_series(s, run_id + 100)
        with pytest.raises(LookupError, match="no order vectors"):
            bode_series(s, other)
        with pytest.raises(LookupError, match=r"it has: x 1X, x 2X, y 1X, y 2X"):
            bode_series(s, run_id, order=3)
