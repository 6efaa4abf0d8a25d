"""Run a background process below the real-time path's CPU priority (the diagnoser, issue #16).

A diagnosis takes a core for seconds; the workers' window-to-alarm path needs its CPU within
milliseconds. Measured with `bench/cluster.py --machines 1000 --transients 20` on 2 cores
(docs/worker-throughput.md): a busy process beside the workers took p99 from 230 ms to 6-11 s with
the lag growing, at nice 10 and even as SCHED_IDLE, because Linux weighs *autogroups* (one per
session, CONFIG_SCHED_AUTOGROUP) against each other before nice and policy apply inside a group:
the PostgreSQL server's session then competes with a group that is always runnable. In a session
of its own with the autogroup's nice at 19 the same load kept up (p99 348 ms). Containers and
systemd units get the same effect from the cgroup's CPU weight (compose `cpu_shares`, systemd
`CPUWeight`), which this does not replace.
"""
from __future__ import annotations

import os
from pathlib import Path

__all__ = ["lower_priority"]

AUTOGROUP = Path("/proc/self/autogroup")


def lower_priority(nice: int) -> list[str]:
    """Lower the calling process' CPU priority by ``nice`` (0-19); what was done, in words.

    Call it before any thread starts: the policy is per thread and new threads inherit it.
    At 19 the process is also SCHED_IDLE (runs only on otherwise idle CPU). When the process leads
    its own session (started with ``setsid``, as a supervisor starts a service) the nice goes on its
    autogroup too, so that it counts against other sessions' processes.
    """
    if not 0 <= nice <= 19:
        raise ValueError(f"nice must be 0-19, not {nice}")
    done: list[str] = []
    if nice == 0 or not hasattr(os, "nice"):
        return done
    # each step may be refused (a container's seccomp profile, a read-only /proc): the process then
    # runs at the priority it has, and says so, rather than not starting
    try:
        os.nice(nice)
        done.append(f"nice +{nice}")
    except OSError as exc:
        done.append(f"nice refused ({exc.strerror})")
    if nice == 19 and hasattr(os, "SCHED_IDLE"):
        try:
            os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
            done.append("SCHED_IDLE")
        except OSError as exc:
            done.append(f"SCHED_IDLE refused ({exc.strerror})")
    if os.getsid(0) == os.getpid() and AUTOGROUP.exists():
        try:
            AUTOGROUP.write_text(str(nice))
            done.append(f"autogroup nice {nice}")
        except OSError as exc:
            done.append(f"autogroup refused ({exc.strerror})")
    return done
