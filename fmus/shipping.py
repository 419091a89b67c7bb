"""What an FMU ships: the modules of ours its block imports, directly or through our other modules; and the
third-party modules those import (what its host Python needs).

Found by reading the sources (``ast``), never by importing them: ``from plant.arm import ArmPlant`` in a
shipped module ships ``plant/arm.py`` with the package ``__init__.py`` files above it; an FMU whose linux64
binary is ours also ships that binary's Python side (``fmus/bridge.py``, an entry module of its own). Nothing else
goes in: not the build tooling (``fmus/build.py``, the FMI binary's C sources and their builder), not the C
observer, no parameter file (a block's FMU declares its own typed parameters and reads none).
"""
from __future__ import annotations

import ast
import sys
from pathlib import Path
from typing import Iterable


def _module_file(root: Path, module: str) -> Path | None:
    base = root.joinpath(*module.split("."))
    for path in (base.with_suffix(".py"), base / "__init__.py"):
        if path.is_file():
            return path
    return None


def _imported_names(module: str, path: Path) -> list[str]:
    """Dotted names a module imports (``from a.b import c`` gives ``a.b`` and ``a.b.c``), relative ones resolved."""
    names: list[str] = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            names += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names += [node.module] + [f"{node.module}.{alias.name}" for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 1:
            package = module if path.name == "__init__.py" else module.rpartition(".")[0]
            base = f"{package}.{node.module}" if node.module else package
            names += [base] + [f"{base}.{alias.name}" for alias in node.names]
    return names


def import_closure(root: Path, entry_modules: Iterable[str], own_packages: Iterable[str]) -> tuple[set[str], set[str]]:
    """``(our modules, third-party top-level modules)`` that ``entry_modules`` (dotted, under ``root``) import,
    directly or through our other modules; the standard library is left out."""
    own = set(own_packages)
    todo, seen, third_party = list(entry_modules), set(), set()
    while todo:
        module = todo.pop()
        path = _module_file(root, module)
        if module in seen or path is None:
            continue
        seen.add(module)
        for name in _imported_names(module, path):
            top = name.split(".")[0]
            if top in own:
                todo.append(name)
            elif top not in sys.stdlib_module_names and top != "__future__":
                third_party.add(top)
    return seen, third_party


def shipped_files(root: Path, entry_modules: Iterable[str], own_packages: Iterable[str]) -> list[Path]:
    """The source files of :func:`import_closure`'s modules and every package ``__init__.py`` above them;
    sorted, under ``root``."""
    modules, _ = import_closure(root, entry_modules, own_packages)
    files: set[Path] = set()
    for module in modules:
        parts = module.split(".")
        for depth in range(1, len(parts)):  # the packages above it
            init = root.joinpath(*parts[:depth], "__init__.py")
            if init.is_file():
                files.add(init)
        files.add(_module_file(root, module))
    return sorted(files)
