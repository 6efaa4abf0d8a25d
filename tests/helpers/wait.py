"""Waiting on a condition instead of sleeping a fixed time (one helper for every test area)."""
from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

__all__ = ["wait_until"]


def wait_until(cond: Callable[[], Any], timeout: float = 30.0, step: float = 0.05) -> bool:
    """True as soon as ``cond()`` is truthy, polled every ``step`` s; after ``timeout`` s one last
    look decides. The timeout is a hang guard on a shared machine, not a timing requirement."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(step)
    return bool(cond())
