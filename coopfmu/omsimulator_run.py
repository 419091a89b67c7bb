"""Run an SSP system in OMSimulator (OpenModelica's FMI/SSP engine) and record what our master records.

OMSimulator runs as its own program, ``OMSimulator SYSTEM.ssp --mode=cs --stopTime=T --resultFile=F.csv``;
the FMUs run in it through their own FMI binary (fmus/native/; no Python of ours in between). What it needs from the SSP
and what it does (its ``Model.cpp``/``SystemWC.cpp``, and tools/omsimulator/README.md):

* its own system annotation, the first of ``ssd:System`` (``oms:FixedStepMaster`` with the step; our writer
  adds it, :mod:`master.ssp`); no component annotations, no String connectors or bindings
  (``coopfmu export-ssp SCENARIO --rate uniform`` or ``--mechanics container`` write such files);
* one step for every component; after each step it sets the inputs along the connections in the order of
  its dependency graph and solves algebraic loops: it resolves direct feedthrough at communication points,
  as our master's ``--feedthrough resolve``;
* its time is accumulated (``t + h`` per step), so :func:`simulate` picks the rows nearest ``t0 + k*H``
  (within 1e-9 s) and fails when one is missing;
* its CSV names a column ``<model>.<system>.<component>.<variable>``, prints 12 significant digits and writes
  two rows per time after the start (before and after the exchange); the last row of a time is the
  communication point. Its single row at the start time shows direct-feedthrough outputs before its initial
  exchange (e.g. the controllers' ``u`` as evaluated with the inputs at their start values): state outputs
  and everything after the start agree with our master's;
* it aborts the whole process when an FMU logs a message with a NULL category (pythonfmu's own binary does so
  for a Python exception in a block); ours logs every message in a declared category. When an FMU fails a step
  it logs the FMU's message, ends the run there, writes the failed step's values as a row at the step's start
  and at the stop time, and exits with status 0: those two rows are dropped here and the run fails at the first
  missing row with OMSimulator's error lines (the block's message among them), the rows before it kept.

:func:`simulate` writes ``results.csv`` (our master's columns and rows, :mod:`coopfmu.engines`) and
``summary.json``; OMSimulator's own CSV and log stay beside them (``omsimulator.csv``, ``omsimulator.log``).
"""
from __future__ import annotations

import contextlib
import csv
import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any, Sequence

from .engines import EngineError, EngineRun, Recording, engine_main, read_run, recorded_run, run_in_folder

#: environment variable naming the OMSimulator executable (else ``OMSimulator`` on PATH)
OMSIMULATOR_ENV = "COOPFMU_OMSIMULATOR"
RESULT_FILE, LOG_FILE = "omsimulator.csv", "omsimulator.log"
#: what OMSimulator itself writes into the run folder, beside results.csv and summary.json
OMSIMULATOR_FILES = (RESULT_FILE, LOG_FILE)
_TIME_TOLERANCE_S = 1e-9
#: what OMSimulator logs when an FMU's fmi2DoStep did not return fmi2OK (it then ends the run, exit status 0)
_STEP_FAILED = "fmi2_doStep failed"


class OmsimulatorError(EngineError):
    """OMSimulator is missing, refused the system or failed; names the file and carries its log."""


def find_omsimulator(executable: str | os.PathLike | None = None) -> Path:
    """The OMSimulator executable: ``executable``, else ``$COOPFMU_OMSIMULATOR``, else ``OMSimulator`` on PATH.

    Raises:
        OmsimulatorError: none of them is an executable file (the message says where to get one).
    """
    candidates = [executable, os.environ.get(OMSIMULATOR_ENV), shutil.which("OMSimulator")]
    for candidate in candidates:
        if candidate and Path(candidate).is_file() and os.access(candidate, os.X_OK):
            return Path(candidate).resolve()
    raise OmsimulatorError(f"no OMSimulator executable (given: {executable!r}, ${OMSIMULATOR_ENV}: "
                           f"{os.environ.get(OMSIMULATOR_ENV)!r}, none on PATH); unpack "
                           "tools/omsimulator/omsimulator-linux64.tar.xz and give its install/bin/OMSimulator")


def unpack_omsimulator(tarball: str | os.PathLike, cache_root: str | os.PathLike | None = None) -> Path:
    """The OMSimulator executable of a build tarball (``tools/omsimulator/omsimulator-linux64.tar.xz``), unpacked
    once into ``<cache_root>/omsimulator-<sha256 prefix>/`` (default ``$XDG_CACHE_HOME/coopfmu``, else
    ``~/.cache/coopfmu``); checked to run (``--version``).

    Raises:
        OmsimulatorError: the tarball is missing or the program does not run here.
    """
    import hashlib
    import tarfile

    tarball = Path(tarball)
    if not tarball.is_file():
        raise OmsimulatorError(f"{tarball} is missing (tools/omsimulator/README.md)")
    digest = hashlib.sha256(tarball.read_bytes()).hexdigest()[:16]
    root = Path(cache_root) if cache_root else Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "coopfmu"
    folder = root / f"omsimulator-{digest}"
    program = folder / "install" / "bin" / "OMSimulator"
    if not program.is_file():
        root.mkdir(parents=True, exist_ok=True)
        work = Path(tempfile.mkdtemp(prefix=folder.name + ".", dir=root))
        with tarfile.open(tarball) as archive:
            archive.extractall(work, filter="tar")
        try:
            work.rename(folder)  # atomic: a concurrent process that won the race keeps its copy
        except OSError:
            shutil.rmtree(work, ignore_errors=True)
    proc = subprocess.run([str(program), "--version"], capture_output=True, text=True, encoding="utf-8",
                          errors="replace", timeout=60)
    if proc.returncode != 0 or "OMSimulator" not in proc.stdout:
        raise OmsimulatorError(f"{program} does not run here (exit {proc.returncode}): {proc.stdout}{proc.stderr}")
    return program


def run_omsimulator(ssp_path: str | os.PathLike, out_dir: str | os.PathLike, stop_time_s: float | None = None,
                    timeout_s: float | None = None, executable: str | os.PathLike | None = None,
                    overwrite: bool = False) -> EngineRun:
    """Co-simulate ``ssp_path`` in OMSimulator; ``results.csv``/``summary.json`` (and OMSimulator's own CSV and
    log) in ``out_dir``, a new or empty folder, or a previous run's with ``overwrite`` (:mod:`master.run_folder`).

    Raises:
        OmsimulatorError: OMSimulator is missing, or the run did not complete (with its log).
        master.run_folder.OutputFolderError: ``out_dir`` is refused (nothing in it changed).
    """
    out = Path(out_dir)
    program = str(find_omsimulator(executable))
    run_in_folder(out, overwrite, "OMSimulator",
                  lambda folder: simulate(Path(ssp_path), folder, stop_time_s, executable=program, timeout_s=timeout_s),
                  OMSIMULATOR_FILES)
    try:
        return read_run(ssp_path, out, "OMSimulator")
    except EngineError as exc:
        raise OmsimulatorError(str(exc)) from None


def simulate(ssp_path: Path, out_dir: Path, stop_time_s: float | None = None, executable: str | None = None,
             timeout_s: float | None = None) -> dict[str, Any]:
    """Run ``ssp_path`` in OMSimulator and convert its CSV; write ``results.csv`` and ``summary.json``."""
    def body(recording: Recording, system: Any) -> dict[str, Any]:
        program = find_omsimulator(executable)
        started = time.perf_counter()
        rows, messages = _run(program, Path(ssp_path).resolve(), Path(out_dir).resolve(), system.stop_time,
                              timeout_s, recording.interrupts)
        omsimulator_wall_s = time.perf_counter() - started
        columns = _columns(rows[0], recording.summary["system"], recording.columns)
        by_time = _last_rows(rows[1:])
        times = sorted(by_time)
        if any(_STEP_FAILED in line for line in messages):
            # after a failed step it writes the failed step's values as the last row of the step's start time and
            # as a row at the stop time: neither is a state the system reached
            for t in times[-2:]:
                del by_time[t]
            del times[-2:]
        for k in range(system.n_steps + 1):
            row = _row_at(by_time, times, system.time_at(k * system.macro_decimation), messages)
            recording.write(k, [float(row[i]) for i in columns])
        # OMSimulator's own process (loading, simulating, writing its CSV), without the conversion to ours
        return {"omsimulator": str(program), "omsimulator_messages": messages,
                "omsimulator_wall_time_s": omsimulator_wall_s}

    return recorded_run("OMSimulator", ssp_path, out_dir, stop_time_s, body)


def _run(program: Path, ssp: Path, out: Path, stop_time_s: float, timeout_s: float | None,
         interrupts: Any = None) -> tuple[list[list[str]], list[str]]:
    """OMSimulator's CSV rows (header first) and its warning and error lines; its log goes to
    ``out/omsimulator.log``. A run fails on a non-zero exit or no rows (an FMU's error message alone does not
    fail it: fmucontainer's FMU logs "Solver configure" as an error when it starts)."""
    with tempfile.TemporaryDirectory(prefix="coopfmu_oms_") as tmp:
        command = [str(program), str(ssp), "--mode=cs", f"--stopTime={stop_time_s!r}",
                   f"--resultFile={out / RESULT_FILE}", f"--tempDir={tmp}", f"--workingDir={tmp}"]
        returncode, log = _wait_for_omsimulator(command, tmp, timeout_s, interrupts)
    (out / LOG_FILE).write_text(log, encoding="utf-8")
    if interrupts is not None:
        interrupts.check()  # a signal (also one OMSimulator got from the terminal itself) ends it interrupted
    messages = [line for line in log.splitlines() if line.startswith(("error:", "warning:"))]
    if returncode != 0 or not (out / RESULT_FILE).is_file():
        errors = [line for line in messages if line.startswith("error:")]
        raise OmsimulatorError(f"OMSimulator exited with {returncode} on {ssp}: "
                               f"{'; '.join(errors) or log[-2000:]}")
    with open(out / RESULT_FILE, newline="", encoding="utf-8") as f:
        rows = [[v.strip() for v in row] for row in csv.reader(f) if row]
    if len(rows) < 2:
        raise OmsimulatorError(f"OMSimulator wrote no rows to {out / RESULT_FILE}")
    return rows, messages


def _wait_for_omsimulator(command: list[str], cwd: str, timeout_s: float | None, interrupts: Any) -> tuple[int, str]:
    """(exit code, stdout + stderr) of OMSimulator; one run is one step for the master's signal guard
    ``interrupts``: a SIGINT or SIGTERM it received is sent on to OMSimulator, which is then waited for (killed
    after 10 s; :func:`_run` then ends the run interrupted); whatever ends this wait, OMSimulator is not left
    running. A run past ``timeout_s`` raises ``subprocess.TimeoutExpired``."""
    with tempfile.TemporaryFile("w+", encoding="utf-8", errors="replace") as log:
        proc = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, cwd=cwd)
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        try:
            while proc.poll() is None:
                if interrupts is not None and interrupts.requested is not None:
                    proc.send_signal(interrupts.requested)
                    with contextlib.suppress(subprocess.TimeoutExpired):  # then killed below
                        proc.wait(timeout=10.0)
                    break
                if deadline is not None and time.monotonic() > deadline:
                    raise subprocess.TimeoutExpired(command, timeout_s)
                time.sleep(0.02)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        log.seek(0)
        return proc.returncode, log.read()


def _columns(header: Sequence[str], system_name: str, recorded: Sequence[str]) -> list[int]:
    """Position of each recorded ``component.variable`` in OMSimulator's header (``<model>.<system>.`` + it)."""
    position = {name: i for i, name in enumerate(header)}
    prefix = f"{system_name}.{system_name}."
    missing = [c for c in recorded if prefix + c not in position]
    if missing:
        raise OmsimulatorError(f"OMSimulator's result has no column {prefix + missing[0]} "
                               f"({len(missing)} recorded outputs missing)")
    return [position[prefix + c] for c in recorded]


def _last_rows(rows: Sequence[Sequence[str]]) -> dict[float, Sequence[str]]:
    """The last row of every time (the values after the exchange at that communication point)."""
    by_time: dict[float, Sequence[str]] = {}
    for row in rows:
        by_time[float(row[0])] = row
    return by_time


def _row_at(by_time: dict[float, Sequence[str]], times: list[float], t: float,
            messages: Sequence[str]) -> Sequence[str]:
    """The row at communication point ``t``. None there: the run ended early, which OMSimulator does with exit
    status 0 when an FMU fails a step (it logs the FMU's message and stops): the error names those messages."""
    import bisect
    i = bisect.bisect_left(times, t - _TIME_TOLERANCE_S)
    if i == len(times) or abs(times[i] - t) > _TIME_TOLERANCE_S:
        errors = [line for line in messages if line.startswith("error:")]
        raise OmsimulatorError(f"OMSimulator's result has no row at t = {t!r} s"
                               + (f": {'; '.join(errors)}" if errors else ""))
    return by_time[times[i]]


def _add_arguments(parser: Any) -> None:
    parser.add_argument("--omsimulator", dest="executable", default=None,
                        help=f"the OMSimulator executable (default ${OMSIMULATOR_ENV}, else OMSimulator on PATH)")


def main(argv: Sequence[str] | None = None) -> None:
    engine_main("python -m coopfmu.omsimulator_run", "OMSimulator", simulate, argv, _add_arguments,
                OMSIMULATOR_FILES)


if __name__ == "__main__":
    main()
