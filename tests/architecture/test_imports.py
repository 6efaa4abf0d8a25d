"""The data flows one way through the tree; these rules keep it so.

schemas   imports nothing of ours
edge      imports schemas; service.physics only in edge/sources (the simulator source)
service   never imports edge or polewatch
polewatch the composition root: may import anything
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
OURS = ("schemas", "edge", "service", "polewatch")


def _imports(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(), filename=str(path))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            # `from service import physics` names the module service.physics
            out += [(node.lineno, f"{node.module}.{a.name}") for a in node.names]
    return [(line, mod) for line, mod in out if mod.split(".")[0] in OURS]


def _files(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


def _allowed(package: str, path: Path, module: str) -> bool:
    top = module.split(".")[0]
    if top == package:
        return True
    if package == "schemas":
        return False
    if package == "edge":
        if top == "schemas":
            return True
        return module.startswith("service.physics") and "sources" in path.relative_to(ROOT / "edge").parts
    if package == "service":
        return top == "schemas"
    return True


@pytest.mark.parametrize("package", ["schemas", "edge", "service"])
def test_dependency_direction(package):
    bad = [f"{p.relative_to(ROOT)}:{line} imports {mod}"
           for p in _files(package) for line, mod in _imports(p) if not _allowed(package, p, mod)]
    assert not bad, "imports against the data flow:\n" + "\n".join(bad)


def test_rules_are_checked_on_real_files():
    assert len(_files("service")) > 20 and len(_files("edge")) > 5 and len(_files("schemas")) > 4
