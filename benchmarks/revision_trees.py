"""Two source trees of coopfmu in one process, and instruction counts, for the benchmarks that compare them.

Timings on a shared machine are noisy, so the benchmarks measure ratios in one process: the tree of another git
revision is exported (``git archive``) and its modules are imported beside this tree's, under the same names
but as separate module objects, and the measurements alternate between the two. Each tree's objects run their
own code because a module keeps its own globals; only third-party modules (numpy, Pinocchio) are shared.

Instruction counts (valgrind's callgrind) do not depend on the load: :func:`callgrind_counts` runs a command
under callgrind and counts only what runs inside :func:`measured`, one count per call of it.
"""
from __future__ import annotations

import importlib
import io
import re
import shutil
import subprocess
import sys
import tarfile
import tempfile
from collections import deque
from pathlib import Path
from types import ModuleType
from typing import Callable, Iterable, Sequence

ROOT = Path(__file__).resolve().parents[1]
#: the top-level packages of the project: a tree's modules are those below them
PACKAGES = ("controller", "coopfmu", "fmus", "foundation", "master", "observer", "plant")
#: the C function of CPython that drains an iterator into a deque(maxlen=0): what callgrind counts
_MEASURED_C_FUNCTION = "consume_iterator"


def export_revision(rev: str, folder: Path) -> Path:
    """The source tree of git revision ``rev`` of this repository, written below ``folder``; returns its root."""
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", "--format=tar", rev], check=True,
                             capture_output=True).stdout
    root = Path(folder) / re.sub(r"[^A-Za-z0-9_.-]", "_", rev)
    root.mkdir(parents=True)
    with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
        # our own repository's archive; the "data" filter (Python >= 3.11.4) also refuses links out of the tree
        tar.extractall(root, **({"filter": "data"} if hasattr(tarfile, "data_filter") else {}))
    return root


def describe_revision(rev: str) -> str:
    """``rev`` with its abbreviated commit, e.g. ``main (bf20c29)``."""
    commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", rev], check=True, capture_output=True,
                            text=True, encoding="utf-8").stdout.strip()
    return rev if rev == commit else f"{rev} ({commit})"


def _project_modules() -> dict[str, ModuleType]:
    return {name: module for name, module in sys.modules.items() if name.split(".")[0] in PACKAGES}


def import_tree(root: Path, names: Sequence[str]) -> dict[str, ModuleType]:
    """The modules ``names`` imported from the source tree at ``root``, beside the ones already imported.

    Every module of the project that ``names`` import is taken from ``root`` too; afterwards ``sys.modules``
    holds this process's own project modules again, so later imports are not affected.
    """
    saved = _project_modules()
    for name in saved:
        del sys.modules[name]
    sys.path.insert(0, str(root))
    try:
        loaded = {name: importlib.import_module(name) for name in names}
        inside = Path(root).resolve()
        stray = [m.__name__ for m in _project_modules().values()
                 if getattr(m, "__file__", None) and not Path(m.__file__).resolve().is_relative_to(inside)]
        if stray:
            raise ImportError(f"modules {stray} did not come from {root}")
    finally:
        sys.path.remove(str(root))
        for name in _project_modules():
            del sys.modules[name]
        sys.modules.update(saved)
    return loaded


def measured(call: Callable[[object], object], arguments: Iterable) -> None:
    """``call(a)`` for each ``a`` of ``arguments``, as one region that :func:`callgrind_counts` counts."""
    deque(map(call, arguments), maxlen=0)


def callgrind_counts(argv: Sequence[str]) -> list[int]:
    """Instructions executed inside each call of :func:`measured` while ``argv`` runs under valgrind's callgrind.

    Raises:
        RuntimeError: if valgrind is not installed or the command fails.
    """
    valgrind = shutil.which("valgrind")
    if valgrind is None:
        raise RuntimeError("valgrind is not installed (apt-get install valgrind): it counts the instructions")
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder) / "callgrind.out"
        proc = subprocess.run([valgrind, "--tool=callgrind", "--collect-atstart=no",
                               f"--toggle-collect={_MEASURED_C_FUNCTION}", f"--dump-after={_MEASURED_C_FUNCTION}",
                               f"--callgrind-out-file={out}", *argv], capture_output=True, text=True,
                              encoding="utf-8")
        if proc.returncode != 0:
            raise RuntimeError(f"{' '.join(argv)} failed under callgrind:\n{proc.stderr[-2000:]}")
        dumps = sorted(Path(folder).glob("callgrind.out.*"), key=lambda p: int(p.suffix[1:]))
        counts = []
        for dump in dumps:
            totals = re.search(r"^totals: (\d+)", dump.read_text(encoding="utf-8"), re.MULTILINE)
            counts.append(int(totals.group(1)) if totals else 0)
    return counts
