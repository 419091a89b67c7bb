"""The native loader that makes our FMUs usable in hosts without Python (``fmus/native/coopfmu_loader.c``).

pythonfmu's linux64 binary does not link libpython (a C/C++ host cannot load it) and finalizes the
interpreter at exit (which crashes with pinocchio, scipy and numpy loaded). ``coopfmu build`` therefore
compiles our small loader with the machine's C compiler and puts it in each FMU as
``binaries/linux64/<model>.so``; pythonfmu's binary moves beside it as ``<model>_pythonfmu.so``, and
``resources/coopfmu_python.cfg`` records the Python the FMU was built with (libpython, prefix, ``sys.path``,
the third-party modules the shipped code imports). At the first ``fmi2Instantiate`` the loader starts that
Python (or uses the one already running in the host) and forwards every FMI call; see the C file.

Without a C compiler, Python headers or a shared libpython the FMUs keep pythonfmu's binary (they then work
only inside a Python process, as before) and the build says so; ``coopfmu doctor`` explains. The win64
binary is pythonfmu's, unchanged.
"""
from __future__ import annotations

import functools
import hashlib
import json
import os
import platform
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable

from .c_build import CBuildError, CompilerMissing, find_c_compiler, fmi2_include_dir
from .shipping import import_closure

LOADER_SOURCE = Path(__file__).resolve().parent / "native" / "coopfmu_loader.c"
CONFIG_NAME = "coopfmu_python.cfg"
INNER_SUFFIX = "_pythonfmu.so"
#: environment variables the loader reads (documented in docs/importing.md)
OVERRIDES = ("COOPFMU_LIBPYTHON", "COOPFMU_PYTHON_HOME", "COOPFMU_PYTHONPATH")
_ROOT = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class Toolchain:
    """What building the loader needs on this machine; ``problems`` is empty when it can be built."""

    compiler: str | None
    python_include: Path | None
    fmi_include: Path | None
    libpython: Path | None
    problems: tuple[str, ...] = field(default=())

    @property
    def ok(self) -> bool:
        return not self.problems


def _find_compiler() -> str | None:
    try:
        return find_c_compiler()
    except CompilerMissing:
        return None


def find_libpython() -> Path | None:
    """The shared libpython of the running interpreter, or None (a statically linked Python)."""
    names = [sysconfig.get_config_var(v) for v in ("INSTSONAME", "LDLIBRARY")]
    folders = [sysconfig.get_config_var(v) for v in ("LIBDIR", "LIBPL")]
    multiarch = sysconfig.get_config_var("MULTIARCH")
    if folders[0] and multiarch:
        folders.append(os.path.join(folders[0], multiarch))
    for folder in filter(None, folders):
        for name in filter(None, names):
            path = Path(folder) / name
            if name.endswith(".so") or ".so." in name:
                if path.is_file():
                    return path.resolve()
    return None


def toolchain() -> Toolchain:
    """Probe the C compiler, Python.h, the FMI 2.0 headers (shipped with fmpy) and libpython."""
    problems = []
    if sys.platform != "linux" or platform.machine() not in ("x86_64", "AMD64"):
        problems.append(f"the native loader is built for linux64 only (this is {sys.platform} "
                        f"{platform.machine()})")
    compiler = _find_compiler()
    if compiler is None:
        problems.append("no C compiler (cc, gcc or clang on PATH, or $CC); install one, e.g. apt-get install gcc")
    include = Path(sysconfig.get_paths()["include"])
    python_include = include if (include / "Python.h").is_file() else None
    if python_include is None:
        problems.append(f"no Python.h in {include}; install the Python headers (e.g. apt-get install python3-dev)")
    try:
        fmi_include: Path | None = fmi2_include_dir()
    except CBuildError as exc:
        fmi_include = None
        problems.append(f"{exc}; reinstall fmpy")
    libpython = find_libpython()
    if libpython is None:
        problems.append(f"{sys.executable} has no shared libpython (it is linked statically); build with a "
                        f"Python configured with --enable-shared")
    return Toolchain(compiler, python_include, fmi_include, libpython, tuple(problems))


def third_party_modules(root: Path, entry_modules: Iterable[str], own_packages: Iterable[str]) -> list[str]:
    """Top-level modules outside the standard library that ``entry_modules`` (our dotted module names under
    ``root``) import, directly or through our other modules: what an FMU needs installed in its Python."""
    return sorted(import_closure(root, entry_modules, own_packages)[1])


@functools.lru_cache(maxsize=None)
def _interpreter_default_path() -> tuple[str, ...]:
    """``sys.path`` of a fresh start of this interpreter (``-E``: without PYTHONPATH; run from ``/``).

    Not this process's ``sys.path``: a test runner, a Dask worker or a script inserts entries of its own,
    and the FMUs (whose source hash covers this path) would then be rebuilt by every process.
    """
    code = "import json, sys; print(json.dumps(sys.path))"
    proc = subprocess.run([sys.executable, "-E", "-c", code], capture_output=True, text=True,
                          encoding="utf-8", cwd="/", timeout=60, check=True)
    return tuple(json.loads(proc.stdout))


def recorded_path() -> list[str]:
    """The ``sys.path`` an FMU should see: the build interpreter's default one (existing folders and
    archives), without the working folder and this source tree (an FMU runs on the code it ships)."""
    skip = {"", "/", os.getcwd(), str(_ROOT)}
    out: list[str] = []
    for entry in _interpreter_default_path():
        if entry in skip or entry in out or not os.path.exists(entry):
            continue
        if Path(entry).resolve() == _ROOT:
            continue
        out.append(entry)
    return out


def config_text(libpython: Path, requires: Iterable[str]) -> str:
    """``resources/coopfmu_python.cfg``: the Python this build ran on, as the loader reads it."""
    lines = ["# written by coopfmu build: the Python this FMU starts in a host without Python",
             "# (override with COOPFMU_LIBPYTHON, COOPFMU_PYTHON_HOME, COOPFMU_PYTHONPATH; see docs/importing.md)",
             f"python_version={sys.version_info.major}.{sys.version_info.minor}",
             f"libpython={libpython}", f"home={sys.base_prefix}", f"executable={sys.executable}"]
    lines += [f"path={p}" for p in recorded_path()]
    lines += [f"require={name}" for name in requires]
    return "\n".join(lines) + "\n"


def parse_config(text: str) -> dict[str, list[str]]:
    """``{key: [values]}`` of a ``coopfmu_python.cfg``."""
    out: dict[str, list[str]] = {}
    for line in text.splitlines():
        if line.startswith("#") or "=" not in line:
            continue
        key, _, value = line.partition("=")
        out.setdefault(key, []).append(value)
    return out


def update_digest(digest: "hashlib._Hash") -> None:
    """Make the FMUs' source hash cover the loader and the Python it records, so that installing a
    compiler, or building from another environment, rebuilds them."""
    tc = toolchain()
    digest.update(LOADER_SOURCE.read_bytes())
    digest.update(repr((tc.ok, str(tc.libpython), sys.base_prefix, sys.executable, recorded_path())).encode())


def compile_loader(out_dir: Path, tc: Toolchain) -> Path:
    """Compile the loader once for this build; raises RuntimeError with the compiler's output."""
    target = Path(out_dir) / "coopfmu_loader.so"
    cmd = [str(tc.compiler), "-shared", "-fPIC", "-O2", "-Wall", f"-I{tc.python_include}", f"-I{tc.fmi_include}",
           "-o", str(target), str(LOADER_SOURCE), "-ldl", "-lpthread"]
    proc = subprocess.run(cmd, capture_output=True, text=True, encoding="utf-8", errors="replace")
    if proc.returncode != 0 or not target.is_file():
        raise RuntimeError(f"compiling {LOADER_SOURCE} failed ({' '.join(cmd)}):\n{proc.stderr}")
    return target


def install_loader(fmu: Path, model_identifier: str, loader: Path, config: str) -> None:
    """Put the loader in ``fmu`` as its linux64 binary, pythonfmu's binary beside it, the config in resources."""
    binary = f"binaries/linux64/{model_identifier}.so"
    inner = f"binaries/linux64/{model_identifier}{INNER_SUFFIX}"
    tmp = fmu.with_suffix(".native.tmp")
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as dst:
        names = src.namelist()
        if binary not in names:
            raise RuntimeError(f"{fmu}: pythonfmu wrote no {binary}")
        for item in src.infolist():
            data = src.read(item.filename)
            if item.filename == binary:
                moved = zipfile.ZipInfo(inner, item.date_time)
                moved.external_attr, moved.compress_type = item.external_attr, zipfile.ZIP_DEFLATED
                dst.writestr(moved, data)
                ours = zipfile.ZipInfo(binary, item.date_time)
                ours.external_attr, ours.compress_type = item.external_attr, zipfile.ZIP_DEFLATED
                dst.writestr(ours, loader.read_bytes())
            elif item.filename != f"resources/{CONFIG_NAME}":
                dst.writestr(item, data)
        info = zipfile.ZipInfo(f"resources/{CONFIG_NAME}", (2024, 1, 1, 0, 0, 0))
        info.external_attr, info.compress_type = 0o644 << 16, zipfile.ZIP_DEFLATED
        dst.writestr(info, config.encode("utf-8"))
    tmp.replace(fmu)


def has_loader(fmu: Path) -> bool:
    """Whether ``fmu``'s linux64 binary is our loader (pythonfmu's binary shipped beside it)."""
    with zipfile.ZipFile(fmu) as zf:
        names = zf.namelist()
    return any(n.startswith("binaries/linux64/") and n.endswith(INNER_SUFFIX) for n in names) \
        and f"resources/{CONFIG_NAME}" in names


class NativeBuild:
    """The loader compiled for one ``coopfmu build`` run and the config every FMU of it records."""

    def __init__(self, loader: Path, config: str):
        self.loader, self.config = loader, config

    def install(self, fmu: Path, model_identifier: str) -> None:
        install_loader(fmu, model_identifier, self.loader, self.config)


def prepare(work_dir: Path, root: Path, entry_modules: Iterable[str], own_packages: Iterable[str]) -> NativeBuild | None:
    """Compile the loader into ``work_dir``, or None when this machine cannot (see :func:`toolchain`)."""
    tc = toolchain()
    if not tc.ok:
        return None
    assert tc.libpython is not None
    loader = compile_loader(work_dir, tc)
    # pythonfmu's builder ships pythonfmu itself in every FMU's resources: it need not be installed
    requires = [m for m in third_party_modules(root, entry_modules, own_packages) if m != "pythonfmu"]
    return NativeBuild(loader, config_text(tc.libpython, requires))
