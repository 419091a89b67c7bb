"""The execution of a run (libcosim's ``execution``): initialization, step loop, pacing, interruption, teardown.

Entry point: :func:`run_system`.  It claims the output folder (:mod:`master.run_folder`), reads and checks
the system (:mod:`master.system`), instantiates the FMUs, lets the algorithm chosen by name
(:func:`master.algorithm.make_algorithm`) initialize and step them, tells the observers
(:mod:`master.observers`: the recorder, the progress display, the caller's own) after every macro step,
paces the loop to the wall clock on request, and always ends with the observers told, the instances freed
and ``summary.json`` written (:mod:`master.results`), whatever stopped the run -- signals included: the
master keeps its own signal handlers until the summary is written (:class:`InterruptGuard`).

FMUs are unpacked into a temporary folder removed after the run, or taken from the
:class:`~master.fmu_cache.ExtractedFmuCache` installed with ``master.fmu_cache.reusing``.
"""

from __future__ import annotations

import os
import shutil
import signal
import sys
import tempfile
import threading
import time as _time
import warnings
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

from .algorithm import ALGORITHMS, FEEDTHROUGH, Algorithm, delay_table, make_algorithm
from .errors import FmuTerminated, MasterError, ResultsWriteError, RunInterrupted, StepDiscarded, SystemCheckError
from .fmu import FmuInstance
from .fmu_cache import current_cache
from .observers import ObservedRun, Observer, Recorder, make_progress
from .options import check_choice
from .results import RunResult, write_json_atomic
from .run_folder import RunFolder
from .ssp import SystemSpec, read_ssp, single_fmu_system
from .system import System, load_system

__all__ = ["run_system", "RunResult", "write_json_atomic", "ALGORITHMS", "FEEDTHROUGH", "delay_table"]


def run_system(
    ssp_path: str | os.PathLike | SystemSpec,
    out_dir: str | os.PathLike | RunFolder | None,
    stop_time: float | None = None,
    step_size: float | None = None,
    algorithm: str | None = None,
    record: Sequence[str] | None = None,
    progress: bool | Callable[[int, int, float], None] | None = None,
    real_time: bool | float = False,
    parameter_overrides: Mapping[str, Any] | None = None,
    feedthrough: str | None = None,
    *,
    observers: Iterable[Observer] = (),
    keep_columns: bool = True,
    overwrite: bool = False,
    summary_keys: Mapping[str, Any] | None = None,
) -> RunResult:
    """Co-simulate an SSP system; ``results.csv`` and ``summary.json`` in ``out_dir`` (master/README.md).

    Parameters:
        ssp_path: ``.ssp`` archive, folder with ``SystemStructure.ssd``, ``.ssd`` file, a
            :class:`~master.ssp.SystemSpec`, or one ``.fmu`` (:func:`~master.ssp.single_fmu_system`).
        out_dir: a new or empty folder, a previous run's with ``overwrite`` (:mod:`master.run_folder`), or a
            :class:`RunFolder` the caller claimed; ``None`` = no files.
        stop_time, step_size: s; default the SSP's ``DefaultExperiment``, the step rule of :mod:`master.system`.
        algorithm, feedthrough: :data:`ALGORITHMS`, :data:`FEEDTHROUGH`; default the SSP's ``cf:Algorithm`` and
            ``cf:Feedthrough``, else gauss-seidel and resolve (the delay table of :mod:`master.algorithm`).
        record: ``"component.variable"`` names or glob patterns; default every output.
        progress: ``None`` = a tqdm bar on a terminal only, ``True``/``False`` force it; a callable is called as
            ``progress(step, n_steps, t)`` after every macro step.
        real_time: ``True`` paces the run to the wall clock, a number is a speed factor; late steps are counted.
        parameter_overrides: ``{"component.variable": value}``, applied after the SSP bindings.
        observers: the caller's :class:`~master.observers.Observer` objects (told after the recorder).
        keep_columns: keep the columns for :attr:`RunResult.columns` (they grow with the stop time); ``False``:
            ``results.csv`` only, and the run's memory does not grow with its length.
        overwrite: replace a previous run's files in ``out_dir`` (never files no run wrote).
        summary_keys: keys every ``summary.json`` of this run carries, whatever its ending (a scenario's).

    Returns:
        :class:`RunResult`; ``summary["status"]`` is an outcome of the README's FMI status table; an FMU that
        ends the simulation itself ("terminated") is a normal end.

    Raises:
        ValueError: an unknown algorithm or feedthrough; ``OutputFolderError`` for a refused ``out_dir``.
        SystemCheckError: before time zero, listing all problems (``summary.json`` "failed" still written).
        MasterError: an FMU call failed, an output became NaN/Inf, ``results.csv`` could not be written
            ("failed"), or a discarded step could not be retried (``StepDiscarded``, "discarded").
        KeyboardInterrupt: SIGINT/SIGTERM (``RunInterrupted``) or one from a callback ("interrupted"); each
            with the partial :class:`RunResult` as ``.result``; ``results.csv`` keeps the completed rows.
    """
    check_choice("algorithm", algorithm, ALGORITHMS)
    check_choice("feedthrough", feedthrough, FEEDTHROUGH)
    folder = out_dir if out_dir is None or isinstance(out_dir, RunFolder) else RunFolder.claim(out_dir, overwrite=overwrite)
    try:
        return _run(ssp_path, folder, dict(stop_time=stop_time, step_size=step_size, record=record,
                                           parameter_overrides=parameter_overrides),
                    algorithm, feedthrough, progress, real_time, list(observers), keep_columns, summary_keys)
    finally:
        if folder is not None and folder is not out_dir:
            folder.release()


def _run(ssp_path: str | os.PathLike | SystemSpec, folder: RunFolder | None, options: dict[str, Any],
         algorithm: str | None, feedthrough: str | None, progress: Any, real_time: bool | float,
         observers: list[Observer], keep_columns: bool, summary_keys: Mapping[str, Any] | None) -> RunResult:
    """:func:`run_system` in a claimed folder."""
    wall0 = _time.perf_counter()
    owns_spec = not isinstance(ssp_path, SystemSpec)
    summary: dict[str, Any] = {"ssp": str(ssp_path) if owns_spec else None, "algorithm": algorithm,
                               "status": "failed", "error": None, "stopped_by": None, **(summary_keys or {})}
    summary_path = folder.file("summary.json") if folder is not None else None
    spec, system = _load_checked(ssp_path, summary_path, summary, wall0, options)
    # inside the master, so that every front end (python -m master, coopfmu run) agrees
    summary["algorithm"] = algorithm = algorithm or spec.algorithm or ALGORITHMS[0]
    summary["feedthrough"] = feedthrough = feedthrough or spec.feedthrough or FEEDTHROUGH[0]
    for w in system.warnings:
        warnings.warn(w, stacklevel=3)
    summary.update(_system_summary(spec, system))
    recorder = Recorder(folder.file("results.csv") if folder is not None else None, keep_columns)
    shown = make_progress(progress, spec.name)
    run = _Execution(system, make_algorithm(algorithm, system, feedthrough), summary, summary_path, wall0,
                     [recorder, *([shown] if shown is not None else []), *observers], recorder)
    pending = run.execute(RealTimePacer(real_time), spec if owns_spec else None)
    if pending is not None:
        _attach_result(pending, run.result)
        raise pending
    return run.result


def _attach_result(exc: BaseException, result: RunResult) -> None:
    try:
        exc.result = result  # type: ignore[attr-defined]
    except Exception:  # an exception type that refuses attributes still propagates
        pass


def _load_checked(ssp_path: str | os.PathLike | SystemSpec, summary_path: Path | None, summary: dict[str, Any],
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
        if summary_path is not None:
            _write_summary_or_say_why(summary_path, summary)
        if spec is not None and spec is not ssp_path:
            spec.cleanup()
        raise


def _write_summary_or_say_why(path: Path, summary: Mapping[str, Any]) -> bool:
    """Write ``summary.json``; when that fails too (a full disk), say so on stderr instead of raising."""
    try:
        write_json_atomic(path, summary)
        return True
    except Exception as e:
        print(f"master: cannot write {path}: {type(e).__name__}: {e}", file=sys.stderr)
        return False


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


def _outcome(exc: BaseException, interrupts: "InterruptGuard") -> tuple[str, str | None, BaseException | None]:
    """(status, error, exception to re-raise) of a run that ``exc`` stopped: the one place where a stop
    becomes a status (master/README.md, "FMI status -> run outcome").  A second signal that aborted a step
    inside an FMU (which then reports fmi2Fatal or raises) is still an interruption."""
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
    """Which component (or results file) stopped the run, where and how (the summary's ``stopped_by``)."""
    if isinstance(exc, ResultsWriteError):
        return {"component": None, "file": exc.path, "call": exc.call, "status": None, "message": exc.reason}
    if not isinstance(exc, MasterError) or not exc.component:
        return None
    return {"component": exc.component, "time_s": exc.time, "call": exc.call, "status": exc.status,
            "message": exc.reason}


class InterruptGuard:
    """SIGINT and SIGTERM, from the first step to the written ``summary.json``.

    The first signal asks the run to stop after the current macro step (:meth:`check`): the handler only sets
    a flag, so no exception is ever raised inside an FMU's code (pythonfmu FMUs run in this interpreter: with
    pythonfmu's binary a KeyboardInterrupt there becomes fmi2Fatal, with coopfmu's fmi2Error for that instance).  A second signal cuts short what is waited for: while
    stepping (``phase`` "stepping") or freeing the FMUs ("freeing") the handler raises
    :class:`RunInterrupted` wherever Python code runs (``aborted`` keeps it for an FMU that swallows it into
    an error status).  While the observers are told and the summary is written ("closing") signals are only
    recorded: the summary is always written.  Installed only in the main thread (Python allows signal
    handlers nowhere else) and not over a signal that is ignored (``nohup``, background jobs); the previous
    handlers are restored on exit.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)
    RAISING_PHASES = ("stepping", "freeing")

    def __init__(self) -> None:
        self.requested: int | None = None
        self.aborted: RunInterrupted | None = None
        self.phase = "stepping"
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
        name = signal.Signals(signum).name
        if self.requested is not None and self.phase in self.RAISING_PHASES:
            # the first abort names the signal: an FMU that caught it inside its Python re-raises it once its
            # call returned (coopfmu's binary does so with PyErr_SetInterrupt, which always simulates SIGINT)
            if self.aborted is None:
                self.aborted = RunInterrupted(signum, aborted=True)
            raise self.aborted
        first = self.requested is None
        if first:
            self.requested = signum
        what = {"stepping": "stopping after the current step (send it again to abort at once)",
                "freeing": "freeing the FMUs, then writing summary.json (send it again to skip the freeing)",
                "closing": "writing summary.json first"}[self.phase]
        # os.write: safe wherever the main thread was interrupted (print could re-enter a buffered write)
        os.write(2, f"master: {name} received{'' if first else ' again'}: {what}\n".encode())

    def check(self) -> None:
        """Between steps: end the run if a signal asked for it."""
        if self.requested is not None:
            raise RunInterrupted(self.requested)


class _Execution:
    """One run of a checked system: instances, algorithm, observers; ``summary`` says how it went and
    ``result`` is what :func:`run_system` returns (set by :meth:`execute`)."""

    def __init__(self, system: System, algorithm: Algorithm, summary: dict[str, Any], summary_path: Path | None,
                 wall0: float, observers: list[Observer], recorder: Recorder):
        self.system = system
        self.algorithm = algorithm
        self.summary = summary
        self.summary_path = summary_path
        self.wall0 = wall0
        self.observers = observers
        self.recorder = recorder
        self.instances: dict[str, FmuInstance] = {}
        self.steps_done = 0
        self.init_wall = 0.0
        self.pacer = RealTimePacer(False)
        self.interrupts = InterruptGuard()  # replaced by the installed one in execute()
        self.tmp_root = Path(tempfile.mkdtemp(prefix="coopfmu_run_"))
        self.result = RunResult(summary=summary, columns={}, out_dir=None)

    def execute(self, pacer: RealTimePacer, spec_to_clean: SystemSpec | None) -> BaseException | None:
        """Instantiate, initialize and step to the stop time, then end the run: observers told, instances
        freed, ``summary.json`` written.  Returns the exception to re-raise, if any."""
        self.pacer = pacer
        pending: BaseException | None = None
        with InterruptGuard() as interrupts:
            self.interrupts = interrupts
            self.summary["signals_handled"] = interrupts.installed
            try:
                self.simulate()
                self.summary["status"] = "completed"
            except (Exception, KeyboardInterrupt) as e:
                self.summary["status"], self.summary["error"], pending = _outcome(e, interrupts)
                self.summary["stopped_by"] = _stop_details(e)
            finally:  # also for what is let through (SystemExit): observers told, instances freed, summary written
                pending = self.end(spec_to_clean, pending)
        return pending

    def simulate(self) -> None:
        self.instantiate()
        self.algorithm.setup(self.instances)
        self._report_plan()
        self.algorithm.initialize()
        self.interrupts.check()
        self.init_wall = _time.perf_counter() - self.wall0
        observed = ObservedRun(self.system, self.system.n_steps, self.algorithm.reader)
        for observer in self.observers:
            observer.simulation_initialized(observed)
        self.step_loop()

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

    def _report_plan(self) -> None:
        """The stepping order, the delay table and the algebraic loops, before the first step."""
        for text in self.algorithm.warnings():
            self.system.warnings.append(text)
            warnings.warn(text, stacklevel=5)  # the caller of run_system
        self.summary["order"] = self.algorithm.order()
        self.summary["delays"] = self.algorithm.delay_table()

    def step_loop(self) -> None:
        """Macro steps to the stop time; observers and pacing after each one."""
        system, alg = self.system, self.algorithm
        self.pacer.start()
        for k in range(system.n_steps):
            alg.do_step(k)
            t = system.time_at((k + 1) * system.macro_decimation)
            self.steps_done = k + 1
            for observer in self.observers:
                observer.step_complete(k + 1, t)
            if alg.ended is not None:  # a model ended at the end of this step: its values are recorded
                raise alg.ended
            self.pacer.after_step(t - system.start_time)
            self.interrupts.check()

    def end(self, spec_to_clean: SystemSpec | None, pending: BaseException | None) -> BaseException | None:
        """Observers told, instances freed, temporary files removed, ``summary.json`` written; a signal that
        came while the FMUs were freed makes a run that had not failed "interrupted"."""
        guard = self.interrupts
        guard.phase = "closing"
        cleanup = self._tell_observers_the_end()
        guard.phase = "freeing"
        cleanup += self._free_instances()
        guard.phase = "closing"
        shutil.rmtree(self.tmp_root, ignore_errors=True)
        if spec_to_clean is not None:
            spec_to_clean.cleanup()
        if guard.requested is not None and pending is None:
            pending = RunInterrupted(guard.requested)
            self.summary["status"], self.summary["error"] = "interrupted", f"{pending} while the run ended"
        if cleanup:
            self.summary["cleanup"] = cleanup
        self.summary.update(self._final_figures())
        self.result = RunResult(summary=self.summary, columns=self.recorder.columns(),
                                out_dir=self.summary_path.parent if self.summary_path is not None else None)
        if self.summary_path is not None:
            _write_summary_or_say_why(self.summary_path, self.summary)
        if guard.requested is not None and pending is None:  # while the summary was written: raised after it
            pending = RunInterrupted(guard.requested)
        return pending

    def _tell_observers_the_end(self) -> list[str]:
        problems = []
        for observer in self.observers:
            try:
                observer.run_ended(self.summary)
            except Exception as e:
                problems.append(f"observer {type(observer).__name__}: {type(e).__name__}: {e}")
        return problems

    def _free_instances(self) -> list[str]:
        """Free every instance (FMI state machine aware); a second signal leaves the rest loaded."""
        problems: list[str] = []
        fatal_fmus = {i.model.path for i in self.instances.values() if i.failed_status == "fmi2Fatal"}
        left = list(self.instances.values())
        aborted_before = self.interrupts.aborted  # a second signal while stepping: the freeing still runs
        try:
            while left and self.interrupts.aborted is aborted_before:  # an FMU may swallow the abort
                inst = left[0]
                problems += inst.terminate_and_free(fatal=inst.model.path in fatal_fmus)
                left.pop(0)
        except RunInterrupted:
            pass
        for inst in left:  # a second signal cut the teardown short
            inst.teardown = "left loaded: a second signal skipped freeing it"
        return problems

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
            teardown={n: i.teardown for n, i in instances.items()},
            **self.algorithm.report(),
            real_time=self.pacer.info,
            fmu_messages={
                n: [str(m) for m in i.recent_messages() if m.status != "OK"]
                for n, i in instances.items()
                if any(m.status != "OK" for m in i.messages)
            },
            columns=self.recorder.names,
            results_rows=self.recorder.rows_written,
        )
