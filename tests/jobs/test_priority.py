"""polewatch.priority: the diagnoser's lower CPU priority, checked on real processes (it changes the
calling process for good, so each case runs in a child)."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PROBE = """
import json, os
from pathlib import Path
from polewatch.priority import lower_priority
done = lower_priority({nice})
ag = Path("/proc/self/autogroup")
print(json.dumps({{"done": done, "nice": os.getpriority(os.PRIO_PROCESS, 0),
                   "policy": os.sched_getscheduler(0), "idle": getattr(os, "SCHED_IDLE", None),
                   "autogroup": ag.read_text() if ag.exists() else None}}))
"""


def probe(nice: int, own_session: bool) -> dict:
    out = subprocess.run([sys.executable, "-c", PROBE.format(nice=nice)], cwd=ROOT, capture_output=True, text=True,
                         check=True, start_new_session=own_session)
    return json.loads(out.stdout)


BASE = os.getpriority(os.PRIO_PROCESS, 0)


def test_zero_changes_nothing():
    r = probe(0, own_session=False)
    assert r["done"] == [] and r["nice"] == BASE and r["policy"] == os.SCHED_OTHER


def test_nice_10_lowers_the_process_only():
    r = probe(10, own_session=False)
    assert r["nice"] == min(19, BASE + 10) and r["policy"] == os.SCHED_OTHER
    assert not any(d.startswith("autogroup") for d in r["done"])  # not a session leader: the shell's group is left alone


@pytest.mark.skipif(not Path("/proc/self/autogroup").exists(), reason="kernel without autogroups")
def test_19_in_its_own_session_is_idle_class_in_a_low_autogroup():
    r = probe(19, own_session=True)
    assert r["nice"] == 19 and r["policy"] == r["idle"]
    assert "SCHED_IDLE" in r["done"] and "autogroup nice 19" in r["done"]
    assert r["autogroup"].strip().endswith("nice 19")


def test_out_of_range_is_refused():
    from polewatch.priority import lower_priority

    with pytest.raises(ValueError, match="0-19"):
        lower_priority(20)


def test_a_refused_step_is_reported_not_raised(monkeypatch):
    # e.g. a container whose seccomp profile refuses sched_setscheduler: the diagnoser still starts
    import polewatch.priority as pr

    def refuse(*_):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(pr.os, "nice", refuse)
    monkeypatch.setattr(pr.os, "sched_setscheduler", refuse)
    monkeypatch.setattr(pr, "AUTOGROUP", Path("/nonexistent/autogroup"))  # never lower this test run's own group
    assert pr.lower_priority(19) == ["nice refused (Operation not permitted)",
                                         "SCHED_IDLE refused (Operation not permitted)"]
