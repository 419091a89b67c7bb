"""``coopfmu doctor [FMU...]``: what a host without Python (a C/C++ tool, OMSimulator, Simulink, ...) needs
to run our FMUs on this machine, and what is wrong.

It checks the machine (can ``coopfmu build`` compile our FMI 2.0 binary here?), then each FMU: is its linux64
binary ours (``fmus/native/``), does it carry a DefaultExperiment, and does the Python it records (or the one the
``COOPFMU_*`` overrides name) exist and import every module the FMU needs, tried in a fresh process with an
empty environment, the way the binary starts it.
"""
from __future__ import annotations

import json
import os
import subprocess
import zipfile
from pathlib import Path
from typing import Sequence

from fmus import native_build as nb

OK, PROBLEM, NOTE = "ok     ", "PROBLEM", "note   "

# Runs in the recorded Python: the binary's sys.path, then every required module imported.
_PROBE = """
import importlib, json, sys
sys.path[:] = json.loads(sys.argv[1]) + [p for p in sys.path if p not in json.loads(sys.argv[1])]
missing = []
for name in json.loads(sys.argv[2]):
    try:
        importlib.import_module(name)
    except BaseException as exc:
        missing.append(f"{name} ({type(exc).__name__}: {exc})")
print(json.dumps({"version": "%d.%d" % sys.version_info[:2], "missing": missing}))
"""


def _moved(path: str, old_home: str, new_home: str) -> str:
    """A recorded path under the recorded prefix moves with COOPFMU_PYTHON_HOME (as in the binary)."""
    if path == old_home or path.startswith(old_home.rstrip("/") + "/"):
        return new_home + path[len(old_home):]
    return path


def effective_config(cfg: dict[str, list[str]], environ: dict[str, str]) -> dict[str, object]:
    """The Python the binary will start: the recorded one with the ``COOPFMU_*`` overrides applied."""
    home, lib = cfg["home"][0], cfg["libpython"][0]
    executable = cfg.get("executable", [""])[0]
    paths = cfg.get("path", [])
    new_home = environ.get("COOPFMU_PYTHON_HOME")
    if new_home:
        lib, executable = _moved(lib, home, new_home), _moved(executable, home, new_home)
        paths, home = [_moved(p, home, new_home) for p in paths], new_home
    if environ.get("COOPFMU_LIBPYTHON"):
        lib = environ["COOPFMU_LIBPYTHON"]
    if "COOPFMU_PYTHONPATH" in environ:
        paths = [p for p in environ["COOPFMU_PYTHONPATH"].split(":") if p]
    return {"python_version": cfg["python_version"][0], "libpython": lib, "home": home, "executable": executable,
            "paths": paths, "requires": cfg.get("require", [])}


def machine_report() -> list[tuple[str, str]]:
    tc = nb.toolchain()
    if tc.ok:
        lines = [(OK, f"coopfmu build compiles coopfmu's FMI 2.0 binary here ({tc.compiler}, {tc.python_include}/Python.h, "
                      f"{tc.libpython})")]
    else:
        lines = [(PROBLEM, f"coopfmu build cannot compile coopfmu's FMI 2.0 binary here, so the FMUs it builds keep "
                           f"pythonfmu's binary and run only inside a Python process: {p}") for p in tc.problems]
    lines += [(NOTE, f"{name}={os.environ[name]} overrides what the FMUs record") for name in nb.OVERRIDES
              if name in os.environ]
    return lines


def _python_report(name: str, py: dict[str, object]) -> list[tuple[str, str]]:
    lib, exe = str(py["libpython"]), str(py["executable"])
    if not Path(lib).is_file():
        return [(PROBLEM, f"{name}: the Python library {lib} does not exist: install Python {py['python_version']} "
                          f"there, or set COOPFMU_LIBPYTHON and COOPFMU_PYTHON_HOME")]
    if not any((Path(p) / "encodings" / "__init__.py").is_file() for p in py["paths"]):  # type: ignore[union-attr]
        return [(PROBLEM, f"{name}: no folder of the Python path holds the standard library: set "
                          f"COOPFMU_PYTHON_HOME or COOPFMU_PYTHONPATH")]
    if not Path(exe).is_file():
        return [(NOTE, f"{name}: {exe} is missing, so the modules were not tried; the library {lib} exists")]
    proc = subprocess.run([exe, "-I", "-c", _PROBE, json.dumps(py["paths"]), json.dumps(py["requires"])],
                          capture_output=True, text=True, encoding="utf-8", env={}, timeout=120)
    if proc.returncode != 0:
        return [(PROBLEM, f"{name}: {exe} failed to start: {proc.stderr.strip()[-500:]}")]
    found = json.loads(proc.stdout.strip().splitlines()[-1])
    lines: list[tuple[str, str]] = []
    if found["version"] != py["python_version"]:
        lines.append((PROBLEM, f"{name}: {exe} is Python {found['version']}, the FMU needs {py['python_version']}"))
    for missing in found["missing"]:
        lines.append((PROBLEM, f"{name}: the Python at {py['home']} cannot import {missing}: install it, or set "
                               f"COOPFMU_PYTHONPATH"))
    if not lines:
        lines.append((OK, f"{name}: Python {found['version']} at {py['home']} imports "
                          f"{', '.join(py['requires']) or 'everything needed'}"))  # type: ignore[arg-type]
    return lines


def fmu_report(fmu: Path) -> list[tuple[str, str]]:
    """What one FMU needs and whether this machine has it."""
    from fmpy import read_model_description
    name = fmu.name
    try:
        md = read_model_description(str(fmu))
        with zipfile.ZipFile(fmu) as zf:
            names = set(zf.namelist())
            cfg_text = zf.read(f"resources/{nb.CONFIG_NAME}").decode("utf-8") \
                if f"resources/{nb.CONFIG_NAME}" in names else None
    except Exception as exc:  # a corrupt archive is a finding to print, not a crash
        return [(PROBLEM, f"{name}: cannot be read as an FMI 2.0 FMU: {type(exc).__name__}: {exc}")]
    ident = md.coSimulation.modelIdentifier if md.coSimulation else md.modelName
    lines: list[tuple[str, str]] = []
    de = md.defaultExperiment
    if de is None or de.stepSize is None:
        lines.append((PROBLEM, f"{name}: no DefaultExperiment step size: rebuild with coopfmu build"))
    else:
        lines.append((OK, f"{name}: DefaultExperiment step {de.stepSize} s, stop {de.stopTime} s"))
    if f"binaries/win64/{ident}.dll" in names:
        lines.append((NOTE, f"{name}: win64 binary is pythonfmu's: on Windows it needs a Python on PATH "
                            f"(see docs/importing.md)"))
    if not nb.has_loader(fmu) or cfg_text is None:
        lines.append((PROBLEM, f"{name}: binaries/linux64/{ident}.so is pythonfmu's own binary: it loads only into a "
                               f"process that already runs Python; rebuild with coopfmu build on a machine with a "
                               f"C compiler"))
        return lines
    lines.append((OK, f"{name}: linux64 binary is coopfmu's FMI 2.0 binary (fmus/native)"))
    return lines + _python_report(name, effective_config(nb.parse_config(cfg_text), dict(os.environ)))


def _fmus(targets: Sequence[Path]) -> list[Path]:
    out: list[Path] = []
    for target in targets:
        out += sorted(target.glob("*.fmu")) if target.is_dir() else [target]
    return out


def run_doctor(targets: Sequence[Path]) -> int:
    """Print the report; exit status 1 when anything is wrong."""
    lines = machine_report()
    fmus = _fmus(targets)
    if not fmus:
        lines.append((PROBLEM, f"no FMUs in {', '.join(map(str, targets))}: run coopfmu build first"))
    for fmu in fmus:
        lines += fmu_report(fmu) if fmu.is_file() else [(PROBLEM, f"{fmu}: no such file")]
    for kind, text in lines:
        print(f"{kind} {text}")
    return 1 if any(kind == PROBLEM for kind, _ in lines) else 0
