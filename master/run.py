"""The execution of a run (libcosim's ``execution``): initialization, step loop, pacing, interruption, teardown.

Entry point: :func:`run_system`.  It reads and checks the system (:mod:`master.system`),
instantiates the FMUs, lets :class:`~master.algorithm.FixedStepAlgorithm` initialize and
step them, feeds the observers (:mod:`master.observers`) after every macro step, paces the
loop to the wall clock on request, and always ends with freed instances and a written
``summary.json`` (:mod:`master.results`), whatever stopped the run.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time as _time
import warnings
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from .algorithm import ALGORITHMS, FEEDTHROUGH, MODES, FixedStepAlgorithm, delay_table
from .errors import MasterError, SystemCheckError
from .fmu import FmuInstance
from .observers import Recorder, make_progress
from .results import RunResult, write_json_atomic
from .ssp import SystemSpec, read_ssp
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
            file, or a :class:`~master.ssp.SystemSpec`.
        out_dir: folder for ``results.csv`` and ``summary.json`` (created);
            ``None`` = keep results in memory only.
        stop_time: stop time in s (default: SSP ``DefaultExperiment/@stopTime``).
        step_size: base step in s (default: ``osp:FixedStepAlgorithm/@baseStepSize``).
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
        Summary keys: ``algorithm``, ``feedthrough``, ``status`` ("completed" | "failed" |
        "interrupted"), ``error``, ``steps`` (completed macro steps), ``steps_planned``,
        ``start_time``, ``stop_time``, ``step_size`` (macro step, s),
        ``base_step_size`` (s), ``simulated_time_s``, ``wall_time_s``,
        ``init_wall_time_s``, ``real_time_factor`` (= simulated / wall),
        ``fmu_calls`` (per component: doStep/get/set/other counts), ``components``,
        ``order``, ``delays``, ``algebraic_loops``, ``warnings``, ``real_time``,
        ``fmu_messages``, ``columns``.

    Raises:
        SystemCheckError: before time zero, listing all problems (``summary.json``
            with status "failed" is still written when ``out_dir`` is given).
        MasterError: an FMU call failed or an output became NaN/Inf; ``results.csv``
            keeps the completed rows, ``summary.json`` says "failed"; the partial
            :class:`RunResult` is attached as ``.result``.
        KeyboardInterrupt: re-raised after writing the files (status "interrupted"),
            with ``.result`` attached.
    """
    _check_choice("algorithm", algorithm, ALGORITHMS)
    _check_choice("feedthrough", feedthrough, FEEDTHROUGH)
    wall0 = _time.perf_counter()
    out = _output_folder(out_dir)
    owns_spec = not isinstance(ssp_path, SystemSpec)
    summary: dict[str, Any] = {"ssp": str(ssp_path) if owns_spec else None, "algorithm": algorithm,
                               "status": "failed", "error": None}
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
        spec = ssp_path if isinstance(ssp_path, SystemSpec) else read_ssp(ssp_path)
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


def _outcome(exc: BaseException) -> tuple[str, str]:
    """(status, error) of a run that ``exc`` stopped: the one place where a stop becomes a status."""
    if isinstance(exc, MasterError):
        return "failed", str(exc)
    if isinstance(exc, KeyboardInterrupt):
        return "interrupted", "interrupted by the user (KeyboardInterrupt)"
    # a bug or an unexpected library error: still leave valid files
    return "failed", f"{type(exc).__name__}: {exc}"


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
        self.tmp_root = Path(tempfile.mkdtemp(prefix="coopfmu_run_"))
        self._close_progress: Callable[[], None] = lambda: None

    def execute(self, progress: Any, pacer: RealTimePacer, label: str) -> BaseException | None:
        """Instantiate, initialize and step to the stop time; the exception that stopped it, if any."""
        self.pacer = pacer
        try:
            self.instantiate()
            self.algorithm.build(self.instances)
            self._report_loops()
            self.initialize()
            self.init_wall = _time.perf_counter() - self.wall0
            step_cb, self._close_progress = make_progress(progress, self.system.n_steps, label)
            self.step_loop(step_cb)
            self.summary["status"] = "completed"
        except (Exception, KeyboardInterrupt) as e:
            self.summary["status"], self.summary["error"] = _outcome(e)
            return e
        return None

    def instantiate(self) -> None:
        """Extract each FMU once, instantiate every component and write its start values."""
        import fmpy

        unzipped: dict[Path, str] = {}
        for name, comp in self.system.components.items():
            p = comp.model.path
            if p not in unzipped:
                d = self.tmp_root / f"fmu{len(unzipped)}"
                try:
                    unzipped[p] = fmpy.extract(str(p), str(d))
                except Exception as e:
                    raise MasterError(f"component {name!r}: cannot extract {p}: {e}", component=name, call="extract") from e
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
        sim = self.steps_done * self.system.macro_step
        instances = self.instances
        return dict(
            steps=self.steps_done,
            simulated_time_s=sim,
            wall_time_s=wall,
            init_wall_time_s=self.init_wall,
            real_time_factor=(sim / wall) if wall > 0 else None,
            fmu_calls={n: dict(i.counts) for n, i in instances.items()},
            algebraic_loops=[
                {"mode": mode, "variables": lp.names, "solves": lp.solves, "max_iterations": lp.max_iterations}
                for mode in MODES
                for lp in self.algorithm.loops[mode]
            ],
            real_time=self.pacer.info,
            fmu_messages={
                n: [str(m) for m in list(i.messages)[-20:] if m.status != "OK"]
                for n, i in instances.items()
                if any(m.status != "OK" for m in i.messages)
            },
            columns=self.recorder.names if self.recorder is not None else [],
        )
