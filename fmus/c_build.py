"""Compile an FMI 2.0 co-simulation FMU written in C with the machine's C compiler and zip it.

Used by ``coopfmu build --with-c-observer`` (the velocity observer in C, ``fmus/c_observer/``) and by the tests'
fault-injection FMUs. The FMI 2.0 headers are the ones fmpy ships (``fmpy/c-code``); nothing is downloaded.
A missing compiler and a failed compilation are different errors (both fail a test that needs the FMU).
"""
from __future__ import annotations

import subprocess
import tempfile
import zipfile
from pathlib import Path
from typing import Sequence

from foundation.c_compiler import CompilerMissing, find_c_compiler

C_OBSERVER_DIR = Path(__file__).resolve().parent / "c_observer"
C_OBSERVER_FMU = "CoopfmuCVelocityObserver.fmu"
#: the FMI 2.0 functions all our C FMUs share (those none of them needs), compiled with each
COMMON_SOURCE = C_OBSERVER_DIR / "fmi2_common.c"
# No fused multiply-add: the C observer must round exactly like the Python one (observer.velocity).
CFLAGS = ("-shared", "-fPIC", "-O2", "-std=c99", "-Wall", "-Wextra", "-Werror", "-ffp-contract=off")


class CBuildError(RuntimeError):
    """The C sources of an FMU did not compile, or its modelDescription does not name them."""


def fmi2_include_dir() -> Path:
    """fmpy's copy of the FMI 2.0 headers (fmi2Functions.h, fmi2FunctionTypes.h, fmi2TypesPlatform.h)."""
    import fmpy

    include = Path(fmpy.__file__).resolve().parent / "c-code"
    if not (include / "fmi2Functions.h").is_file():
        raise CBuildError(f"fmpy at {include.parent} ships no FMI 2.0 headers ({include / 'fmi2Functions.h'})")
    return include


def model_identifier(model_description: str) -> str:
    """The ``CoSimulation/@modelIdentifier`` of a modelDescription.xml text (the shared library's name)."""
    from lxml import etree

    root = etree.fromstring(model_description.encode("utf-8"))
    cs = root.find("CoSimulation")
    if cs is None or not cs.get("modelIdentifier"):
        raise CBuildError("modelDescription.xml has no CoSimulation element with a modelIdentifier")
    return cs.get("modelIdentifier")


def build_c_fmu(sources: Sequence[Path], model_description: str, fmu_path: Path) -> Path:
    """Compile ``sources`` and :data:`COMMON_SOURCE` into ``binaries/<platform>/<modelIdentifier>.so``, zip it
    with ``model_description``.

    The archive also carries the sources (``sources/``), as FMI 2.0 recommends. Raises
    :class:`CompilerMissing` or :class:`CBuildError` (with the compiler's messages); nothing is left at
    ``fmu_path`` on failure.
    """
    import fmpy

    cc = find_c_compiler()
    sources = [*map(Path, sources), COMMON_SOURCE]
    ident = model_identifier(model_description)
    fmu_path = Path(fmu_path)
    fmu_path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="coopfmu_cbuild_") as tmp:
        lib = Path(tmp) / f"{ident}{fmpy.sharedLibraryExtension}"
        cmd = [cc, *CFLAGS, f"-I{fmi2_include_dir()}", "-o", str(lib), *map(str, sources), "-lm"]
        proc = subprocess.run(cmd, capture_output=True, text=True, encoding="utf-8")
        if proc.returncode != 0:
            raise CBuildError(f"{' '.join(cmd)} failed (exit {proc.returncode}):\n{proc.stderr.strip()}")
        partial = fmu_path.with_name(fmu_path.name + ".part")
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as zf:
            zf.writestr("modelDescription.xml", model_description)
            zf.write(lib, f"binaries/{fmpy.platform}/{lib.name}")
            for src in sources:
                zf.write(src, f"sources/{src.name}")
        partial.replace(fmu_path)
    return fmu_path


def build_c_observer(out_dir: Path) -> Path:
    """``CoopfmuCVelocityObserver.fmu`` in ``out_dir``: the velocity observer written in C."""
    description = (C_OBSERVER_DIR / "modelDescription.xml").read_text(encoding="utf-8")
    return build_c_fmu([C_OBSERVER_DIR / "coopfmu_c_velocity_observer.c"], description,
                       Path(out_dir) / C_OBSERVER_FMU)
