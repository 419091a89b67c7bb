"""The import direction of the architecture (README "Architecture"): foundations below the pure models,
the models below the FMU adapters, the master knowing nothing of robots, the app package on top.

Every ``import``/``from ... import`` of every module (at any depth, also inside functions) is read with
``ast``; a relative import is resolved against its module's package.
"""
from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
OURS = ("foundation", "plant", "controller", "observer", "fmus", "master", "coopfmu")
# package -> our packages it must not import (anything above it)
FORBIDDEN = {
    "foundation": ("plant", "controller", "observer", "fmus", "master", "coopfmu"),
    "plant": ("fmus", "master", "coopfmu"),
    "controller": ("fmus", "master", "coopfmu"),
    "observer": ("fmus", "master", "coopfmu"),
    "fmus": ("master", "coopfmu"),
    "master": ("foundation", "plant", "controller", "observer", "fmus", "coopfmu"),
}
# the generic modules of the foundation that the master (which knows nothing of robots) may use
MASTER_MAY_IMPORT = {"foundation.values"}


def imported_packages(path: Path) -> set[str]:
    """The top-level packages of ours that ``path`` imports."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = path.relative_to(REPO).parts[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name.split(".")[0] for alias in node.names
                         if not (package == "master" and alias.name in MASTER_MAY_IMPORT))
        elif isinstance(node, ast.ImportFrom):
            if package == "master" and not node.level and node.module in MASTER_MAY_IMPORT:
                continue
            found.add(package if node.level else (node.module or "").split(".")[0])
    return found & set(OURS)


def violations(package: str) -> list[str]:
    return [f"{path.relative_to(REPO)} imports {other}"
            for path in sorted((REPO / package).rglob("*.py"))
            for other in sorted(imported_packages(path) & set(FORBIDDEN[package]))]


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_nothing_imports_upward(package):
    assert violations(package) == []


def test_the_check_sees_an_upward_import(tmp_path, monkeypatch):
    """A module of fmus/ importing the app, at module level or inside a function, is caught."""
    fake = tmp_path / "fmus"
    fake.mkdir()
    (fake / "bad.py").write_text("def f():\n    from coopfmu.cosim import run_cosim\n", encoding="utf-8")
    (fake / "worse.py").write_text("import coopfmu.cli as cli\n", encoding="utf-8")
    (fake / "fine.py").write_text("from .adapter import Adapter\nfrom foundation import params\n", encoding="utf-8")
    monkeypatch.setattr(sys.modules[__name__], "REPO", tmp_path)
    assert violations("fmus") == ["fmus/bad.py imports coopfmu", "fmus/worse.py imports coopfmu"]
