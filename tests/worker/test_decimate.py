"""The steady-window decimation of the archive and the order hook (service.worker.decimate): one in N
per point, the same windows in every process, and the points of a fleet out of phase."""
from __future__ import annotations

import subprocess
import sys
from collections import Counter

import pytest

from schemas.wire import TransientState, WindowHeader
from service.worker.archive import ArchivePolicy
from service.worker.decimate import kept, phase
from service.worker.orders import OrdersConfig


def header(machine: str, seq: int, state=TransientState.steady, run_id=None) -> WindowHeader:
    return WindowHeader(site="s", machine=machine, point="p", seq=seq, t0_ns=seq * 10**9, fs=512.0, n=512,
                        channels=["x"], units=["m"], speed_rpm=3000.0, state=state, run_id=run_id)


@pytest.mark.parametrize("every", [1, 3, 10, 60])
def test_one_window_in_n_per_point(every):
    for machine in ("fan-1", "pump-2", "mill-3"):
        picked = [seq for seq in range(600) if kept(header(machine, seq), every)]
        assert len(picked) == 600 // every
        assert all(b - a == every for a, b in zip(picked, picked[1:]))


def test_zero_keeps_none():
    assert not any(kept(header("m", seq), 0) for seq in range(50))


def test_a_fleet_with_aligned_sequences_is_spread_over_the_n_seconds():
    # 1000 machines whose seqs are aligned (started together): the kept windows of each second
    every = 60
    per_second = Counter(seq for i in range(1000) for seq in range(every) if kept(header(f"m{i}", seq), every))
    assert sum(per_second.values()) == 1000
    assert len(per_second) == every and max(per_second.values()) < 3 * 1000 / every  # not 1000 in one second


def test_the_phase_is_the_same_in_another_process():
    # two workers (or a restart) must pick the same windows: no per-process salted hash
    code = "from service.worker.decimate import phase; print(phase('s', 'pump-2', 'p', 60))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={"PYTHONHASHSEED": "12345", "PATH": ""}, cwd=".")
    assert int(out.stdout) == phase("s", "pump-2", "p", 60)


def test_transient_windows_are_always_kept_by_both_policies():
    arch, orders = ArchivePolicy(steady_every=60), OrdersConfig(steady_every=10)
    for seq in range(30):
        for h in (header("m", seq, TransientState.startup), header("m", seq, run_id="r1")):
            assert arch.kind(h) == "transient" and orders.wants(h)
        s = header("m", seq)
        assert (arch.kind(s) == "steady") == kept(s, 60) and orders.wants(s) == kept(s, 10)
