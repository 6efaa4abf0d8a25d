"""polewatch.progress: drawn on a terminal only; stdout and the wrapped values are untouched."""
from __future__ import annotations

import io

from rich.console import Console

from polewatch import progress


def test_off_the_terminal_nothing_is_drawn_and_items_pass_through(capsys):
    with progress.working("x"):
        pass
    assert list(progress.track(iter(range(5)), "n")) == [0, 1, 2, 3, 4]
    out = capsys.readouterr()
    assert out.out == "" and out.err == ""
    assert not progress.enabled()


def test_on_a_terminal_the_bar_counts_and_the_variable_turns_it_off(monkeypatch):
    buf = io.StringIO()
    term = Console(file=buf, force_terminal=True, width=80)
    monkeypatch.setattr(progress, "_console", lambda: term)
    assert progress.enabled()
    assert list(progress.track([1, 2, 3], "items")) == [1, 2, 3]
    assert "3/3" in buf.getvalue()
    monkeypatch.setenv("POLEWATCH_PROGRESS", "0")
    assert not progress.enabled()
