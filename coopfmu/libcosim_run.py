"""Run an SSP system in libcosim (Open Simulation Platform, ``libcosimpy``) and record what our master records.

The second engine our systems are checked on. :func:`run_libcosim` loads the ``.ssp`` with
``CosimExecution.from_ssp_file`` (libcosim applies the parameter bindings and the ``osp:StepSizeHint`` step
sizes itself), steps it with its fixed-step algorithm and writes ``results.csv`` with the columns, rows and
number format of :func:`master.run.run_system`: ``time`` and every output ``component.variable`` in the
order our master records them, one row per macro step (the least common multiple of the component steps)
including the start time. So the two CSVs compare column by column.

Semantics of libcosim's fixed-step algorithm (what our master's ``--feedthrough delay`` reproduces): every
component steps at its own step; outputs are read only after ``doStep`` and handed to the connected inputs
before the receivers' next step; a direct-feedthrough output is never re-evaluated at a communication point
after its inputs change (libcosim ``fixed_step_algorithm``).

libcosim runs FMUs in the calling process, and every pythonfmu FMU in a process shares one interpreter and
``sys.modules``: :func:`run_libcosim` therefore runs the engine in a child process
(``python -m coopfmu.libcosim_run``), which is also the command line for users.

Time grid: row ``k`` is at ``t0 + k*H`` from the integer counter ``k``; after every macro step the engine's own
clock (integer nanoseconds) is checked against it.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from master.options import folder_path, positive_seconds
from master.results import ResultsWriter
from master.run_folder import OutputFolderError, RunFolder

from .results import read_csv, write_json_atomic

NS_PER_S = 1_000_000_000
_PACKAGE_ROOT = Path(__file__).resolve().parent.parent


class LibcosimError(RuntimeError):
    """libcosim refused the system or a step failed; names the file, the step and libcosim's message."""


def libcosim_missing_reason() -> str | None:
    """Why libcosim cannot run here (``None`` when ``libcosimpy`` imports and finds its C library)."""
    try:
        from libcosimpy.CosimExecution import CosimExecution  # noqa: F401
    except Exception as exc:  # ImportError, or OSError from the bundled libcosimc
        return f"libcosimpy is not usable: {type(exc).__name__}: {exc} (pip install libcosimpy)"
    return None


@dataclass
class LibcosimRun:
    """What :func:`run_libcosim` returns: the child's ``summary.json`` and the columns of its ``results.csv``."""

    summary: dict[str, Any]
    columns: dict[str, np.ndarray]
    out_dir: Path


def run_libcosim(ssp_path: str | os.PathLike, out_dir: str | os.PathLike, stop_time_s: float | None = None,
                 timeout_s: float | None = None, overwrite: bool = False) -> LibcosimRun:
    """Co-simulate ``ssp_path`` in libcosim in a child process; ``results.csv``/``summary.json`` in ``out_dir``
    (a new or empty folder, or a previous run's with ``overwrite``: :mod:`master.run_folder`).

    Raises:
        LibcosimError: libcosimpy is missing, or the run did not complete (the message carries the child's
            error; the rows completed before it stay in ``results.csv``).
    """
    reason = libcosim_missing_reason()
    if reason is not None:
        raise LibcosimError(reason)
    out = Path(out_dir)
    command = [sys.executable, "-m", "coopfmu.libcosim_run", str(Path(ssp_path).resolve()), "--out", str(out.resolve())]
    if stop_time_s is not None:
        command += ["--stop-time", repr(float(stop_time_s))]
    if overwrite:
        command.append("--overwrite")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(_PACKAGE_ROOT), os.environ.get("PYTHONPATH", "")]),
               PYTHONUTF8="1")
    proc = subprocess.run(command, capture_output=True, text=True, encoding="utf-8", timeout=timeout_s, env=env,
                          cwd=str(_PACKAGE_ROOT))
    summary_path = out / "summary.json"
    if not summary_path.is_file():
        raise LibcosimError(f"libcosim run of {ssp_path} wrote no {summary_path} (exit code {proc.returncode}):\n"
                            f"{proc.stderr[-4000:]}")
    with open(summary_path, encoding="utf-8") as f:
        summary = json.load(f)
    if summary.get("status") != "completed":
        raise LibcosimError(f"libcosim run of {ssp_path} {summary.get('status')}: {summary.get('error')}\n"
                            f"{proc.stderr[-4000:]}")
    return LibcosimRun(summary=summary, columns=read_csv(out / "results.csv"), out_dir=out)


# ----------------------------------------------------------------------------
# the child process: libcosim in this interpreter
# ----------------------------------------------------------------------------


@dataclass
class _Recorded:
    """One recorded output: its column name, libcosim slave index and value reference, and FMI type."""

    column: str
    slave: int
    reference: int
    type: str


_OBSERVER_GETTERS = {"Real": "last_real_values", "Integer": "last_integer_values"}


def _recorded_outputs(execution: Any, record: Sequence[tuple[str, Any]], ssp: Path) -> list[_Recorded]:
    """Map our master's record list (component, VariableInfo) to libcosim slaves and value references."""
    slaves = {info.name.decode(): info.index for info in execution.slave_infos()}
    recorded = []
    for component, var in record:
        if var.type not in _OBSERVER_GETTERS:
            raise LibcosimError(f"{ssp}: {component}.{var.name} is {var.type}; the libcosim runner records Real "
                                "and Integer outputs")
        if component not in slaves:
            raise LibcosimError(f"{ssp}: libcosim has no component {component!r} (it has {sorted(slaves)})")
        references = {v.name.decode(): v.reference for v in execution.slave_variables(slaves[component])}
        if var.name not in references:
            raise LibcosimError(f"{ssp}: libcosim's {component} has no variable {var.name!r}")
        recorded.append(_Recorded(f"{component}.{var.name}", slaves[component], references[var.name], var.type))
    return recorded


def _groups(recorded: Sequence[_Recorded]) -> list[tuple[int, str, list[int], list[int]]]:
    """(slave, type, value references, column positions): one observer call per slave and type."""
    by: dict[tuple[int, str], tuple[list[int], list[int]]] = {}
    for position, r in enumerate(recorded):
        refs, positions = by.setdefault((r.slave, r.type), ([], []))
        refs.append(r.reference)
        positions.append(position)
    return [(slave, type_, refs, positions) for (slave, type_), (refs, positions) in by.items()]


def _last_values(observer: Any, groups, n: int) -> list[float]:
    row = [0.0] * n
    for slave, type_, refs, positions in groups:
        for position, value in zip(positions, getattr(observer, _OBSERVER_GETTERS[type_])(slave, refs)):
            row[position] = value
    return row


def _initial_values(series: Any, recorded: Sequence[_Recorded]) -> list[float]:
    """The values at the start time: step 0 of a time-series observer, libcosim's post-initialization sample."""
    from ctypes import POINTER, c_double, c_int, c_int64, c_size_t, c_uint32

    from libcosimpy._internal import libcosimc, wrap_function
    from libcosimpy.CosimObserver import CosimObserver

    # libcosimpy's own wrapper drops samples whose step number is 0, which is exactly the one wanted here
    ctypes_of = {"Real": (c_double, "cosim_observer_slave_get_real_samples"),
                 "Integer": (c_int, "cosim_observer_slave_get_integer_samples")}
    row = []
    for r in recorded:
        c_type, name = ctypes_of[r.type]
        get = wrap_function(lib=libcosimc(), funcname=name, argtypes=[
            POINTER(CosimObserver), c_int, c_uint32, c_int64, c_size_t, c_type * 1, c_int64 * 1, c_int64 * 1],
            restype=c_int64)
        value, step, when = (c_type * 1)(), (c_int64 * 1)(), (c_int64 * 1)()
        if get(series._CosimObserver__ptr, r.slave, r.reference, 0, 1, value, step, when) != 1 or step[0] != 0:
            raise LibcosimError(f"libcosim kept no initial sample of {r.column}")
        row.append(value[0])
    return row


def _last_error() -> str:
    from libcosimpy._internal import libcosimc, wrap_function
    from ctypes import c_char_p
    return wrap_function(lib=libcosimc(), funcname="cosim_last_error_message", argtypes=[],
                         restype=c_char_p)().decode(errors="replace")


def simulate(ssp_path: Path, out_dir: Path, stop_time_s: float | None = None) -> dict[str, Any]:
    """Run ``ssp_path`` in libcosim in *this* process; write ``results.csv`` and ``summary.json``.

    The system is first checked and resolved by our own loader (:func:`master.system.load_system`), which
    gives the record list, the macro step and the number of steps; libcosim then loads the same file.
    """
    wall0 = time.perf_counter()
    summary: dict[str, Any] = {"engine": "libcosim", "ssp": str(ssp_path), "status": "failed", "error": None,
                               "steps": 0, "simulated_time_s": 0.0}
    system = _checked_system(ssp_path, stop_time_s, summary)
    if system is None:
        summary["wall_time_s"] = time.perf_counter() - wall0
        write_json_atomic(out_dir / "summary.json", summary)
        return summary
    recorder = None
    try:
        execution, recorded, last, series = _libcosim_execution(ssp_path, system)
        # the writer of our master: the same columns, types and number format
        recorder = ResultsWriter(out_dir / "results.csv", ["time", *(r.column for r in recorded)],
                                 ["Real", *(r.type for r in recorded)])
        _step(execution, system, recorded, last, series, recorder, summary, ssp_path)
        summary["status"] = "completed"
    except Exception as exc:
        summary["error"] = f"{type(exc).__name__}: {exc}"
    finally:
        if recorder is not None:
            recorder.close()
        summary["simulated_time_s"] = summary["steps"] * system.macro_step
        summary["wall_time_s"] = time.perf_counter() - wall0
        summary["columns"] = ["time"] + [f"{c}.{v.name}" for c, v in system.record]
        write_json_atomic(out_dir / "summary.json", summary)
    return summary


def _checked_system(ssp_path: Path, stop_time_s: float | None, summary: dict[str, Any]) -> Any:
    """Our loader's checked system (``None``: the problems are in ``summary["error"]``, nothing simulated)."""
    from master.ssp import read_ssp
    from master.system import load_system

    try:
        spec = read_ssp(ssp_path)
        try:
            system = load_system(spec, stop_time=stop_time_s)
        finally:
            spec.cleanup()
    except Exception as exc:  # SystemCheckError: every problem before time zero
        summary["error"] = f"{type(exc).__name__}: {exc}"
        return None
    summary.update(system=spec.name, start_time=system.start_time, stop_time=system.stop_time,
                   step_size=system.macro_step, base_step_size=system.base_step, steps_planned=system.n_steps)
    return system


def _libcosim_execution(ssp_path: Path, system: Any) -> tuple[Any, list[_Recorded], Any, Any]:
    """libcosim's execution of ``ssp_path``, the recorded outputs, a last-value and a time-series observer."""
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.WARNING)
    try:
        execution = CosimExecution.from_ssp_file(str(ssp_path))
    except AssertionError as exc:
        raise LibcosimError(f"libcosim cannot load {ssp_path}: {_last_error()}") from exc
    recorded = _recorded_outputs(execution, system.record, ssp_path)
    last = CosimObserver.create_last_value()
    series = CosimObserver.create_time_series()
    execution.add_observer(last)
    execution.add_observer(series)
    for r in recorded:
        series.start_time_series(r.slave, r.reference, getattr(CosimVariableType, r.type.upper()))
    return execution, recorded, last, series


def _step(execution: Any, system: Any, recorded: list[_Recorded], last: Any, series: Any, recorder: ResultsWriter,
          summary: dict[str, Any], ssp_path: Path) -> None:
    """Every macro step, a row after each (and the start time's after the first, which libcosim needs first)."""
    from libcosimpy.CosimEnums import CosimVariableType

    groups = _groups(recorded)
    base_ticks = round(system.macro_step / system.base_step)
    for k in range(1, system.n_steps + 1):
        if not execution.step(base_ticks):
            raise LibcosimError(f"libcosim step {k} (to t = {system.time_at(k * base_ticks)} s) of {ssp_path} "
                                f"failed: {_last_error()}")
        if k == 1:
            recorder.write_row([system.start_time, *_initial_values(series, recorded)])
            for r in recorded:  # one sample was all it was for
                series.stop_time_series(r.slave, r.reference, getattr(CosimVariableType, r.type.upper()))
        t = system.time_at(k * base_ticks)
        engine_ns = execution.status().current_time
        if engine_ns != round(t * NS_PER_S):
            raise LibcosimError(f"libcosim is at {engine_ns} ns after macro step {k}, expected t = {t} s: "
                                "its base step differs from the SSP's baseStepSize")
        recorder.write_row([t, *_last_values(last, groups, len(recorded))])
        summary["steps"] = k


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m coopfmu.libcosim_run",
                                     description="co-simulate an SSP system in libcosim, recording like coopfmu run")
    parser.add_argument("ssp", help=".ssp archive (or folder with SystemStructure.ssd)")
    parser.add_argument("--out", required=True, type=folder_path,
                        help="output folder (results.csv, summary.json): new or empty (see --overwrite)")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace the files of a previous run in --out (never files no run wrote)")
    parser.add_argument("--stop-time", type=positive_seconds, default=None,
                        help="simulated time [s] (default: the SSP's)")
    args = parser.parse_args(argv)
    try:
        folder = RunFolder.claim(args.out, overwrite=args.overwrite, kind="libcosim-run")
    except OutputFolderError as exc:
        parser.exit(2, f"{parser.prog}: {exc}\n")
    with folder:
        for name in ("results.csv", "summary.json"):
            folder.file(name)
        summary = simulate(Path(args.ssp), folder.path, args.stop_time)
    print(json.dumps({k: summary.get(k) for k in ("engine", "system", "status", "error", "steps",
                                                  "simulated_time_s", "wall_time_s")}))
    sys.stdout.flush()
    sys.stderr.flush()
    # The FMUs' embedded Python (pinocchio, scipy) can crash while the interpreter finalizes (see BRIEF):
    # everything is written and flushed, so leave without finalizing.
    os._exit(0 if summary["status"] == "completed" else 1)


if __name__ == "__main__":
    main()
