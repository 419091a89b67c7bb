"""coopfmu's FMI 2.0 co-simulation binary (``fmus/native/``), compiled by ``coopfmu build`` into every FMU.

pythonfmu's own linux64 binary does not link libpython (a C/C++ host cannot load it), enforces no FMI state
machine, trusts the host's pointers, makes every Python exception fatal for the whole process, unpickles FMU
states handed in by the host and, left loaded at process exit, decrements a field of memory it already freed
(its ``finalizePythonInterpreter`` destructor runs after its static ``shared_ptr`` was destroyed: the intermittent
``corrupted double-linked list`` abort). ``coopfmu build`` therefore compiles the FMI 2.0 API of
``fmus/native/`` with the machine's C compiler and puts it in each FMU as ``binaries/linux64/<model>.so``; it
drives the FMU's pythonfmu slave through ``fmus/bridge.py``. ``resources/coopfmu_python.cfg`` records the FMU's
identity (GUID, model, script, bridge module) and the Python the FMU was built with (libpython, prefix,
``sys.path``, the third-party modules the shipped code imports); at the first ``fmi2Instantiate`` the binary starts
that Python, or uses the one already running in the host (see ``fmus/native/coopfmu_python.c``).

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
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Mapping, Sequence

from .c_build import CBuildError, CompilerMissing, find_c_compiler, fmi2_include_dir
from .shipping import import_closure

NATIVE_DIR = Path(__file__).resolve().parent / "native"
#: the C sources of the binary (headers beside them)
NATIVE_SOURCES = tuple(sorted(NATIVE_DIR.glob("*.c")))
CONFIG_NAME = "coopfmu_python.cfg"
#: a string compiled into the binary (coopfmu_fmi2.c): how an FMU's linux64 binary is recognised as ours
BINARY_ID = b"coopfmu-fmi2-binary/1"
#: the log categories the binary uses (fmus/native/coopfmu_fmi2.c), declared in every FMU's modelDescription.xml
LOG_CATEGORIES = {
    "logStatusWarning": "messages with status fmi2Warning (on unless fmi2SetDebugLogging turns it off)",
    "logStatusDiscard": "messages with status fmi2Discard (on unless fmi2SetDebugLogging turns it off)",
    "logStatusError": "messages with status fmi2Error: a refused call, a bad argument, an exception of the model "
                      "(on unless fmi2SetDebugLogging turns it off)",
    "logStatusFatal": "messages with status fmi2Fatal: the Python interpreter is unusable (on unless "
                      "fmi2SetDebugLogging turns it off)",
    "logAll": "informational messages of the model (on with loggingOn)",
    "logCalls": "every FMI call with the instance's state and time (only when named in fmi2SetDebugLogging)",
}
#: environment variables the binary reads (documented in docs/importing.md)
OVERRIDES = ("COOPFMU_LIBPYTHON", "COOPFMU_PYTHON_HOME", "COOPFMU_PYTHONPATH")
_ROOT = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class Toolchain:
    """What building the binary needs on this machine; ``problems`` is empty when it can be built."""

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
        problems.append(f"the native binary is built for linux64 only (this is {sys.platform} "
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
    """The Python part of ``resources/coopfmu_python.cfg``: the Python this build ran on, as the binary reads it."""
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
    """Make the FMUs' source hash cover the binary's sources and the Python it records, so that installing a
    compiler, or building from another environment, rebuilds them."""
    tc = toolchain()
    for path in sorted(NATIVE_DIR.glob("*.[ch]")):
        digest.update(path.name.encode() + path.read_bytes())
    digest.update(repr((tc.ok, str(tc.libpython), sys.base_prefix, sys.executable, recorded_path())).encode())


#: warnings are errors: the binary is the FMI boundary of every FMU. Only the fmi2* functions are exported
#: (FMI2_Export is visibility "default"; every FMU carries this same binary, so nothing else of it should be
#: visible to another). While an instance lives the binary holds a reference to itself (coopfmu_fmi2.c,
#: ``hold_library``): a host that closes and reopens it then (ecos) finds it loaded, its registry intact.
CFLAGS = ("-shared", "-fPIC", "-O2", "-std=gnu11", "-fvisibility=hidden", "-Wall", "-Wextra", "-Werror")


def compile_binary(out_dir: Path, tc: Toolchain) -> Path:
    """Compile the binary once for this build; raises RuntimeError with the compiler's output."""
    target = Path(out_dir) / "coopfmu_fmi2.so"
    cmd = [str(tc.compiler), *CFLAGS, f"-I{tc.python_include}", f"-I{tc.fmi_include}", "-o", str(target),
           *map(str, NATIVE_SOURCES), "-ldl", "-lpthread", "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True, encoding="utf-8", errors="replace")
    if proc.returncode != 0 or not target.is_file():
        raise RuntimeError(f"compiling {NATIVE_DIR} failed ({' '.join(cmd)}):\n{proc.stderr}")
    return target


def identity_text(fmu: Path, model_identifier: str, bridge_module: str) -> str:
    """The lines of ``coopfmu_python.cfg`` naming this FMU: the GUID of its modelDescription.xml (fmi2Instantiate
    refuses another), the slave class, the script module pythonfmu wrote, the bridge module (fmus/bridge.py)."""
    from lxml import etree

    with zipfile.ZipFile(fmu) as zf:
        guid = etree.fromstring(zf.read("modelDescription.xml")).get("guid")
        script = zf.read("resources/slavemodule.txt").decode("utf-8").strip()
    if not guid or not script:
        raise RuntimeError(f"{fmu}: its modelDescription.xml has no guid or resources/slavemodule.txt is empty")
    return f"guid={guid}\nmodel={model_identifier}\nscript={script}\nbridge={bridge_module}\n"


def _replace_members(fmu: Path, members: dict[str, bytes], drop: tuple[str, ...] = ()) -> None:
    """Rewrite ``fmu`` with ``members`` added or replaced (mode 0755 for binaries) and ``drop`` left out."""
    tmp = fmu.with_suffix(".native.tmp")
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            if item.filename not in members and item.filename not in drop:
                dst.writestr(item, src.read(item.filename))
        for name, data in members.items():
            info = zipfile.ZipInfo(name, (2024, 1, 1, 0, 0, 0))
            info.external_attr = (0o755 if name.startswith("binaries/") else 0o644) << 16
            info.compress_type = zipfile.ZIP_DEFLATED
            dst.writestr(info, data)
    tmp.replace(fmu)


def install_binary(fmu: Path, model_identifier: str, binary: Path, config: str, bridge_module: str) -> None:
    """Put our binary in ``fmu`` as its linux64 binary (replacing pythonfmu's) and the config in resources."""
    name = f"binaries/linux64/{model_identifier}.so"
    with zipfile.ZipFile(fmu) as zf:
        if name not in zf.namelist():
            raise RuntimeError(f"{fmu}: pythonfmu wrote no {name}")
    cfg = identity_text(fmu, model_identifier, bridge_module) + config
    _replace_members(fmu, {name: binary.read_bytes(), f"resources/{CONFIG_NAME}": cfg.encode("utf-8")})


def pythonfmu_binary() -> Path:
    """pythonfmu's own linux64 binary, as the installed pythonfmu ships it."""
    import pythonfmu

    path = Path(pythonfmu.__file__).parent / "resources" / "binaries" / "linux64" / "libpythonfmu-export.so"
    if not path.is_file():
        raise FileNotFoundError(f"pythonfmu {pythonfmu.__version__} ships no linux64 binary at {path}")
    return path


def with_pythonfmu_binary(fmu: Path, target: Path, model_identifier: str) -> Path:
    """A copy of ``fmu`` whose linux64 binary is pythonfmu's own (the FMU as it was before our binary), to compare
    the two in one run (tests, benchmarks/bench_fmi_overhead.py)."""
    shutil.copy2(fmu, target)
    _replace_members(Path(target), {f"binaries/linux64/{model_identifier}.so": pythonfmu_binary().read_bytes()},
                     drop=(f"resources/{CONFIG_NAME}",))
    return Path(target)


#: the module the binary drives a block's slave through (shipped in every FMU whose binary is ours)
BRIDGE_MODULE = "fmus.bridge"
#: what a pythonfmu script needs beside it to run behind our binary (the bridge imports nothing else of ours)
BRIDGE_FILES = ("bridge.py", "state_codec.py")


def build_script_fmu(script: Path, out_dir: Path, dependencies: Mapping[str, Sequence[str]] | None = None) -> Path:
    """Any pythonfmu slave script as an FMU whose linux64 binary is ours (the tests' FMUs).

    pythonfmu builds it; :data:`BRIDGE_FILES` ship in its resources as a package named after their hash;
    ``dependencies`` (``{output: [inputs]}``) and our log categories go into its modelDescription.xml. Raises
    :class:`~fmus.c_build.CompilerMissing` or RuntimeError when this machine cannot compile the binary.
    """
    from pythonfmu import FmuBuilder

    from .model_description import patch_model_description

    tc = toolchain()
    if not tc.ok:
        raise CompilerMissing(f"cannot build {script} with coopfmu's binary: {'; '.join(tc.problems)}")
    here = Path(__file__).resolve().parent
    digest = hashlib.sha256(b"".join((here / name).read_bytes() for name in BRIDGE_FILES)).hexdigest()[:12]
    package = f"coopfmu_bridge_{digest}"
    with tempfile.TemporaryDirectory(prefix="coopfmu_script_") as tmp:
        folder = Path(tmp) / package
        folder.mkdir()
        (folder / "__init__.py").write_text('"""coopfmu\'s FMI binary bridge, shipped beside a pythonfmu script."""\n',
                                            encoding="utf-8")
        for name in BRIDGE_FILES:
            shutil.copy2(here / name, folder / name)
        fmu = Path(FmuBuilder.build_FMU(Path(script), dest=Path(out_dir), project_files=[folder],
                                        needsExecutionTool=False, canGetAndSetFMUstate=True,
                                        canSerializeFMUstate=True))
        patch_model_description(fmu, dependencies=dependencies, log_categories=LOG_CATEGORIES)
        with zipfile.ZipFile(fmu) as zf:
            from lxml import etree
            identifier = etree.fromstring(zf.read("modelDescription.xml")).find("CoSimulation").get("modelIdentifier")
        assert tc.libpython is not None
        install_binary(fmu, identifier, compile_binary(Path(tmp), tc), config_text(tc.libpython, []),
                       f"{package}.bridge")
    return fmu


def has_loader(fmu: Path) -> bool:
    """Whether ``fmu``'s linux64 binary is ours (with the config it reads)."""
    with zipfile.ZipFile(fmu) as zf:
        names = zf.namelist()
        if f"resources/{CONFIG_NAME}" not in names:
            return False
        binaries = [n for n in names if n.startswith("binaries/linux64/") and n.endswith(".so")]
        return any(BINARY_ID in zf.read(n) for n in binaries)


class NativeBuild:
    """The binary compiled for one ``coopfmu build`` run and the Python config every FMU of it records."""

    def __init__(self, binary: Path, config: str):
        self.binary, self.config = binary, config

    def install(self, fmu: Path, model_identifier: str, bridge_module: str) -> None:
        install_binary(fmu, model_identifier, self.binary, self.config, bridge_module)


def prepare(work_dir: Path, root: Path, entry_modules: Iterable[str], own_packages: Iterable[str]) -> NativeBuild | None:
    """Compile the binary into ``work_dir``, or None when this machine cannot (see :func:`toolchain`)."""
    tc = toolchain()
    if not tc.ok:
        return None
    assert tc.libpython is not None
    binary = compile_binary(work_dir, tc)
    # pythonfmu's builder ships pythonfmu itself in every FMU's resources: it need not be installed
    requires = [m for m in third_party_modules(root, entry_modules, own_packages) if m != "pythonfmu"]
    return NativeBuild(binary, config_text(tc.libpython, requires))
