"""Progress on stderr for the long commands (simulate, classify train, diagnose, plot figures).

Shown only when stderr is a terminal (never in pipes, logs, CI or tests) and not turned off with
``POLEWATCH_PROGRESS=0``; stdout, where the commands print their JSON, is never touched.

    with working("simulating 140 s of seed-a"):      # spinner and elapsed time
        rec = simulate_run(...)
    for name in track(names, "figures"):             # bar, n of N, elapsed time
        ...
"""
from __future__ import annotations

import os
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from typing import TypeVar

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

__all__ = ["enabled", "track", "working"]

T = TypeVar("T")


def _console() -> Console:
    return Console(stderr=True)


def enabled(console: Console | None = None) -> bool:
    """Whether progress is drawn: stderr is a terminal and ``POLEWATCH_PROGRESS`` is not ``0``."""
    if os.environ.get("POLEWATCH_PROGRESS", "1") == "0":
        return False
    return (console or _console()).is_terminal


@contextmanager
def working(description: str) -> Iterator[None]:
    """A spinner with the elapsed time while the block runs (a no-op when not :func:`enabled`)."""
    console = _console()
    if not enabled(console):
        yield
        return
    with Progress(SpinnerColumn(), TextColumn("{task.description}"), TimeElapsedColumn(),
                  console=console, transient=True) as p:
        p.add_task(description, total=None)
        yield


def track(items: Iterable[T] | Sequence[T], description: str, total: int | None = None) -> Iterator[T]:
    """Yield ``items`` while drawing a bar (n of ``total``, default ``len(items)``) and the elapsed time."""
    console = _console()
    if not enabled(console):
        yield from items
        return
    if total is None and isinstance(items, Sequence):
        total = len(items)
    with Progress(SpinnerColumn(), TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TimeElapsedColumn(), console=console, transient=True) as p:
        task = p.add_task(description, total=total)
        for item in items:
            yield item
            p.advance(task)
