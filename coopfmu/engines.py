"""What the runners of other co-simulation engines share: record what our master records, the same way.

Each engine runner (:mod:`coopfmu.libcosim_run`, :mod:`coopfmu.ecos_run`, :mod:`coopfmu.omsimulator_run`)
co-simulates an SSP archive in its engine and writes ``results.csv`` and ``summary.json`` into a folder, with
the columns, rows and number format of :func:`master.run.run_system`: ``time`` and every output
``component.variable`` in the order our master records them, one row per macro step (the least common
multiple of the component steps) including the start time, at ``t0 + k*H`` from the integer counter ``k``.
So a run of any engine compares column by column with our master's and with the monolithic references.

Our own loader (:func:`master.system.load_system`) checks and resolves the system first (:func:`plan_run`):
it gives the record list, the macro step and the number of steps; the engine then loads the same file.

Each run owns its output folder, under the master's rules (:mod:`master.run_folder`): ``--out`` new or
empty, or a previous run's with ``--overwrite`` (which removes only that run's own files); locked while the
engine runs; ``results.csv`` is written with the master's one writer (:class:`master.results.ResultsWriter`:
each row whole, a failed write names the file and ends the run ``failed``) and ``summary.json`` atomically.

Engines that run the FMUs in the calling process (libcosim, ecos) run in a child Python
(:func:`run_in_child`): every pythonfmu FMU of a process shares one interpreter and ``sys.modules``.
"""
from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from master.options import folder_path, positive_seconds
from master.results import ResultsWriter
from master.run_folder import OutputFolderError, RunFolder

from .results import ending, read_csv, run_guarded, write_json_atomic

_PACKAGE_ROOT = Path(__file__).resolve().parent.parent


class EngineError(RuntimeError):
    """An engine refused the system or a step failed; names the file, the step and the engine's message."""


@dataclass
class EngineRun:
    """A finished engine run: its ``summary.json`` and the columns of its ``results.csv``."""

    summary: dict[str, Any]
    columns: dict[str, np.ndarray]
    out_dir: Path


def plan_run(ssp_path: Path, stop_time_s: float | None) -> tuple[str, Any]:
    """``(system name, master.system.System)`` of ``ssp_path``: record list, base and macro step, step count.

    Raises:
        master.errors.SystemCheckError: every problem found before time zero.
    """
    from master.ssp import read_ssp
    from master.system import load_system

    spec = read_ssp(ssp_path)
    try:
        return spec.name, load_system(spec, stop_time=stop_time_s)
    finally:
        spec.cleanup()


class Recording:
    """``results.csv`` and ``summary.json`` of one engine run in ``out_dir``: :meth:`start` once the system is
    planned, :meth:`write` one row per macro step, :meth:`finish` always (also after a failure: the summary
    then says so and the rows written so far stay).  The columns are typed as our master's: an Integer output
    is written as digits."""

    def __init__(self, engine: str, ssp_path: Path, out_dir: Path):
        self.out_dir = Path(out_dir)
        self.wall0 = time.perf_counter()
        self.summary: dict[str, Any] = {"engine": engine, "ssp": str(ssp_path), "status": "failed", "error": None,
                                        "steps": 0, "simulated_time_s": 0.0}
        self.system: Any = None
        self._writer: ResultsWriter | None = None
        #: the master's signal guard while the engine runs (:func:`recorded_run`): a first SIGINT/SIGTERM ends
        #: the run after the row being written, as our master ends it after the current macro step
        self.interrupts: Any = None

    @property
    def columns(self) -> list[str]:
        """The recorded outputs ``component.variable``, in our master's order."""
        return [f"{component}.{var.name}" for component, var in self.system.record]

    def start(self, name: str, system: Any) -> None:
        self.system = system
        self.summary.update(system=name, start_time=system.start_time, stop_time=system.stop_time,
                            step_size=system.macro_step, base_step_size=system.base_step,
                            steps_planned=system.n_steps)
        self._writer = ResultsWriter(self.out_dir / "results.csv", ["time", *self.columns],
                                     ["Real", *(var.type for _, var in system.record)])

    def write(self, step: int, values: Sequence[float]) -> None:
        """The row of macro step ``step`` (0 = the start time)."""
        self._writer.write_row([self.system.time_at(step * self.system.macro_decimation), *values])
        self.summary["steps"] = step
        if self.interrupts is not None:
            self.interrupts.check()  # RunInterrupted after a signal: the run ends with this step's row

    def fail(self, exc: BaseException) -> None:
        self.summary["status"], self.summary["error"] = ending(exc)

    def finish(self, **extra: Any) -> dict[str, Any]:
        """Close ``results.csv`` and write ``summary.json``; when that fails too (a full disk), say so on stderr."""
        if self._writer is not None:
            self._writer.close()
        if self.system is not None:
            self.summary["simulated_time_s"] = self.summary["steps"] * self.system.macro_step
            self.summary["columns"] = ["time"] + self.columns
        self.summary["wall_time_s"] = time.perf_counter() - self.wall0
        self.summary.update(extra)
        try:
            write_json_atomic(self.out_dir / "summary.json", self.summary)
        except Exception as exc:
            print(f"{self.summary['engine']}: cannot write {self.out_dir / 'summary.json'}: "
                  f"{type(exc).__name__}: {exc}", file=sys.stderr)
        return self.summary


def recorded_run(engine: str, ssp_path: Path, out_dir: Path, stop_time_s: float | None,
                 body: Callable[[Recording, Any], dict[str, Any] | None]) -> dict[str, Any]:
    """Plan the run, then ``body(recording, system)`` runs the engine and writes the rows; the summary says
    ``completed`` when it returns (its dict, if any, is added to the summary) and carries the error otherwise
    (``failed``).

    Signals as our master handles them (:func:`coopfmu.results.run_guarded`): a first SIGINT or SIGTERM ends the
    run after the row being written (:meth:`Recording.write`), a second one cuts that step short;
    ``summary.json`` is written whatever comes meanwhile, then the :class:`master.RunInterrupted` (or a
    ``KeyboardInterrupt``) goes on, carrying the exit code 128 + the signal number."""
    recording = Recording(engine, ssp_path, out_dir)

    def run(interrupts: Any) -> None:
        recording.interrupts = interrupts
        recording.start(*plan_run(ssp_path, stop_time_s))  # SystemCheckError: every problem before time zero
        recording.summary.update(body(recording, recording.system) or {})
        recording.summary["status"] = "completed"

    def end(stop: BaseException | None) -> None:
        if stop is not None:  # ResultsWriteError too: the file and the OS error
            recording.fail(stop)
        recording.finish()

    _, stop = run_guarded(run, end)
    if stop is not None and not isinstance(stop, Exception):  # KeyboardInterrupt (a signal), SystemExit
        raise stop
    return recording.summary


#: what every engine run writes into its folder (registered before it is written: master.run_folder)
ENGINE_FILES = ("results.csv", "summary.json")


def run_in_folder(out_dir: str | os.PathLike, overwrite: bool, engine: str,
                  simulate: Callable[[Path], dict[str, Any]], files: Sequence[str] = ()) -> dict[str, Any]:
    """``simulate(folder)`` in ``out_dir`` claimed for the run (:class:`master.run_folder.RunFolder`: new or
    empty, or a previous run's with ``overwrite``; locked until it returns), having registered
    :data:`ENGINE_FILES` and the engine's own ``files``.

    Raises:
        master.run_folder.OutputFolderError: the folder is refused (nothing in it changed).
    """
    with RunFolder.claim(out_dir, overwrite=overwrite, kind=f"{engine} run") as folder:
        for name in (*ENGINE_FILES, *files):
            folder.file(name)
        return simulate(folder.path)


def read_run(ssp_path: str | os.PathLike, out: Path, engine: str, stderr: str = "") -> EngineRun:
    """The run an engine left in ``out``; EngineError unless it completed (with the engine's error)."""
    summary_path = out / "summary.json"
    if not summary_path.is_file():
        raise EngineError(f"{engine} run of {ssp_path} wrote no {summary_path}:\n{stderr[-4000:]}")
    with open(summary_path, encoding="utf-8") as f:
        summary = json.load(f)
    if summary.get("status") != "completed":
        raise EngineError(f"{engine} run of {ssp_path} {summary.get('status')}: {summary.get('error')}\n"
                          f"{stderr[-4000:]}")
    return EngineRun(summary=summary, columns=read_csv(out / "results.csv"), out_dir=out)


def run_in_child(module: str, engine: str, ssp_path: str | os.PathLike, out_dir: str | os.PathLike,
                 stop_time_s: float | None = None, timeout_s: float | None = None,
                 extra_args: Sequence[str] = (), overwrite: bool = False) -> EngineRun:
    """``python -m <module> SSP --out OUT [--stop-time T] [--overwrite]`` in a child process (which claims
    ``out_dir``: :func:`run_in_folder`); its run (:func:`read_run`)."""
    out = Path(out_dir)
    command = [sys.executable, "-m", module, str(Path(ssp_path).resolve()), "--out", str(out.resolve()), *extra_args]
    if stop_time_s is not None:
        command += ["--stop-time", repr(float(stop_time_s))]
    if overwrite:
        command.append("--overwrite")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(_PACKAGE_ROOT), os.environ.get("PYTHONPATH", "")]),
               PYTHONUTF8="1")
    returncode, stderr = _wait_for_child(command, env, timeout_s)
    if returncode == 2:  # the folder or an option refused: what is in out_dir is not this run's
        raise EngineError(f"{engine} run of {ssp_path} refused:\n{stderr[-4000:]}")
    return read_run(ssp_path, out, engine, stderr)


def _wait_for_child(command: list[str], env: dict[str, str], timeout_s: float | None) -> tuple[int, str]:
    """(exit code, stderr) of the runner's child. Ctrl-C here (a ``KeyboardInterrupt``) lets the child end its
    run as an interrupted one -- it gets SIGINT, its summary is written -- before it goes on (the child is killed
    only if it has not ended within 30 s); past ``timeout_s`` the child is killed (``TimeoutExpired``)."""
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, encoding="utf-8",
                            env=env, cwd=str(_PACKAGE_ROOT))
    try:
        _, stderr = proc.communicate(timeout=timeout_s)
        return proc.returncode, stderr
    except KeyboardInterrupt:
        # a terminal's Ctrl-C reached the child too (it ends after its current step); else it is sent on
        for grace_s, forward in ((1.0, False), (30.0, True)):
            if forward and proc.poll() is None:
                proc.send_signal(signal.SIGINT)
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.communicate(timeout=grace_s)
        raise
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


def engine_main(prog: str, engine: str, simulate: Callable[..., dict[str, Any]], argv: Sequence[str] | None = None,
                add_arguments: Callable[[Any], None] | None = None, files: Sequence[str] = ()) -> None:
    """The command line of an engine runner: ``SSP --out DIR [--overwrite] [--stop-time T]``, the folder
    claimed by :func:`run_in_folder`; exits 0 when completed, 1 when the run failed, 2 for a refused folder or
    option (argparse names the option), 128 + N after signal N (SIGINT: 130, SIGTERM: 143; its summary
    written, nothing ``.tmp`` left, no traceback).

    Leaves without finalizing the interpreter: everything is written and flushed, and the FMUs' embedded
    Python (pinocchio, scipy) can crash while an interpreter that hosted them finalizes.
    """
    import argparse

    parser = argparse.ArgumentParser(prog=prog, description=f"co-simulate an SSP system in {engine}, recording "
                                                            "like coopfmu run")
    parser.add_argument("ssp", help=".ssp archive (or folder with SystemStructure.ssd)")
    parser.add_argument("--out", required=True, type=folder_path,
                        help="output folder (results.csv, summary.json): new or empty (see --overwrite)")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace the files of a previous run in --out (never files no run wrote)")
    parser.add_argument("--stop-time", type=positive_seconds, default=None,
                        help="simulated time [s] (default: the SSP's)")
    if add_arguments is not None:
        add_arguments(parser)
    args = vars(parser.parse_args(argv))
    ssp, out, overwrite, stop_time_s = (Path(args.pop("ssp")), args.pop("out"), args.pop("overwrite"),
                                        args.pop("stop_time"))
    try:
        summary = run_in_folder(out, overwrite, engine, lambda folder: simulate(ssp, folder, stop_time_s, **args),
                                files)
    except OutputFolderError as exc:
        parser.exit(2, f"{prog}: {exc}\n")
    except KeyboardInterrupt as exc:  # RunInterrupted (SIGINT/SIGTERM) carries 128 + the signal number
        print(f"{prog}: {exc or 'interrupted'}; results.csv and summary.json in {out} hold the completed steps",
              file=sys.stderr)
        _leave(getattr(exc, "exit_code", 128 + signal.SIGINT))
    print(json.dumps({k: summary.get(k) for k in ("engine", "system", "status", "error", "steps",
                                                  "simulated_time_s", "wall_time_s")}))
    _leave(0 if summary["status"] == "completed" else 1)


def _leave(exit_code: int) -> None:
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(exit_code)
