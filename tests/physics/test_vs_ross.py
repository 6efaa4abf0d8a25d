"""Natural frequencies against ROSS (peer FE code: 6 DOF/node Timoshenko) on the same seed-a rotor."""
import numpy as np
import pytest

from service.physics import campbell
from tests.physics.ross_peer import INSTALL, import_ross, ross_rotor

ross = import_ross()
pytestmark = pytest.mark.skipif(ross is None,
                                reason=f"ross-rotordynamics is not installed here (with CI=true this is a failure): {INSTALL}")
# Same beam theory (Timoshenko, rotary inertia, gyroscopics) on the same mesh: the two codes agree to
# 2.6e-6 (measured at 0, 3000, 6000 rpm); 1e-5 leaves room for a solver change, not for a model change.
RTOL = 1e-5


def _first_two_forward(freqs, forward, speed_rpm):
    if speed_rpm == 0:  # forward and backward coincide at rest: one of each pair
        return np.asarray(freqs)[[0, 2]]
    return np.asarray(freqs)[np.asarray(forward)][:2]


@pytest.mark.parametrize("rpm", [0.0, 3000.0])
def test_first_two_forward_frequencies_agree_with_ross(rpm):
    rot = ross_rotor("seed-a")
    m = rot.run_modal(rpm * 2 * np.pi / 60, num_modes=16)
    ref = _first_two_forward(m.wd / (2 * np.pi), np.array([w == "Forward" for w in m.whirl_direction()]), rpm)
    c = campbell("seed-a", [rpm], n_modes=8)
    ours = _first_two_forward(c.freq_hz[0], c.forward[0], rpm)
    np.testing.assert_allclose(ours, ref, rtol=RTOL)
    assert ref[0] > 30 and ref[1] > 150  # the comparison is between real modes, not a degenerate case
