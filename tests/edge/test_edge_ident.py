"""Edge-side identification: the agent publishes only pole frames, and they find the known mode."""
import numpy as np

from edge.agent import Agent, AgentConfig
from edge.buffer import Buffer
from edge.sources.sim import SimSource
from polewatch.commands.edge import make_identifier
from schemas import keys
from schemas.poles import PoleFrame
from service.physics.jeffcott import Jeffcott, JeffcottStream
from tests.edge.conftest import wait_matched, wait_until

F_N = 44.0  # Hz, the Jeffcott rotor's natural frequency


def test_poles_only_agent_finds_the_jeffcott_mode(zenoh_pair):
    a, b = zenoh_pair
    frames, windows = [], []
    s1 = b.declare_subscriber(keys.ALL_POLES, lambda s: frames.append(PoleFrame.model_validate_json(s.payload.to_bytes())))
    s2 = b.declare_subscriber(keys.ALL_WINDOWS, lambda s: windows.append(1))

    def steady(t):
        return np.full(np.shape(t), 1500 * 2 * np.pi / 60)  # 25 Hz, away from the mode

    src = SimSource(512.0, duration=20.0, fn=JeffcottStream(Jeffcott(f_n=F_N, zeta=0.05), 512.0, speed=steady, seed=3).next)
    cfg = AgentConfig(site="s1", machine="m1", point="p1", rate=0, poles_only=True)
    agent = Agent(src, a, cfg, Buffer(), identifier=make_identifier(order=2, harmonics=2))
    try:
        wait_matched(a, keys.poles_key("s1", "m1", "p1"))
        res = agent.run()
        assert wait_until(lambda: len(frames) == 2 * res.kept, 60.0)
    finally:
        s1.undeclare()
        s2.undeclare()
        agent.close()
    assert windows == [] and res.published == 0
    assert sorted({f.seq for f in frames}) == list(range(res.kept))
    assert {f.channel for f in frames} == {"x", "y"}
    f_est = [p.f_hz for f in frames if f.seq >= 5 for p in f.poles if p.harmonic == 0]
    assert len(f_est) >= 20
    assert abs(np.median(f_est) - F_N) < 0.05 * F_N
