"""Oil whirl with the hydrodynamic bearing (seed-b): subsynchronous near lambda x speed above the
threshold speed (first negative damping in the Campbell diagram), none below."""
import numpy as np

from service.physics import campbell, load_rig, simulate_run


def test_subsynchronous_whirl_appears_above_threshold_only():
    lam = [s for s in load_rig("seed-b").supports if s.node == 15][0].lam
    sp = np.arange(3000.0, 7001.0, 100.0)
    c = campbell("seed-b", sp, n_modes=6)
    unstable = (c.zeta < 0).any(axis=1)
    assert unstable.any() and not unstable[0]
    thr = sp[np.argmax(unstable)]
    res = {}
    for rpm in (0.9 * thr, 1.08 * thr):
        rec = simulate_run("seed-b", "steady", rpm_max=rpm, duration=25.0, force_noise=0.0)
        x = rec.x[-8192:] - rec.x[-8192:].mean()
        X = np.abs(np.fft.rfft(x * np.hanning(len(x))))
        f = np.fft.rfftfreq(len(x), 1 / 512)
        f1 = rpm / 60
        sub = (f > 0.2 * f1) & (f < 0.8 * f1)
        one = X[np.abs(f - f1) < 0.5].max()
        k = np.argmax(np.where(sub, X, 0))
        res[rpm] = (X[k] / one, f[k] / f1)
    (below, _), (above, ratio) = res[0.9 * thr], res[1.08 * thr]
    assert below < 1e-3
    assert above > 1.0
    assert abs(ratio - lam) < 0.1 * lam
