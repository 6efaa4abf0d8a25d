"""First-principle rotor-bearing model: FE rotor, bearings, malfunctions, transients (seed section 4).

Public API (SI units; rpm only where named so):

    load_rig(name_or_path) -> Rig
        Shipped rigs "seed-a" (two bronze bearings), "seed-b" (bronze + hydrodynamic bearing) from
        service/physics/rigs/*.toml, or any TOML file in that format.

    simulate_run(rig="seed-a", profile="startup", *, rpm_max=7000.0, duration=140.0, fs=512.0,
                 faults=(), noise=0.0, seed=None, force_noise=None, substeps=8, n_modes=12,
                 refresh=8, outputs=()) -> Record
        profile: "startup" | "coastdown" | "steady" | SpeedProfile | callable t[s] -> Omega[rad/s].
        faults: typed faults (Unbalance(...), Looseness(...), ...), "name:param=value,..." strings or
        dicts (see service.physics.faults).
        noise: measurement noise sd relative to each channel's RMS; force_noise [N] broadband force.
        Record: dataclass with arrays t [s], x, y [m] (probe, right bearing), key (0/1 once-per-turn),
        speed_rpm [rpm], angle [rad]; fs, rig, faults, extra. Unpacks as t, x, y, key, speed_rpm.

    RotorStream(rig="seed-a", speed=SpeedProfile.cycle(), fs=512.0, *, faults=(), seed=None,
                force_noise=None, sensor_noise=0.0, substeps=8, n_modes=12, refresh=8, outputs=())
        .next(n) -> dict(t, x, y, key, speed_rpm, angle): the next n samples, state carried between
        calls (drop-in for the skeleton's JeffcottStream.next). .chunks(total, chunk) generator.

    SpeedProfile(times, rpm, period=None); SpeedProfile.named(name, rpm_max, duration);
    SpeedProfile.cycle(rpm_max=7000, ramp=140, hold=20, rest=10)

    campbell(rig="seed-a", speeds_rpm=None, *, rpm_max=7000.0, n_speeds=29, n_modes=8, faults=()) -> Campbell
        Campbell: speed_rpm, freq_hz, zeta, forward (bool), real [1/s] arrays (n_speeds, n_modes);
        .mode(k, whirl) and .to_dict().

    unbalance_response(rig, speeds_rpm=None, *, node=None, faults=(), rpm_max=7000, n_speeds=141)
        -> (speed_rpm, X, Y) complex 1X amplitudes [m] (Bode).

    build_model(rig, faults) -> SystemModel (full-order M, K, C, G, forces, nonlinear elements): each
    fault stamps itself on the model draft (service.physics.assembly).
    Faults (frozen dataclasses, SI fields, validated): Unbalance, SupportAnisotropy, Looseness, Preload,
    Rub, OilWhirl, Misalignment; Fault is their union. parse_fault("name:k=v,...") -> the instance;
    fault_text(f) the inverse; FAULTS name -> class; FAULT_DEFAULTS: names, fields and defaults.

    service.physics.bearings.force(kind, params, x, y, vx, vy, omega) -> (Fx, Fy): the force laws
    (short, long, heuristic, loose, rub) vectorised; bearings.linearised(...) -> (K, C) 2x2.
    service.physics.seed_compare: seed_comparison(), first_mode_hv(rig, faults),
    anisotropy_ratio_for_split(), moment_stiffness_for(f_hz) (docs/model_vs_seed.md).
"""
from service.physics.faults import DEFAULTS as FAULT_DEFAULTS
from service.physics.faults import (
    FAULTS,
    Fault,
    Looseness,
    Misalignment,
    OilWhirl,
    Preload,
    Rub,
    SupportAnisotropy,
    Unbalance,
    fault_text,
    parse_fault,
)
from service.physics.modal import Campbell, campbell, unbalance_response
from service.physics.model import SystemModel, build_model
from service.physics.rig import Rig, load_rig, shipped_rigs
from service.physics.transient import Record, RotorStream, SpeedProfile, simulate_run

__all__ = [
    "Campbell", "FAULTS", "FAULT_DEFAULTS", "Fault", "Looseness", "Misalignment", "OilWhirl", "Preload", "Record", "Rig",
    "RotorStream",
    "Rub", "SpeedProfile", "SupportAnisotropy", "SystemModel", "Unbalance", "build_model", "campbell", "fault_text", "load_rig",
    "parse_fault", "shipped_rigs", "simulate_run", "unbalance_response",
]
