"""The execution of a run (libcosim's ``execution``): initialization, step loop, pacing, interruption, teardown.

Entry point: :func:`run_system`.  It reads and checks the system (:mod:`master.system`),
instantiates the FMUs, lets :class:`~master.algorithm.FixedStepAlgorithm` initialize and
step them, feeds the observers (:mod:`master.observers`) after every macro step, paces the
loop to the wall clock on request, and always ends with freed instances and a written
``summary.json`` (:mod:`master.results`), whatever stopped the run.

FMUs are unpacked into a temporary folder removed after the run, or taken from the
:class:`~master.fmu_cache.ExtractedFmuCache` installed with ``master.fmu_cache.reusing``.
"""

from __future__ import annotations

import os
import shutil
import signal
import tempfile
import threading
import time as _time
import warnings
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from .algorithm import ALGORITHMS, FEEDTHROUGH, MODES, FixedStepAlgorithm, delay_table
from .errors import FmuTerminated, MasterError, RunInterrupted, StepDiscarded, SystemCheckError
from .fmu import FmuInstance
from .fmu_cache import current_cache
from .observers import Recorder, make_progress
from .results import RunResult, write_json_atomic
from .ssp import SystemSpec, read_ssp, single_fmu_system
from .system import System, load_system

__all__ = ["run_system", "RunResult", "write_json_atomic", "ALGORITHMS", "FEEDTHROUGH", "delay_table"]


def run_system(
    ssp_path: str | os.PathLike | SystemSpec,
    out_dir: str | os.PathLike | None,
    stop_time: float | None = None,
    step_size: float | None = None,
    algorithm: str | None = None,
    record: Sequence[str] | None = None,
    progress: bool | Callable[[int, int, float], None] | None = None,
    real_time: bool | float = False,
    parameter_overrides: Mapping[str, Any] | None = None,
    feedthrough: str | None = None,
) -> RunResult:
    """Co-simulate an SSP system and record the results.

    Parameters:
        ssp_path: ``.ssp`` archive, folder with ``SystemStructure.ssd``, ``.ssd``
            file, a :class:`~master.ssp.SystemSpec`, or one ``.fmu``
            (:func:`~master.ssp.single_fmu_system`: all inputs at their start values).
        out_dir: folder for ``results.csv`` and ``summary.json`` (created);
            ``None`` = keep results in memory only.
        stop_time: stop time in s (default: SSP ``DefaultExperiment/@stopTime``).
        step_size: base step in s, overriding the SSP; default: ``osp:FixedStepAlgorithm/@baseStepSize``,
            else the FMUs' ``DefaultExperiment/@stepSize`` (the step rule in :mod:`master.system`).
        algorithm: ``"gauss-seidel"`` or ``"jacobi"``; ``None`` = the system's ``cf:Algorithm``
            annotation, else ``"gauss-seidel"`` (delay table: :mod:`master.algorithm`).
        record: ``"component.variable"`` names or glob patterns; default all outputs.
        progress: ``None`` = tqdm bar with ETA on a terminal (``sys.stderr.isatty()``),
            quiet otherwise; ``True``/``False`` force it; a callable is called as
            ``progress(step, n_steps, t)`` after every macro step.
        real_time: ``True`` paces the run to the wall clock (1 s simulated per 1 s
            wall); a number is a speed factor (2.0 = twice as fast as real time).
            Macro steps that end after their wall-clock deadline are counted as
            overruns in the summary.
        parameter_overrides: ``{"component.variable": value}``, applied after the SSP
            parameter bindings.
        feedthrough: ``"resolve"`` or ``"delay"`` (outputs read only after doStep, as libcosim;
            :mod:`master.algorithm`); ``None`` = the SSP's ``cf:Feedthrough``, else ``"resolve"``.

    Returns:
        :class:`RunResult` with ``summary`` (also in ``summary.json``) and ``columns``.
        Summary keys: see master/README.md ("summary.json"); ``status`` is one of the run
        outcomes of its FMI status table.  An FMU that ends the simulation itself (status
        "terminated") is a normal end: the rows up to the last whole macro step are returned.

    Raises:
        SystemCheckError: before time zero, listing all problems (``summary.json``
            with status "failed" is still written when ``out_dir`` is given).
        MasterError: an FMU call failed or an output became NaN/Inf (status "failed"), or a
            discarded step could not be retried (:class:`~master.errors.StepDiscarded`, status
            "discarded"); ``results.csv`` keeps the completed rows; the partial
            :class:`RunResult` is attached as ``.result``.
        KeyboardInterrupt: SIGINT/SIGTERM (:class:`~master.errors.RunInterrupted`, handled between
            steps) or a KeyboardInterrupt from a callback, re-raised after writing the files
            (status "interrupted"), with ``.result`` attached.
    """
    _check_choice("algorithm", algorithm, ALGORITHMS)
    _check_choice("feedthrough", feedthrough, FEEDTHROUGH)
    wall0 = _time.perf_counter()
    out = _output_folder(out_dir)
    owns_spec = not isinstance(ssp_path, SystemSpec)
    summary: dict[str, Any] = {"ssp": str(ssp_path) if owns_spec else None, "algorithm": algorithm,
                               "status": "failed", "error": None, "stopped_by": None}
    spec, system = _load_checked(ssp_path, out, summary, wall0, dict(
        stop_time=stop_time, step_size=step_size, parameter_overrides=parameter_overrides, record=record))
    # inside the master, so that every front end (python -m master, coopfmu run) agrees
    summary["algorithm"] = algorithm = algorithm or spec.algorithm or "gauss-seidel"
    summary["feedthrough"] = feedthrough = feedthrough or spec.feedthrough or "resolve"
    for w in system.warnings:
        warnings.warn(w, stacklevel=2)
    summary.update(_system_summary(spec, system))
    run = _Execution(system, FixedStepAlgorithm(system, algorithm, feedthrough), out, summary, wall0)
    try:
        pending = run.execute(progress, RealTimePacer(real_time), spec.name)
    finally:  # also for what execute lets through (SystemExit): instances freed, summary written
        result = run.finish(spec if owns_spec else None)
    if pending is not None:
        _attach_result(pending, result)
        raise pending
    return result


def _output_folder(out_dir: str | os.PathLike | None) -> Path | None:
    out = Path(out_dir) if out_dir is not None else None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    return out


def _check_choice(what: str, value: str | None, allowed: Sequence[str]) -> None:
    if value is not None and value not in allowed:
        raise ValueError(f"{what} must be one of {tuple(allowed)}, got {value!r}")


def _attach_result(exc: BaseException, result: RunResult) -> None:
    try:
        exc.result = result  # type: ignore[attr-defined]
    except Exception:  # an exception type that refuses attributes still propagates
        pass


def _load_checked(ssp_path: str | os.PathLike | SystemSpec, out: Path | None, summary: dict[str, Any],
                  wall0: float, options: dict[str, Any]) -> tuple[SystemSpec, System]:
    """Read and check the system; on a :class:`SystemCheckError` write the "failed" summary, clean up, re-raise."""
    spec: SystemSpec | None = None
    try:
        if isinstance(ssp_path, SystemSpec):
            spec = ssp_path
        elif str(ssp_path).lower().endswith(".fmu"):
            spec = single_fmu_system(ssp_path)
        else:
            spec = read_ssp(ssp_path)
        return spec, load_system(spec, **options)
    except SystemCheckError as e:
        summary.update(error=str(e), problems=[str(p) for p in e.problems], warnings=e.warnings,
                       steps=0, wall_time_s=_time.perf_counter() - wall0)
        if out is not None:
            write_json_atomic(out / "summary.json", summary)
        if spec is not None and spec is not ssp_path:
            spec.cleanup()
        raise


def _system_summary(spec: SystemSpec, system: System) -> dict[str, Any]:
    return dict(
        system=spec.name,
        start_time=system.start_time,
        stop_time=system.stop_time,
        step_size=system.macro_step,
        base_step_size=system.base_step,
        step_size_source=system.step_size_source,
        steps=0,
        steps_planned=system.n_steps,
        simulated_time_s=0.0,
        components={
            n: {"fmu": str(c.model.path), "step_size": c.decimation * system.base_step, "decimation": c.decimation,
                "defaulted_inputs": c.defaulted_inputs}
            for n, c in system.components.items()
        },
        warnings=system.warnings,
    )


class RealTimePacer:
    """Paces macro steps to the wall clock: ``speed`` simulated s per wall s (0 = as fast as possible).

    A step that ends after its deadline is an overrun (counted, largest lag kept); otherwise the
    loop sleeps until the deadline.  ``info`` is the summary's ``real_time`` entry.
    """

    def __init__(self, real_time: bool | float):
        self.speed = 0.0 if real_time is False else (1.0 if real_time is True else float(real_time))
        self.info = {"enabled": self.speed > 0, "speed": self.speed, "overruns": 0, "max_lag_s": 0.0}
        self.wall0 = 0.0

    def start(self) -> None:
        self.wall0 = _time.perf_counter()

    def after_step(self, elapsed_sim_s: float) -> None:
        """Called when the simulation has advanced ``elapsed_sim_s`` since :meth:`start`."""
        if self.speed <= 0:
            return
        lag = _time.perf_counter() - (self.wall0 + elapsed_sim_s / self.speed)
        if lag > 0:
            self.info["overruns"] += 1
            self.info["max_lag_s"] = max(self.info["max_lag_s"], lag)
        else:
            _time.sleep(-lag)


#: how a run ends, by what stopped it (master/README.md, "FMI status -> run outcome"): (status, re-raise)
def _outcome(exc: BaseException, interrupts: "InterruptGuard") -> tuple[str, str | None, BaseException | None]:
    """(status, error, exception to re-raise) of a run that ``exc`` stopped: the one place where a stop
    becomes a status.  A second signal that aborted a step inside an FMU (which then reports fmi2Fatal or
    raises) is still an interruption."""
    if interrupts.aborted is not None and not isinstance(exc, RunInterrupted):
        exc = interrupts.aborted
    if isinstance(exc, FmuTerminated):
        return "terminated", None, None
    if isinstance(exc, StepDiscarded):
        return "discarded", str(exc), exc
    if isinstance(exc, MasterError):
        return "failed", str(exc), exc
    if isinstance(exc, RunInterrupted):
        return "interrupted", str(exc), exc
    if isinstance(exc, KeyboardInterrupt):
        return "interrupted", "interrupted by the user (KeyboardInterrupt)", exc
    # a bug or an unexpected library error: still leave valid files
    return "failed", f"{type(exc).__name__}: {exc}", exc


def _stop_details(exc: BaseException) -> dict[str, Any] | None:
    """Which component stopped the run, where and how (the summary's ``stopped_by``)."""
    if not isinstance(exc, MasterError) or not exc.component:
        return None
    return {"component": exc.component, "time_s": exc.time, "call": exc.call, "status": exc.status,
            "message": exc.reason}


class InterruptGuard:
    """SIGINT and SIGTERM become a request to stop after the current macro step (:meth:`check`).

    The handlers only set a flag, so no exception is ever raised inside an FMU's code (pythonfmu FMUs run
    in this interpreter: with pythonfmu's binary a KeyboardInterrupt there becomes fmi2Fatal, with coopfmu's
    fmi2Error for that instance).  A second signal aborts at once: the handler raises :class:`RunInterrupted`
    wherever Python code runs (``aborted`` keeps it for an FMU that swallows it into an error status).  Installed only in the main thread (Python allows signal handlers nowhere
    else) and not over a signal that is ignored (``nohup``, background jobs); the previous handlers are
    restored on exit.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.requested: int | None = None
        self.aborted: RunInterrupted | None = None
        self._previous: dict[int, Any] = {}
        self.installed: list[str] = []

    def __enter__(self) -> "InterruptGuard":
        if threading.current_thread() is threading.main_thread():
            for signum in self.SIGNALS:
                previous = signal.getsignal(signum)
                if previous is signal.SIG_IGN:
                    continue
                self._previous[signum] = signal.signal(signum, self._handle)
                self.installed.append(signal.Signals(signum).name)
        return self

    def __exit__(self, *exc: Any) -> None:
        for signum, previous in self._previous.items():
            signal.signal(signum, previous if previous is not None else signal.SIG_DFL)
        self._previous.clear()

    def _handle(self, signum: int, frame: Any) -> None:
        if self.requested is not None:
            # the first abort names the signal: an FMU that caught it inside its Python re-raises it once its
            # call returned (coopfmu's binary does so with PyErr_SetInterrupt, which always simulates SIGINT)
            if self.aborted is None:
                self.aborted = RunInterrupted(signum, aborted=True)
            raise self.aborted
        self.requested = signum
        # os.write: safe wherever the main thread was interrupted (print could re-enter a buffered write)
        os.write(2, f"master: {signal.Signals(signum).name} received: stopping after the current step "
                    f"(send it again to abort at once)\n".encode())

    def check(self) -> None:
        """Between steps: end the run if a signal asked for it."""
        if self.requested is not None:
            raise RunInterrupted(self.requested)


class _Execution:
    """One run of a checked system: instances, algorithm, observers; ``summary`` says how it went."""

    def __init__(self, system: System, algorithm: FixedStepAlgorithm, out: Path | None, summary: dict[str, Any],
                 wall0: float):
        self.system = system
        self.out = out
        self.summary = summary
        self.wall0 = wall0
        self.algorithm = algorithm
        self.instances: dict[str, FmuInstance] = {}
        self.recorder: Recorder | None = None
        self.steps_done = 0
        self.init_wall = 0.0
        self.pacer = RealTimePacer(False)
        self.interrupts = InterruptGuard()  # replaced by the installed one in execute()
        self.tmp_root = Path(tempfile.mkdtemp(prefix="coopfmu_run_"))
        self._close_progress: Callable[[], None] = lambda: None

    def execute(self, progress: Any, pacer: RealTimePacer, label: str) -> BaseException | None:
        """Instantiate, initialize and step to the stop time; the exception to re-raise, if any."""
        self.pacer = pacer
        with InterruptGuard() as interrupts:
            self.interrupts = interrupts
            self.summary["signals_handled"] = interrupts.installed
            try:
                self.instantiate()
                self.algorithm.build(self.instances)
                self._report_loops()
                self.initialize()
                interrupts.check()
                self.init_wall = _time.perf_counter() - self.wall0
                step_cb, self._close_progress = make_progress(progress, self.system.n_steps, label)
                self.step_loop(step_cb)
                self.summary["status"] = "completed"
            except (Exception, KeyboardInterrupt) as e:
                self.summary["status"], self.summary["error"], pending = _outcome(e, interrupts)
                self.summary["stopped_by"] = _stop_details(e)
                return pending
        return None

    def instantiate(self) -> None:
        """Extract each FMU once, instantiate every component and write its start values."""
        import fmpy

        cache = current_cache()
        unzipped: dict[Path, str] = {}
        for name, comp in self.system.components.items():
            p = comp.model.path
            if p not in unzipped:
                d = self.tmp_root / f"fmu{len(unzipped)}"
                try:
                    unzipped[p] = cache.unzip_dir(p) if cache is not None else fmpy.extract(str(p), str(d))
                except Exception as e:
                    raise MasterError(f"component {name!r}: cannot extract {p}: {e}", component=name, call="extract") from e
            self.interrupts.check()  # instantiating many FMUs takes a while
            inst = FmuInstance(name, comp.model, unzipped[p])
            self.instances[name] = inst
            inst.instantiate()
            by_type: dict[str, list] = {}
            for sv in comp.start_values:
                by_type.setdefault(sv.var.type, []).append(sv)
            for typ, svs in by_type.items():
                inst.set_batch(inst.batch(typ, [s.var.vr for s in svs]), [s.value for s in svs])
            inst.setup_experiment(self.system.start_time, self.system.stop_time)

    def _report_loops(self) -> None:
        for lp in self.algorithm.loops["step"]:
            undeclared = [o.key for o in lp.outputs if o.rt.comp.model.deps_step.get(o.var.name) is None]
            text = f"algebraic loop through {', '.join(lp.names)}: solved by fixed-point iteration at every step"
            if undeclared:
                text += (f"; outputs {undeclared} declare no ModelStructure dependencies, which FMI 2.0 reads as "
                         "'depends on all inputs' -- if they have no direct feedthrough, declare dependencies=\"\" "
                         "(e.g. fmus.model_description.patch_model_description for pythonfmu builds) to remove the loop")
            self.system.warnings.append(text)
            warnings.warn(text, stacklevel=4)  # the caller of run_system
        alg = self.algorithm
        self.summary["order"] = [rt.name for rt in alg.order] if alg.algorithm == "gauss-seidel" else list(alg.rts)
        self.summary["delays"] = delay_table(self.system, alg.algorithm, [rt.name for rt in alg.order], alg.feedthrough)

    def initialize(self) -> None:
        """Initialization Mode with a consistent exchange at t0, then again after leaving it; first row."""
        alg = self.algorithm
        alg.mode = "init"
        for rt in alg.rts.values():
            rt.inst.enter_initialization_mode()
        alg.exchange(0, True)
        for rt in alg.rts.values():
            rt.inst.exit_initialization_mode()
        alg.mode = "step"
        for o in alg.outs:
            o.stale = True
        alg.exchange(0, True)
        self.recorder = Recorder(alg, self.out, self.system.n_steps + 1)
        self.recorder.record(self.system.start_time)

    def step_loop(self, step_cb: Callable[[int, float], None]) -> None:
        """Macro steps to the stop time; observers and pacing after each one."""
        system, alg, recorder = self.system, self.algorithm, self.recorder
        D = system.macro_decimation
        self.pacer.start()
        for k in range(system.n_steps):
            base = k * D
            for s in range(D):
                alg.step_tick(base + s)
            t = system.time_at(base + D)
            recorder.record(t)
            self.steps_done = k + 1
            step_cb(self.steps_done, t)
            self.pacer.after_step(t - system.start_time)
            self.interrupts.check()

    def teardown(self, spec_to_clean: SystemSpec | None) -> list[str]:
        """Close the observers, free every instance (FMI state machine aware), remove temporary files."""
        self._close_progress()
        if self.recorder is not None:
            self.recorder.close()
        free_errors: list[str] = []
        fatal_fmus = {i.model.path for i in self.instances.values() if i.failed_status == "fmi2Fatal"}
        for inst in self.instances.values():
            free_errors += inst.terminate_and_free(fatal=inst.model.path in fatal_fmus)
        shutil.rmtree(self.tmp_root, ignore_errors=True)
        if spec_to_clean is not None:
            spec_to_clean.cleanup()
        return free_errors

    def finish(self, spec_to_clean: SystemSpec | None) -> RunResult:
        """Teardown, the final summary figures, ``summary.json``; the :class:`RunResult`."""
        free_errors = self.teardown(spec_to_clean)
        self.summary.update(self._final_figures())
        if free_errors:
            self.summary["cleanup"] = free_errors
        cols = self.recorder.columns() if self.recorder is not None else {"time": np.zeros(0)}
        result = RunResult(summary=self.summary, columns=cols, out_dir=self.out)
        if self.out is not None:
            write_json_atomic(self.out / "summary.json", self.summary)
        return result

    def _final_figures(self) -> dict[str, Any]:
        wall = _time.perf_counter() - self.wall0
        system = self.system
        sim = system.time_at(self.steps_done * system.macro_decimation) - system.start_time
        instances = self.instances
        return dict(
            steps=self.steps_done,
            simulated_time_s=sim,
            wall_time_s=wall,
            init_wall_time_s=self.init_wall,
            real_time_factor=(sim / wall) if wall > 0 else None,
            fmu_calls={n: dict(i.counts) for n, i in instances.items()},
            retried_steps=dict(self.algorithm.retried_steps),
            teardown={n: i.teardown for n, i in instances.items()},
            algebraic_loops=[
                {"mode": mode, "variables": lp.names, "solves": lp.solves, "max_iterations": lp.max_iterations}
                for mode in MODES
                for lp in self.algorithm.loops[mode]
            ],
            real_time=self.pacer.info,
            fmu_messages={
                n: [str(m) for m in i.recent_messages() if m.status != "OK"]
                for n, i in instances.items()
                if any(m.status != "OK" for m in i.messages)
            },
            columns=self.recorder.names if self.recorder is not None else [],
        )
