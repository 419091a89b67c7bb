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

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

from .engines import EngineError, EngineRun, Recording, engine_main, recorded_run, run_in_child

NS_PER_S = 1_000_000_000

#: what :func:`run_libcosim` returns (the child's ``summary.json`` and the columns of its ``results.csv``)
LibcosimRun = EngineRun


class LibcosimError(EngineError):
    """libcosim refused the system or a step failed; names the file, the step and libcosim's message."""


def libcosim_missing_reason() -> str | None:
    """Why libcosim cannot run here (``None`` when ``libcosimpy`` imports and finds its C library)."""
    try:
        from libcosimpy.CosimExecution import CosimExecution  # noqa: F401
    except Exception as exc:  # ImportError, or OSError from the bundled libcosimc
        return f"libcosimpy is not usable: {type(exc).__name__}: {exc} (pip install libcosimpy)"
    return None


def run_libcosim(ssp_path: str | os.PathLike, out_dir: str | os.PathLike, stop_time_s: float | None = None,
                 timeout_s: float | None = None, overwrite: bool = False) -> EngineRun:
    """Co-simulate ``ssp_path`` in libcosim in a child process; ``results.csv``/``summary.json`` in ``out_dir``
    (a new or empty folder, or a previous run's with ``overwrite``: :mod:`master.run_folder`).

    Raises:
        LibcosimError: libcosimpy is missing, or the run did not complete (the message carries the child's
            error; the rows completed before it stay in ``results.csv``).
    """
    reason = libcosim_missing_reason()
    if reason is not None:
        raise LibcosimError(reason)
    try:
        return run_in_child("coopfmu.libcosim_run", "libcosim", ssp_path, out_dir, stop_time_s, timeout_s,
                            overwrite=overwrite)
    except LibcosimError:
        raise
    except EngineError as exc:
        raise LibcosimError(str(exc)) from None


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
    """Run ``ssp_path`` in libcosim in *this* process; write ``results.csv`` and ``summary.json``
    (:func:`coopfmu.engines.recorded_run`)."""
    return recorded_run("libcosim", ssp_path, out_dir, stop_time_s,
                        lambda recording, system: _run(ssp_path, recording, system))


def _run(ssp_path: Path, recording: Recording, system: Any) -> None:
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
    groups = _groups(recorded)
    last = CosimObserver.create_last_value()
    series = CosimObserver.create_time_series()
    execution.add_observer(last)
    execution.add_observer(series)
    for r in recorded:
        series.start_time_series(r.slave, r.reference, getattr(CosimVariableType, r.type.upper()))
    base_ticks = system.macro_decimation
    for k in range(1, system.n_steps + 1):
        if not execution.step(base_ticks):
            raise LibcosimError(f"libcosim step {k} (to t = {system.time_at(k * base_ticks)} s) of {ssp_path} "
                                f"failed: {_last_error()}")
        if k == 1:
            recording.write(0, _initial_values(series, recorded))
            for r in recorded:  # one sample was all it was for
                series.stop_time_series(r.slave, r.reference, getattr(CosimVariableType, r.type.upper()))
        t = system.time_at(k * base_ticks)
        engine_ns = execution.status().current_time
        if engine_ns != round(t * NS_PER_S):
            raise LibcosimError(f"libcosim is at {engine_ns} ns after macro step {k}, expected t = {t} s: "
                                "its base step differs from the SSP's baseStepSize")
        recording.write(k, _last_values(last, groups, len(recorded)))


def main(argv: Sequence[str] | None = None) -> None:
    engine_main("python -m coopfmu.libcosim_run", "libcosim", simulate, argv)


if __name__ == "__main__":
    main()
