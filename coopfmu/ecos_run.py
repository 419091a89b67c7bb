"""Run an SSP system in ecos (``ecospy``, a C++ SSP/FMI co-simulation engine) and record what our master records.

ecos (github.com/Ecos-platform/ecos, version 0.7) loads the ``.ssp`` itself (components, connections, the
``osp:StepSizeHint`` of a component, the parameter bindings as parameter sets named after their
``ssv:ParameterSet``). What it does differently from libcosim, read in its ``simulation.cpp`` and
``fixed_step_algorithm.cpp``:

* it ignores the SSP's base step: the caller gives it (:func:`simulate` passes the SSP's
  ``osp:FixedStepAlgorithm baseStepSize``);
* it applies the bindings only when asked, ``init(t0, "parameters")`` (our writer names every binding's
  parameter set ``parameters``);
* per base step it steps each component due (set its inputs, ``doStep``, read its outputs), hands every
  connection on, then sets the inputs of *every* component and reads its outputs again. What it hands on is
  what was read right after ``doStep``: on our single-rate export it is a read-after-step engine, like libcosim
  (a direct-feedthrough output acts one base step late). A component that does not step in that base step
  hands on the re-read value next time. On the multi-rate export a 9 ms block steps at the start of its
  interval, to its next sample instant, and then has its inputs set every 1 ms while it stands on that
  instant: its direct-feedthrough outputs follow them, as FMI allows at an instant, and ecos computes another
  system there (tool tips 1.04 mm RMS from the one-sample-late reference, G-robust, measured with the blocks'
  own sample clock). Use the single-rate or the container export with ecos.

Values are read with ``get_real``/``get_integer`` after each macro step, i.e. after ecos' re-read: a
direct-feedthrough output is recorded with the inputs of that instant (as our master records it), while the
value ecos handed on was the one before. ``ecospy`` needs the interpreter's ``libtbb.so.12`` (package ``tbb``)
loaded with ``RTLD_GLOBAL`` before it is imported (:func:`load_ecospy`).

ecos runs the FMUs in the calling process: :func:`run_ecos` runs it in a child process
(``python -m coopfmu.ecos_run SSP --out DIR``), which is also the command line for users. ecos' own C++
command line (``ecos`` in the ``ecospy`` package) runs the same file without Python.
"""
from __future__ import annotations

import ctypes
import os
import sys
from pathlib import Path
from typing import Any, Sequence

from .engines import EngineError, EngineRun, Recording, engine_main, recorded_run, run_in_child

#: the parameter set our SSP writer puts every binding in (master.ssp._write_bindings)
PARAMETER_SET = "parameters"


class EcosError(EngineError):
    """ecos refused the system or a step failed; names the file, the step and ecos' message."""


def _tbb_library() -> Path | None:
    for prefix in dict.fromkeys((sys.prefix, sys.base_prefix)):
        path = Path(prefix) / "lib" / "libtbb.so.12"
        if path.is_file():
            return path
    return None


def load_ecospy() -> Any:
    """Import ``ecospy`` after loading ``libtbb.so.12`` (from this interpreter's prefix) globally.

    Raises:
        EcosError: naming what is missing and how to install it.
    """
    tbb = _tbb_library()
    if tbb is None:
        raise EcosError(f"libtbb.so.12 not found under {sys.prefix}/lib or {sys.base_prefix}/lib "
                        "(pip install tbb)")
    try:
        ctypes.CDLL(str(tbb), mode=ctypes.RTLD_GLOBAL)
        import ecospy
    except Exception as exc:  # ImportError, or OSError from its libecosc.so
        raise EcosError(f"ecospy is not usable: {type(exc).__name__}: {exc} (pip install ecospy tbb)") from exc
    return ecospy


def run_ecos(ssp_path: str | os.PathLike, out_dir: str | os.PathLike, stop_time_s: float | None = None,
             timeout_s: float | None = None, overwrite: bool = False) -> EngineRun:
    """Co-simulate ``ssp_path`` in ecos in a child process; ``results.csv``/``summary.json`` in ``out_dir``
    (a new or empty folder, or a previous run's with ``overwrite``: :mod:`master.run_folder`).

    Raises:
        EcosError: ecos is missing or the run did not complete (the message carries the child's error; the
            rows completed before it stay in ``results.csv``).
    """
    try:
        return run_in_child("coopfmu.ecos_run", "ecos", ssp_path, out_dir, stop_time_s, timeout_s,
                            overwrite=overwrite)
    except EngineError as exc:
        raise EcosError(str(exc)) from None


def simulate(ssp_path: Path, out_dir: Path, stop_time_s: float | None = None) -> dict[str, Any]:
    """Run ``ssp_path`` in ecos in *this* process; write ``results.csv`` and ``summary.json``."""
    return recorded_run("ecos", ssp_path, out_dir, stop_time_s,
                        lambda recording, system: _run(ssp_path, recording, system))


def _run(ssp_path: Path, recording: Recording, system: Any) -> None:
    ecospy = load_ecospy()
    ecospy.EcosLib.set_log_level("warn")
    try:
        simulation = ecospy.EcosSimulation(system.base_step, ssp_path=str(ssp_path))
    except Exception as exc:
        raise EcosError(f"ecos cannot load {ssp_path}: {exc}") from exc
    if not simulation.init(system.start_time, PARAMETER_SET):
        raise EcosError(f"ecos could not initialize {ssp_path}: {ecospy.EcosLib.get_last_error()}")
    readers = _readers(simulation, system.record)
    recording.write(0, [read() for read in readers])
    for k in range(1, system.n_steps + 1):
        simulation.step(system.macro_decimation)
        t = system.time_at(k * system.macro_decimation)
        if abs(simulation.get_time() - t) > 1e-9 * max(1.0, abs(t)):
            raise EcosError(f"ecos is at t = {simulation.get_time()!r} s after macro step {k}, expected {t} s")
        recording.write(k, [read() for read in readers])
    simulation.terminate()


def _readers(simulation: Any, record: Sequence[tuple[str, Any]]) -> list:
    """One value getter per recorded output (``component::variable`` in ecos)."""
    getters = {"Real": simulation.get_real, "Integer": simulation.get_integer}
    readers = []
    for component, var in record:
        if var.type not in getters:
            raise EcosError(f"{component}.{var.name} is {var.type}; the ecos runner records Real and Integer outputs")
        identifier, get = f"{component}::{var.name}", getters[var.type]
        readers.append(lambda identifier=identifier, get=get: get(identifier))
    return readers


def main(argv: Sequence[str] | None = None) -> None:
    engine_main("python -m coopfmu.ecos_run", "ecos", simulate, argv)


if __name__ == "__main__":
    main()
