"""The import direction of the architecture (README "Architecture"): foundations below the pure models,
the models below the FMU adapters, the master knowing nothing of robots, the app package on top.

Every ``import``/``from ... import`` of every module (at any depth, also inside functions) is read with
``ast``; a relative import is resolved against its module's package.
"""
from __future__ import annotations

import ast
import re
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
MASTER_MAY_IMPORT = {"foundation.values", "foundation.c_compiler"}


def imported_packages(path: Path, allowed: bool = False) -> set[str]:
    """The top-level packages of ours that ``path`` imports (with ``allowed``, also the generic foundation
    modules the master may use)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = path.relative_to(REPO).parts[0]
    exempt = set() if allowed or package != "master" else MASTER_MAY_IMPORT
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name.split(".")[0] for alias in node.names if alias.name not in exempt)
        elif isinstance(node, ast.ImportFrom):
            if not node.level and node.module in exempt:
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


def readme_import_graph() -> dict[str, set[str]]:
    """The README's import-graph table: package -> the packages of ours it imports."""
    text = (REPO / "README.md").read_text(encoding="utf-8")
    table = text.split("<!-- import-graph -->", 1)[1].split("<!-- /import-graph -->", 1)[0]
    graph = {}
    for line in [line for line in table.splitlines() if line.startswith("|")][2:]:   # after header and rule
        package, imports = (cell.strip() for cell in line.strip().strip("|").split("|"))
        graph[package.strip("`")] = {name for name in re.findall(r"`(\w+)`", imports)} - {package.strip("`")}
    return graph


def test_the_readme_draws_the_import_graph_as_it_is():
    """README "Architecture": each package's line lists exactly the packages of ours it imports."""
    observed = {package: set().union(*(imported_packages(p, allowed=True) for p in (REPO / package).rglob("*.py")))
                - {package} for package in OURS}
    assert readme_import_graph() == observed


def master_import_graph(root: Path = REPO) -> dict[str, set[str]]:
    """Module of master/ -> the modules of master/ it imports (at module level or inside a function)."""
    graph: dict[str, set[str]] = {}
    for path in sorted((root / "master").glob("*.py")):
        found: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
            if isinstance(node, ast.ImportFrom) and node.level == 1:
                found.update([node.module] if node.module else [a.name for a in node.names])
            elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("master."):
                found.add(node.module.split(".")[1])
            elif isinstance(node, ast.Import):
                found.update(a.name.split(".")[1] for a in node.names if a.name.startswith("master."))
        graph[path.stem] = {m.split(".")[0] for m in found} - {path.stem}
    return graph


def import_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` (as a path that returns to its start), or None."""
    state: dict[str, int] = {}  # 1 = on the path, 2 = done

    def visit(node: str, path: list[str]) -> list[str] | None:
        state[node] = 1
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            if nxt not in state and (cycle := visit(nxt, path + [nxt])):
                return cycle
        state[node] = 2
        return None

    for start in sorted(graph):
        if start not in state and (cycle := visit(start, [start])):
            return cycle
    return None


def test_master_has_no_import_circle():
    """Issue 18: algorithm.py, system.py and ssp.py were tied in a circle through two tuples of names (ssp.py
    imported the algorithm's choices inside a function)."""
    graph = master_import_graph()
    assert {"algorithm", "system", "ssp", "run", "observers"} <= set(graph)
    assert import_cycle(graph) is None, import_cycle(graph)


def test_the_circle_check_sees_a_circle_inside_a_function(tmp_path):
    (tmp_path / "master").mkdir()
    (tmp_path / "master" / "a.py").write_text("from .b import x\n", encoding="utf-8")
    (tmp_path / "master" / "b.py").write_text("def f():\n    from .a import y\n", encoding="utf-8")
    (tmp_path / "master" / "c.py").write_text("from . import a\n", encoding="utf-8")
    assert import_cycle(master_import_graph(tmp_path)) == ["a", "b", "a"]
