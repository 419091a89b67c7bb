"""Every text file our code opens names its encoding.

Inside a host with no ``LANG`` (a service, a container, ``env -i``) Python's default encoding is ASCII, and
an FMU failed to read its parameter file (it holds ``§``). This scans every Python file of the repository for
``open``/``read_text``/``write_text`` in text mode and ``subprocess`` calls with ``text=True`` that do not
pass ``encoding=``.
"""
from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
#: objects whose ``open`` is not the built-in one (zip members are bytes)
_BINARY_OPENERS = ("zf", "zin", "zout", "zipfile", "tarfile")


def _mode(call: ast.Call) -> str | None:
    if len(call.args) >= 2 and isinstance(call.args[1], ast.Constant):
        return str(call.args[1].value)
    for kw in call.keywords:
        if kw.arg == "mode" and isinstance(kw.value, ast.Constant):
            return str(kw.value.value)
    return None


def _opens_text_without_encoding(call: ast.Call) -> bool:
    if any(kw.arg == "encoding" for kw in call.keywords):
        return False
    func = call.func
    name = func.attr if isinstance(func, ast.Attribute) else func.id if isinstance(func, ast.Name) else ""
    if name in ("read_text", "write_text"):
        return True
    if name == "open":
        if isinstance(func, ast.Attribute) and isinstance(func.value, ast.Name) and func.value.id in _BINARY_OPENERS:
            return False
        mode = _mode(call)
        return mode is None or "b" not in mode
    if name in ("run", "Popen", "check_output"):
        return any(kw.arg in ("text", "universal_newlines") for kw in call.keywords)
    return False


def test_every_text_file_is_opened_with_an_explicit_encoding():
    offenders = []
    for path in sorted(REPO.rglob("*.py")):
        if any(part.startswith(".") or part in ("build", "__pycache__") for part in path.relative_to(REPO).parts):
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
            if isinstance(node, ast.Call) and _opens_text_without_encoding(node):
                offenders.append(f"{path.relative_to(REPO)}:{node.lineno}: {ast.unparse(node)[:80]}")
    assert not offenders, "text opened without encoding=:\n" + "\n".join(offenders)
