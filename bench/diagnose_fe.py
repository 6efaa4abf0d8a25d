"""The FE rotor's support anisotropy against the looseness candidate (docs/diagnosis.md, "Tuning-set
look at the anisotropy / looseness tie"): the figures of that table, and the tie rule's harmonic
edge replayed on a saved tuning set.

    .venv/bin/python bench/diagnose_fe.py --fe OUT.json          # 8 FE records (140 s), ~3 min on 2 cores
    .venv/bin/python bench/diagnose.py --hidden 20 --duration 60 --seed0 50000 --out TUNE.json
    .venv/bin/python bench/diagnose_fe.py --edges TUNE.json      # verdicts at each harmonic edge
    .venv/bin/python bench/diagnose_fe.py --fe OUT.json --second-mode   # the same with a second mode (below)
    .venv/bin/python bench/diagnose_fe.py --quick                # smoke run: one 30 s FE record, replayed

``--second-mode`` measures a model extension that is *not* in the service (#14, docs/diagnosis.md
"A second mode at the probe"): every model evaluation gets the forced 1X of the FE rotor's second
bending pair (f2, zeta2 from the Campbell diagram, its unbalance scale e2 fitted to the FE Bode above
1.5 f0, the same complex unbalance factor as the first mode) added analytically, and the anisotropy
candidate splits it by a r (r: the second pair's over the first pair's sensitivity to a support
stiffness ratio, from the FE). The mode sits above the run-up's top speed, so it is taken as quasi-
static in speed; its noise-driven free vibration is left out.

Prints one JSON line (``fe``: case -> verdict, gains, harmonic errors; ``edges``: right verdicts per
edge); the per-case detail goes to the ``--fe`` file.

``--edges`` replays ``service.diagnosis.diagnose._choose`` and the verdict rules on the gains and
harmonic errors ``bench/diagnose.py --out`` saves; it first checks that at the present
``HARMONIC_EDGE`` it reproduces every saved verdict (a replay that drifted from the code is refused).
Not part of the test suite.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from service.diagnosis.diagnose import GAIN_MIN, HARMONIC_EDGE, TIE

HIDDEN = {"aniso": "support_anisotropy", "healthy": "none", "preload": "preload"}
FE_CASES = [("aniso", 1.2, s) for s in (11, 12, 13)] + [("aniso", 1.5, 11), ("aniso", 2.0, 12),
                                                       ("healthy", 1.0, 11), ("healthy", 1.0, 12), ("preload", 1.0, 11)]


def second_mode(rig: str = "seed-a") -> dict:
    """f2 [Hz], zeta2, e2 [m] (complex, the probe's x), r [-] and the first mode's e1 of ``rig``'s FE model."""
    import numpy as np

    from service.diagnosis.model import nominal_reduced
    from service.physics.faults import SupportAnisotropy
    from service.physics.modal import campbell, unbalance_response

    m = nominal_reduced(rig)
    c0 = campbell(rig, [0.0], n_modes=4)
    ca = campbell(rig, [0.0], n_modes=4, faults=(SupportAnisotropy(ratio=1.2),))
    # sensitivity of each pair's frequency^2 split to the support ratio: ln(split) / ln(1.2)
    s1, s2 = (math.log((ca.freq_hz[0, k + 1] / ca.freq_hz[0, k]) ** 2) / math.log(1.2) for k in (0, 2))
    f2, z2 = float(np.mean(c0.freq_hz[0, 2:4])), float(np.mean(c0.zeta[0, 2:4]))
    sp, X, _ = unbalance_response(rig, np.linspace(0.05, 1.0, 60) * 7000.0)
    W, w0, w2 = sp * 2 * np.pi / 60, m.w0, 2 * np.pi * f2
    g1 = W**2 / (w0**2 - W**2 + 2j * m.zeta * w0 * W)
    g2 = W**2 / (w2**2 - W**2 + 2j * z2 * w2 * W)
    hi = W > 1.5 * w0  # where the first mode's mass line no longer explains the FE Bode
    e2 = complex(np.vdot(g2[hi], X[hi] - m.ecc * g1[hi]) / np.vdot(g2[hi], g2[hi]))
    return {"f2": f2, "zeta2": z2, "e2": e2, "r": s2 / s1, "e1": complex(m.ecc)}


def use_second_mode(P: dict | None):
    """Make ``Run.features`` add the second mode's 1X (``P`` from :func:`second_mode`); None restores it."""
    import numpy as np

    import service.diagnosis.model as M
    from service.diagnosis.features import extract
    from service.diagnosis.reduced import simulate

    if not hasattr(M.Run, "_plain_features"):
        M.Run._plain_features = M.Run.features
    if P is None:
        M.Run.features = M.Run._plain_features
        return

    def features(self, model, seed=None):
        self.evaluations += 1
        x, y = simulate(model, self.phi, self.omega, self.fs, seed=self.seed if seed is None else seed)
        W, w2, a = self.omega, 2 * np.pi * P["f2"], model.aniso * P["r"]
        e2 = P["e2"] * (model.ecc / P["e1"])  # one unbalance drives both modes
        u = e2 * np.exp(1j * self.phi)
        for sign, turn in ((1.0, 1.0), (-1.0, -1j)):  # x: Re(e g e^{j phi}); y: Re(-j e g e^{j phi})
            K = w2**2 * (1 + sign * a)
            part = np.real(turn * u * W**2 / (K - W**2 + 2j * P["zeta2"] * np.sqrt(K) * W))
            if sign > 0:
                x = x + part
            else:
                y = y + part
        return extract(self.t, x, y, self.phi, self.omega, self.bands)

    M.Run.features = features


def fe_case(args) -> dict:
    kind, ratio, seed, *rest = args
    duration = rest[0] if rest else 140.0
    second = bool(rest[1]) if len(rest) > 1 else False
    use_second_mode(second_mode() if second else None)
    from service.diagnosis.diagnose import HARMONIC_FAMILIES, diagnose_record
    from service.diagnosis.score import error, residuals, split
    from service.physics import SpeedProfile, simulate_run
    from service.physics.faults import Preload, SupportAnisotropy

    faults = {"aniso": (SupportAnisotropy(ratio=ratio),), "healthy": (),
              "preload": (Preload(force=40.0, direction=math.pi / 2),)}[kind]
    rec = simulate_run(profile=SpeedProfile((0.0, duration), (0.0, 7000.0)), duration=duration, fs=512.0, seed=seed,
                       faults=faults)
    d = diagnose_record(rec.t, rec.x, rec.y, rec.key, "seed-a")
    held = split(len(d.meas.omega))[1]
    # the same fields bench/diagnose.py --out saves, so --edges can replay FE results as well
    return {"case": f"{kind} {ratio:g} seed {seed}" + (" second mode" if second else ""), "hidden": HIDDEN[kind], "diagnosed": d.cause,
            "basis": d.info["verdict_basis"], "gains": {c.cause: round(c.gain, 4) for c in d.candidates},
            "harmonic_error": {c.cause: round(error(residuals(d.meas, c.features), held, HARMONIC_FAMILIES), 4)
                               for c in d.candidates}
            | {"calibrated": round(error(residuals(d.meas, d.calibrated), held, HARMONIC_FAMILIES), 4)},
            "heldout_calibrated": d.calibration["heldout_error"],
            "after": {c.cause: c.heldout_error_after for c in d.candidates},
            "fit": {k: v for k, v in d.info["fit"].items() if k != "residuals"},
            "gain_min": d.info["gain_min"], "delta_min": d.info["delta_min"],
            "worse_than_nominal": d.calibration["worse_than_nominal"],
            "looseness": next((c.parameters for c in d.candidates if c.cause == "looseness"), None),
            "orbit_scale_um": d.calibration.get("orbit_scale_um")}


def choose(r: dict, edge: float) -> str | None:
    """diagnose._choose on saved numbers."""
    g, h = r["gains"], r["harmonic_error"]
    if not g:
        return None
    best = max(g, key=g.get)
    if best != "support_anisotropy":
        return best
    rivals = [c for c in g if c in ("looseness", "preload") and g[c] >= g[best] - TIE and g[c] >= GAIN_MIN
              and h[c] < (1 - edge) * h[best]]
    return max(rivals, key=g.get) if rivals else best


def verdict(r: dict, edge: float) -> str:
    """The verdict rules of diagnose.diagnose_record on saved numbers."""
    if r["worse_than_nominal"]:
        return "unexplained"
    b = choose(r, edge)
    if b is None:
        return r["diagnosed"]
    after, gain = r["after"][b], r["gains"][b]
    before = after / (1 - gain) if gain < 1 else math.inf
    if gain >= r["gain_min"] and before - after >= r["delta_min"]:
        return b if after <= r["fit"]["candidate_explained_below"] else "unexplained"
    return "none" if r["fit"]["calibrated_explains"] else "unexplained"


def replay(res: list[dict]) -> dict:
    """Right verdicts at each harmonic edge; refused if the present edge does not reproduce the saved ones."""
    same = sum(verdict(r, HARMONIC_EDGE) == r["diagnosed"] for r in res)
    if same != len(res):
        raise SystemExit(f"the replay reproduces {same} of {len(res)} saved verdicts: it no longer matches the code")
    return {"cases": len(res), "present_edge": HARMONIC_EDGE,
            "right_at_edge": {f"{e:.2f}": sum(verdict(r, e) == r["hidden"] for r in res)
                              for e in (0.0, 0.02, 0.05, 0.1, 0.2, 1.0)}}


def summary(res: list[dict]) -> dict:
    return {r["case"]: {"diagnosed": r["diagnosed"], "gains": r["gains"], "harmonic_error": r["harmonic_error"]}
            for r in res}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fe", type=Path, help="diagnose the FE records, write them here")
    ap.add_argument("--edges", type=Path, help="a bench/diagnose.py --out file to replay the tie rule on")
    ap.add_argument("--second-mode", action="store_true", help="--fe with the second mode's 1X added (not in the service)")
    ap.add_argument("--quick", action="store_true", help="one 30 s FE record (seed 11, ratio 1.2) without and with "
                                                         "the second mode, replayed (smoke run)")
    a = ap.parse_args()
    out: dict = {}
    if a.quick:
        res = [fe_case(("aniso", 1.2, 11, 30.0, False)), fe_case(("aniso", 1.2, 11, 30.0, True))]
        out = {"quick": True, "fe": summary(res), "edges": replay(res)}
    if a.fe:
        with ProcessPoolExecutor(2) as ex:
            res = list(ex.map(fe_case, [c + (140.0, a.second_mode) for c in FE_CASES]))
        a.fe.write_text(json.dumps(res, indent=1, default=float))
        out["fe"] = summary(res)
    if a.edges:
        out["edges"] = replay(json.loads(a.edges.read_text()))
    if not out:
        ap.error("give --fe, --edges or --quick")
    print(json.dumps(out, default=float))


if __name__ == "__main__":
    main()
