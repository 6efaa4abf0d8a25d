"""Which poles the demo's rules see, and what they would have raised: replay a demo store.

    PYTHONPATH=$PWD .venv/bin/python scripts/demo_alarms.py --run 150 --speedup 5 --var /tmp/demo-a
    PYTHONPATH=$PWD .venv/bin/python scripts/demo_alarms.py --db /tmp/demo-a/demo.db

``--run S`` runs the demo first (``run_demo``, API off, ``--speedup``) into ``--var``; then every
stored window of every machine, in sequence order, goes through the engine's pure ``step`` for
each rule of this tree's demo (``polewatch.demo.default_rules``, FE model; whatever the store was
run with) and for the rules before #16 (the same ellipse and floor on tracked mode id 0, zeta
itself, 2 s on-delays), each also without its delays. Prints per
machine, channel and rule: windows evaluated, activations (debounced rises), the final level and
the extreme value; then the first-mode poles (non-harmonic, in the region rule's band, zeta < 0.1)
per machine and channel: n, f and zeta mean and sd, the median reported zeta_sd, and the nearest
pole's region radius r (p99, max). Not part of the test suite (issue #16, docs/store-and-alarms.md).
"""
from __future__ import annotations

import argparse
import math
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
from sqlalchemy import select

# the repository first: bench/edge.py would shadow the edge package the demo imports
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from schemas.alarms import RuleSpec
from schemas.poles import Pole
from schemas.wire import TransientState
from service.alarms.rules import Condition, Observation, ellipse_radius, step
from service.store import models as m
from service.store.db import make_engine, session_factory


def variants(stored: dict[str, RuleSpec]) -> dict[str, RuleSpec]:
    region = stored["first mode: healthy region"]
    floor = stored["first mode: damping floor"]
    old = {"region by mode id 0 (before #16)": region.model_copy(update=dict(
               mode=0, f_band=None, include_harmonics=True, pick="worst", on_delay_s=2.0, off_delay_s=5.0)),
           "floor by mode id 0 (before #16)": floor.model_copy(update=dict(
               mode=0, f_band=None, include_harmonics=True, zeta_sigma=0.0, on_delay_s=2.0)),
           "floor in band, zeta itself, 5 s": floor.model_copy(update=dict(zeta_sigma=0.0, on_delay_s=5.0))}
    out = dict(stored) | old
    for name, spec in list(out.items()):
        out[name + ", no delays"] = spec.model_copy(update=dict(on_delay_s=0.0, off_delay_s=0.0))
    return out


def load(db_url: str):
    sf = session_factory(make_engine(db_url))
    with sf() as s:
        wins = s.execute(select(m.Window.id, m.Machine.name, m.Window.t0_ns, m.Window.speed_rpm, m.Window.state,
                                m.Window.ok).join(m.Point, m.Point.id == m.Window.point_id)
                         .join(m.Machine, m.Machine.id == m.Point.machine_id)
                         .order_by(m.Machine.name, m.Window.seq)).all()
        poles: dict = defaultdict(dict)
        for p in s.scalars(select(m.Pole)):
            poles[(p.window_id, p.channel)].setdefault(p.mode, Pole(
                mode=p.mode, f_hz=p.f_hz, zeta=p.zeta, re=p.re, im=p.im, f_sd=p.f_sd, zeta_sd=p.zeta_sd,
                harmonic=p.harmonic, cov_z=[[p.cov_z_rr, p.cov_z_ri], [p.cov_z_ri, p.cov_z_ii]],
                cov_fz=[[p.cov_fz_ff, p.cov_fz_fz], [p.cov_fz_fz, p.cov_fz_zz]]))
    return wins, poles


def replay(specs: dict[str, RuleSpec], wins, poles) -> dict:
    state: dict = {}
    out: dict = defaultdict(lambda: {"evaluated": 0, "activations": 0, "extreme": math.nan})
    for wid, machine, t0_ns, rpm, st, ok in wins:
        for ch in ("x", "y"):
            o = Observation(t_s=t0_ns / 1e9, point="p", channel=ch, speed_rpm=rpm, state=TransientState(st), ok=bool(ok),
                            poles=poles.get((wid, ch), {}))
            for name, spec in specs.items():
                key = (machine, ch, name)
                cond, mem = state.get(key, (Condition(), {}))
                r = step(spec, o, cond, mem, {})
                row = out[key]
                row["activations"] += r.condition.level > cond.level
                if r.measurement is not None:
                    row["evaluated"] += 1
                    v, e = r.measurement.value, row["extreme"]
                    row["extreme"] = v if math.isnan(e) else (max(e, v) if spec.direction == "high" else min(e, v))
                row["level"] = r.condition.level
                state[key] = (r.condition, r.memory)
    return out


def first_mode_stats(region: RuleSpec, wins, poles) -> None:
    lo, hi = region.f_band or (0.0, math.inf)
    rpm_min = region.rpm_min or 0.0
    for machine in sorted({w[1] for w in wins}):
        for ch in ("x", "y"):
            f, z, zsd, rr = [], [], [], []
            for wid, mach, _, rpm, _, ok in wins:
                if mach != machine or not ok or rpm < rpm_min:
                    continue
                ps = [p for p in poles.get((wid, ch), {}).values() if not p.harmonic and lo <= p.f_hz <= hi]
                if not ps:
                    continue
                rr.append(min(ellipse_radius(p.f_hz, p.zeta, region.region) for p in ps))
                for p in ps:
                    if p.zeta < 0.1:
                        f.append(p.f_hz), z.append(p.zeta), zsd.append(p.zeta_sd)
            if not f:
                continue
            fa, za, ra = np.array(f), np.array(z), np.array(rr)
            print(f"{machine:7s} {ch}  n {len(fa):5d}  f {fa.mean():6.2f} sd {fa.std():.2f} Hz  zeta {za.mean():.4f} sd "
                  f"{za.std():.4f} (median zeta_sd {np.median(zsd):.4f}, min {za.min():.4f})  nearest r p99 "
                  f"{np.percentile(ra, 99):.2f} max {ra.max():.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--db", help="a demo store (sqlite:///... or a path to demo.db)")
    ap.add_argument("--run", type=float, help="run the demo this many wall seconds first (API off)")
    ap.add_argument("--speedup", type=float, default=5.0)
    ap.add_argument("--var", type=Path, default=Path("var/demo-alarms"))
    a = ap.parse_args()
    if a.run:
        from polewatch.demo import DemoConfig, run_demo

        summary = run_demo(DemoConfig(api=False, duration=a.run, var_dir=a.var, speedup=a.speedup))
        print("summary", summary.__dict__)
        a.db = str(a.var / "demo.db")
    if not a.db:
        ap.error("--db or --run")
    url = a.db if "://" in a.db else f"sqlite:///{a.db}"
    from polewatch.demo import DemoConfig, default_rules

    rules = {r.name: r.spec for r in default_rules(DemoConfig())}
    wins, poles = load(url)
    for (machine, ch, name), row in sorted(replay(variants(rules), wins, poles).items()):
        print(f"{machine:7s} {ch}  {name:44s} evaluated {row['evaluated']:5d}  activations {row['activations']:3d}  "
              f"final level {row['level']}  extreme {row['extreme']:.4g}")
    first_mode_stats(rules["first mode: healthy region"], wins, poles)


if __name__ == "__main__":
    main()
