"""The FE rotor's support anisotropy against the looseness candidate (docs/diagnosis.md, "Tuning-set
look at the anisotropy / looseness tie"): the figures of that table, and the tie rule's harmonic
edge replayed on a saved tuning set.

    .venv/bin/python bench/diagnose_fe.py --fe OUT.json          # 8 FE records (140 s), ~3 min on 2 cores
    .venv/bin/python bench/diagnose.py --hidden 20 --duration 60 --seed0 50000 --out TUNE.json
    .venv/bin/python bench/diagnose_fe.py --edges TUNE.json      # verdicts at each harmonic edge
    .venv/bin/python bench/diagnose_fe.py --fe OUT.json --one-mode      # the same with the first mode only
    .venv/bin/python bench/diagnose_fe.py --frozen OUT.json [--one-mode]      # the frozen check set (12 records)
    .venv/bin/python bench/diagnose_fe.py --quick                # smoke run: one 30 s FE record, replayed

The model carries the FE rotor's second bending pair's forced 1X (``service.diagnosis.reduced``,
#14; the default since 24 Dec 2026, docs/diagnosis.md "A second mode at the probe"); ``--one-mode``
diagnoses with ``diagnose_record(..., second_mode=False)``, as the runs logged before that date
(``--second-mode``, which those runs name, is now the default and changes nothing).

Prints one JSON line (``fe``: case -> verdict, gains, harmonic errors; ``edges``: right verdicts per
edge); the per-case detail goes to the ``--fe`` file.

``--edges`` replays ``service.diagnosis.diagnose.pick`` and ``verdict`` (the code's own functions) on the gains and
harmonic errors ``bench/diagnose.py --out`` saves; it first checks that at the present
``HARMONIC_EDGE`` it reproduces every saved verdict (a replay that drifted from the code is refused).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from service.diagnosis.diagnose import GAIN_MIN, HARMONIC_EDGE, NONLINEAR_RIVALS, TIE, pick, significant
from service.diagnosis.diagnose import verdict as rule

HIDDEN = {"aniso": "support_anisotropy", "healthy": "none", "preload": "preload", "loose": "looseness"}
FE_CASES = [("aniso", 1.2, s) for s in (11, 12, 13)] + [("aniso", 1.5, 11), ("aniso", 2.0, 12),
                                                       ("healthy", 1.0, 11), ("healthy", 1.0, 12), ("preload", 1.0, 11)]
# Frozen check set, written down on 18 Dec 2026 before any of it was run: seeds never used for the
# table above nor for tuning; a rule or model change is judged here once, and every run is logged
# in docs/diagnosis.md. Do not tune on it.
FE_FROZEN = ([("aniso", r, s) for r in (1.2, 1.5, 2.0) for s in (21, 22)]
             + [("healthy", 1.0, s) for s in (21, 22)] + [("preload", 1.0, s) for s in (21, 22)]
             + [("loose", 1.0, s) for s in (21, 22)])


def replay_fields(d) -> dict:
    """What ``--edges`` replays from a saved case of a Diagnosis ``d`` (kept with its features): the
    verdict, every candidate's gain, held-out error and harmonic error (and the calibrated model's),
    the thresholds. ``bench/diagnose.py --out`` saves the same fields."""
    from service.diagnosis.diagnose import HARMONIC_FAMILIES
    from service.diagnosis.score import error, residuals, split

    held = split(len(d.meas.omega))[1]

    def harmonic(features) -> float:
        return round(error(residuals(d.meas, features), held, HARMONIC_FAMILIES), 4)

    return {"diagnosed": d.cause, "basis": d.info["verdict_basis"],
            "gains": {c.cause: round(c.gain, 4) for c in d.candidates},
            "harmonic_error": {c.cause: harmonic(c.features) for c in d.candidates} | {"calibrated": harmonic(d.calibrated)},
            "heldout_calibrated": d.calibration["heldout_error"],
            "after": {c.cause: c.heldout_error_after for c in d.candidates},
            "fit": {k: v for k, v in d.info["fit"].items() if k != "residuals"},
            "gain_min": d.info["gain_min"], "delta_min": d.info["delta_min"],
            "worse_than_nominal": d.calibration["worse_than_nominal"]}


def fe_case(args) -> dict:
    kind, ratio, seed, duration, second = args
    from service.diagnosis.diagnose import diagnose_record
    from service.physics import SpeedProfile, simulate_run
    from service.physics.faults import Looseness, Preload, SupportAnisotropy

    faults = {"aniso": (SupportAnisotropy(ratio=ratio),), "healthy": (),
              "preload": (Preload(force=40.0, direction=math.pi / 2),),
              "loose": (Looseness(axes=2),)}[kind]  # vertical only, at the default bearing node (a dead zone)
    rec = simulate_run(profile=SpeedProfile((0.0, duration), (0.0, 7000.0)), duration=duration, fs=512.0, seed=seed,
                       faults=faults)
    d = diagnose_record(rec.t, rec.x, rec.y, rec.key, "seed-a", second_mode=second)
    return {"case": f"{kind} {ratio:g} seed {seed}" + (" second mode" if second else ""), "hidden": HIDDEN[kind],
            "looseness": next((c.parameters for c in d.candidates if c.cause == "looseness"), None),
            "orbit_scale_um": d.calibration.get("orbit_scale_um")} | replay_fields(d)


def choose(r: dict, edge: float, evidence: float | None = None, both_ways: bool = False,
           reverse: tuple[float, float] | None = None) -> str | None:
    """``diagnose.pick`` on saved numbers. Variants (not the code's rule): ``evidence``: the nonlinear
    rival must also beat the calibrated model's harmonic error by that fraction (a rival without it
    is given no harmonic error, so it cannot take the tie); ``both_ways``: also a nonlinear best
    without that evidence goes to a support_anisotropy within the tie (the candidate that needs no
    harmonics the record does not show); ``reverse = (tie, edge)``: a nonlinear best whose gain is
    within ``tie`` of a significant support_anisotropy keeps the verdict only if its harmonic error is
    below the anisotropy's by more than ``edge`` (the present rule's test, run the other way)."""
    g, h = r["gains"], dict(r["harmonic_error"])
    if reverse is not None:
        b, a = (max(g, key=g.get) if g else None), "support_anisotropy"
        rt, re = reverse
        if b in NONLINEAR_RIVALS and a in g and a in h and b in h and g[a] >= GAIN_MIN and g[a] >= g[b] - rt \
                and not h[b] < (1 - re) * h[a]:
            return a
    if evidence is not None:
        h = {c: v for c, v in h.items() if c not in NONLINEAR_RIVALS or v < (1 - evidence) * h["calibrated"]}
    best = max(g, key=g.get) if g else None
    a = "support_anisotropy"
    if both_ways and evidence is not None and best in NONLINEAR_RIVALS and best not in h and a in g \
            and g[a] >= g[best] - TIE and g[a] >= GAIN_MIN:
        return a
    return pick(g, h, edge)


def verdict(r: dict, edge: float, evidence: float | None = None, both_ways: bool = False,
            reverse: tuple[float, float] | None = None) -> str:
    """``diagnose.significant`` and ``diagnose.verdict`` on saved numbers (the held-out error before a
    candidate is not saved per candidate: it follows from its gain and its error after)."""
    b = choose(r, edge, evidence, both_ways, reverse)
    after = r["after"][b] if b is not None else math.inf
    gain = r["gains"][b] if b is not None else 0.0
    before = after / (1 - gain) if gain < 1 else math.inf
    named = b if b is not None and significant(gain, before, after, r["gain_min"], r["delta_min"]) else None
    return rule(named, after, worse_than_nominal=r["worse_than_nominal"],
                candidate_below=r["fit"]["candidate_explained_below"],
                calibrated_explains=r["fit"]["calibrated_explains"])[0]


def replay(res: list[dict]) -> dict:
    """Right verdicts at each harmonic edge; refused if the present edge does not reproduce the saved ones."""
    same = sum(verdict(r, HARMONIC_EDGE) == r["diagnosed"] for r in res)
    if same != len(res):
        raise SystemExit(f"the replay reproduces {same} of {len(res)} saved verdicts: it no longer matches the code")
    return {"cases": len(res), "present_edge": HARMONIC_EDGE,
            "right_at_edge": {f"{e:.2f}": sum(verdict(r, e) == r["hidden"] for r in res)
                              for e in (0.0, 0.02, 0.05, 0.1, 0.2, 1.0)},
            # the tie rule asking the nonlinear rival for harmonic evidence against the calibrated model
            "right_with_evidence": {f"{m:.2f}": _by_hidden(res, m, False) for m in EVIDENCE},
            "right_with_evidence_both_ways": {f"{m:.2f}": _by_hidden(res, m, True) for m in EVIDENCE},
            # a nonlinear best within a tie of the anisotropy needs the harmonic edge over it, too
            "right_with_reverse_tie": {f"{t:.2f}/{e:.2f}": _by_hidden(res, None, False, (t, e)) for t in REVERSE_TIE
                                       for e in REVERSE_EDGE}}


EVIDENCE = (0.0, 0.05, 0.1, 0.15, 0.2, 0.3)
REVERSE_TIE = (0.01, 0.02, 0.05, TIE)
REVERSE_EDGE = (0.0, 0.05, 0.1)


def _by_hidden(res: list[dict], evidence: float | None, both_ways: bool, reverse=None) -> dict:
    out: dict = {"all": 0}
    for r in res:
        ok = verdict(r, HARMONIC_EDGE, evidence, both_ways, reverse) == r["hidden"]
        out["all"] += ok
        out[r["hidden"]] = out.get(r["hidden"], 0) + ok
    return out


def summary(res: list[dict]) -> dict:
    return {r["case"]: {"diagnosed": r["diagnosed"], "gains": r["gains"], "harmonic_error": r["harmonic_error"]}
            for r in res}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fe", type=Path, help="diagnose the FE records, write them here")
    ap.add_argument("--frozen", type=Path, help="diagnose the frozen check set (FE_FROZEN), write it here")
    ap.add_argument("--edges", type=Path, help="a bench/diagnose.py --out file to replay the tie rule on")
    ap.add_argument("--second-mode", dest="second_mode", action="store_true", default=True,
                    help="diagnose with the model's second mode (the default; kept for old command lines)")
    ap.add_argument("--one-mode", dest="second_mode", action="store_false",
                    help="diagnose with the first mode only (the runs logged before 24 Dec 2026)")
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
    if a.frozen:
        with ProcessPoolExecutor(2) as ex:
            res = list(ex.map(fe_case, [c + (140.0, a.second_mode) for c in FE_FROZEN]))
        a.frozen.write_text(json.dumps(res, indent=1, default=float))
        out["frozen"] = summary(res) | {"right": sum(r["diagnosed"] == r["hidden"] for r in res), "cases": len(res)}
    if a.edges:
        out["edges"] = replay(json.loads(a.edges.read_text()))
    if not out:
        ap.error("give --fe, --frozen, --edges or --quick")
    print(json.dumps(out, default=float))


if __name__ == "__main__":
    main()
