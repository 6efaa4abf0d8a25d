"""`polewatch`: the single command-line entry point.

Each module in :mod:`polewatch.commands` adds its sub-commands through ``register(app)``, so a
command lives beside nothing but itself and the CLI needs no edit when one is added.
"""
from __future__ import annotations

import importlib
import pkgutil

import typer

import polewatch.commands
from polewatch import options
from polewatch.logs import setup_logging

app = typer.Typer(no_args_is_help=True, add_completion=False, help="PoleWatch: rotor poles from startups and coastdowns.")


@app.callback()
def _root(log_level: str = options.log_level("warning")) -> None:
    """PoleWatch: rotor poles from startups and coastdowns."""
    # the long-running commands take --log-level themselves (default info) and set it again
    setup_logging(log_level, zenoh=False)


def _register_all() -> None:
    for info in sorted(pkgutil.iter_modules(polewatch.commands.__path__), key=lambda m: m.name):
        module = importlib.import_module(f"polewatch.commands.{info.name}")
        module.register(app)


_register_all()


def main() -> None:
    app()


if __name__ == "__main__":
    main()
