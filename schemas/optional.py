"""Optional dependencies: which ``pip install 'polewatch[EXTRA]'`` brings which third-party package.

The core install runs the pipeline (edge simulator, worker, store, API); file formats, plots, OPC UA
and fault recognition are extras (pyproject ``[project.optional-dependencies]``), imported lazily
through :func:`require`, so a missing one fails with the extra to install instead of a bare
``ModuleNotFoundError`` deep in a call.
"""
from __future__ import annotations

import importlib
from types import ModuleType

__all__ = ["EXTRAS", "MissingExtra", "require"]

# top-level import name -> extra that installs it
EXTRAS = {
    "asyncua": "opcua",
    "matplotlib": "plots",
    "nptdms": "replay",
    "pyarrow": "replay",
    "sklearn": "recognition",
}


class MissingExtra(ModuleNotFoundError):
    """An optional dependency is not installed; the message names the extra that brings it."""


def missing_extra(package: str, extra: str | None = None) -> MissingExtra:
    """The error to raise for ``package`` (a top-level import name) not being installed."""
    extra = extra or EXTRAS.get(package, package)
    return MissingExtra(f"{package} is not installed; it comes with the optional extra [{extra}]: "
                        f"pip install 'polewatch[{extra}]'", name=package)


def require(module: str, extra: str | None = None) -> ModuleType:
    """Import ``module`` (e.g. ``"pyarrow.parquet"``); if its package is not installed raise
    :class:`MissingExtra` naming ``extra`` (default: from :data:`EXTRAS`). An import error inside
    an installed package is not masked."""
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as exc:
        top = module.split(".")[0]
        if exc.name is None or exc.name.split(".")[0] != top:
            raise
        raise missing_extra(top, extra) from None
