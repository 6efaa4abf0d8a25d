"""Import a module of the product's ``edge`` package from this checkout, by file.

Until tests/ has an ``__init__.py`` (issue #17, tooling), pytest puts ``tests/`` on sys.path and
``import edge`` finds the test package tests/edge, while ``edge.<sub>`` is then resolved by the
venv's editable install (another checkout). Loading the file keeps these tests on this checkout's
code."""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[2]


def edge_module(relpath: str) -> ModuleType:
    name = "pw_checkout_edge_" + relpath.replace("/", "_").removesuffix(".py")
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, ROOT / "edge" / relpath)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        spec.loader.exec_module(mod)
    return sys.modules[name]
