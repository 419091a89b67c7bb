"""Plot workers: a command's figures drawn in worker processes started at its beginning, so that matplotlib and the
scenario's plot module are imported on an idle core while the FMUs are checked and the run steps, and the figures
are then drawn in parallel (``coopfmu run SCENARIO``, ``coopfmu demo``; issue 19).

Library calls (``run_cosim(plots=True)``, ``Scenario.plot_run``) draw in their own process as before; a
:class:`PlotPool`'s plotter is an option of :func:`coopfmu.cosim.run_cosim`::

    with PlotPool.start(sc, params) as pool:            # workers start importing now
        run_cosim(sc, params, out, plotter=pool.plotter(overrides))

How many workers: :data:`ENV` (``COOPFMU_PLOT_WORKERS=0`` draws in this process, 1 or more starts that many), else 2
when this process may use 2 cores or more (``os.sched_getaffinity``), else none; never more than the run has
figures. A worker gets the scenario's name and, with each job, the run's parameter override strings, which it loads
as the parent did (``Scenario.load_params``: no pickled objects, no data runs as code); a digest of the loaded
values checks that both processes draw the same parameters.

Protocol (JSON lines): the parent starts ``python -m coopfmu.plot_workers SCENARIO PARENT_PID WAIT_FD DONE_FD``; the
worker imports the scenarios and what their plots need (``Scenario.load_plotting``: ~0.7 s of CPU for the circle),
one worker at a time, in turn: worker k waits for EOF on WAIT_FD, a pipe whose write end is worker k-1's DONE_FD,
which that worker closes when it has imported (or dies); -1: none (this module imports only the standard library
before: two workers importing at once beside the run would take three cores of two and slow the run's steps; pipes,
not a lock file, so that nothing is left behind when the command is killed), then answers
each job line
``{"run_dir", "overrides", "params_digest", "only"}`` with ``{"paths": [...]}`` or ``{"error": {"module",
"class", "args", "message", "figure", "traceback"}}``. It ignores SIGINT (the parent handles Ctrl-C), exits at EOF
on its stdin and, on Linux, when its parent dies (``PR_SET_PDEATHSIG``): it never outlives the command.
"""
from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping, Sequence

if TYPE_CHECKING:  # a worker imports the scenarios (numpy, ...) only when its turn to import comes
    from .scenarios import Scenario

#: environment variable: how many plot workers a command starts (0: draw in the command's own process)
ENV = "COOPFMU_PLOT_WORKERS"
#: workers when :data:`ENV` is unset and this process may use two cores or more
DEFAULT_WORKERS = 2
#: how long a worker that was told to stop may take to exit before it is killed [s]
EXIT_TIMEOUT_S = 10.0
#: how much of a dead worker's stderr an error quotes [characters]
STDERR_TAIL_CHARS = 2000


class PlotWorkerError(RuntimeError):
    """A plot worker could not start, died (killed, crashed) or answered something that is not an answer."""


class PlotWorkersSettingError(ValueError):
    """:data:`ENV` is not a whole number >= 0."""


def worker_count(environ: Mapping[str, str] = os.environ) -> tuple[int, str]:
    """(how many plot workers a command starts, why): :data:`ENV`, else :data:`DEFAULT_WORKERS` with two usable
    cores or more, else 0."""
    text = environ.get(ENV, "").strip()
    if text:
        if not text.isdigit():
            raise PlotWorkersSettingError(f"{ENV}={text!r}: expected a whole number >= 0 (0 draws the figures in "
                                          "the command's own process)")
        return int(text), f"{ENV}={int(text)}"
    usable = getattr(os, "sched_getaffinity", None)  # not on macOS or Windows: every core counts
    cores = len(usable(0)) if usable is not None else (os.cpu_count() or 1)
    return (DEFAULT_WORKERS if cores >= 2 else 0), f"{cores} usable core{'s' if cores != 1 else ''}"


def params_digest(params: Mapping[str, Any]) -> str:
    """A digest of a scenario's loaded parameter values (the same in every process that loads them alike)."""
    values = getattr(params, "file_values", params)
    return hashlib.sha256(json.dumps(values, sort_keys=True, default=repr).encode("utf-8")).hexdigest()


def deal(names: Sequence[str], costs: Mapping[str, float], count: int) -> list[list[str]]:
    """``names`` dealt to ``count`` workers: the costliest first, each to the least loaded (a missing cost counts
    1); each group in the order of ``names``, empty groups left out."""
    loads, groups = [0.0] * count, [[] for _ in range(count)]
    for name in sorted(names, key=lambda n: -costs.get(n, 1.0)):
        k = loads.index(min(loads))
        loads[k] += costs.get(name, 1.0)
        groups[k].append(name)
    return [sorted(g, key=list(names).index) for g in groups if g]


class _Worker:
    """One worker process, its pipes and its stderr (a temporary file: a pipe nobody reads could fill up)."""

    def __init__(self, index: int, scenario: str, wait_fd: int, done_fd: int) -> None:
        self.name = f"plot worker {index + 1}"
        self.stderr = tempfile.TemporaryFile()
        self.stderr_relayed = 0  # how much of it this process has written to its own stderr
        self.job = "starting"
        try:
            self.proc = subprocess.Popen([sys.executable, "-m", __name__, scenario, str(os.getpid()), str(wait_fd),
                                          str(done_fd)], pass_fds=[fd for fd in (wait_fd, done_fd) if fd >= 0],
                                         stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self.stderr,
                                         text=True, encoding="utf-8")
        except OSError as exc:
            self.stderr.close()
            raise PlotWorkerError(f"{self.name} cannot start ({sys.executable} -m {__name__}): {exc}") from exc
        self.name += f" (pid {self.proc.pid})"

    def send(self, job: Mapping[str, Any], what: str) -> None:
        self.job = what
        try:
            self.proc.stdin.write(json.dumps(job) + "\n")
            self.proc.stdin.flush()
        except OSError:  # BrokenPipeError: it is gone
            raise self.died() from None

    def receive(self) -> dict[str, Any]:
        line = self.proc.stdout.readline()
        if not line:
            raise self.died()
        try:
            answer = json.loads(line)
        except ValueError:
            answer = None
        if not isinstance(answer, dict) or not ("paths" in answer or "error" in answer):
            raise PlotWorkerError(f"{self.name} answered {line.strip()[:200]!r} to {self.job}, not a JSON "
                                  "line with 'paths' or 'error'")
        return answer

    def died(self) -> PlotWorkerError:
        """The error for a worker whose pipes closed: its exit status and the tail of its stderr."""
        try:
            status = self.proc.wait(timeout=EXIT_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            status = self.proc.wait()
        how = (f"was killed by {signal.Signals(-status).name} (exit status {status})" if status < 0
               else f"exited with status {status}")
        tail = self.stderr_bytes().decode("utf-8", "replace")[-STDERR_TAIL_CHARS:].strip()
        return PlotWorkerError(f"{self.name} {how} while {self.job}; its stderr "
                               + (f"ends:\n{tail}" if tail else "is empty"))

    def stderr_bytes(self, start: int = 0) -> bytes:
        """What the worker wrote to its stderr from byte ``start`` on (read without moving the file's offset, which
        the worker writes at)."""
        fd = self.stderr.fileno()
        return os.pread(fd, max(os.fstat(fd).st_size - start, 0), start)

    def relay_stderr(self) -> None:
        """Write what the worker wrote to stderr since the last relay (a plot's warnings) to this process's stderr,
        as drawing here would have."""
        new = self.stderr_bytes(self.stderr_relayed)
        if new:
            self.stderr_relayed += len(new)
            sys.stderr.write(new.decode("utf-8", "replace"))

    def close(self, kill: bool) -> None:
        """Tell it to stop (EOF on its stdin; ``kill``: SIGKILL, it may be drawing) and wait for it."""
        try:
            self.proc.stdin.close()
        except OSError:
            pass
        if kill:
            self.proc.kill()
        try:
            self.proc.wait(timeout=EXIT_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.proc.stdout.close()
        self.stderr.close()


def _answered_error(error: Mapping[str, Any], worker: str) -> Exception:
    """The exception a worker answered, as the same class and message when that class is one this process has
    loaded (a worker's answer imports nothing), else a PlotWorkerError quoting it."""
    module = sys.modules.get(str(error.get("module")))
    cls = getattr(module, str(error.get("class")), None) if module is not None else None
    exc = None
    if isinstance(cls, type) and issubclass(cls, Exception):
        try:
            exc = cls(*error.get("args", []))
        except Exception:  # a class whose arguments are not its message
            exc = None
    if exc is None or str(exc) != error.get("message"):
        exc = PlotWorkerError(f"{worker}: {error.get('class')}: {error.get('message')}")
    exc.add_note(f"raised in {worker}:\n{error.get('traceback', '')}")
    exc.plot_figure = error.get("figure")  # which figure raised it (_failure_rank)
    return exc


class PlotPool:
    """The plot workers of one command (none: it draws in its own process); a context manager that stops them and
    waits for them when it ends, killing them when it ends by an exception (a failed or interrupted run)."""

    def __init__(self, scenario: Scenario, count: int, why: str) -> None:
        self.scenario = scenario
        self.workers: list[_Worker] = []
        try:
            self._start_workers(count)
        except BaseException:
            self.close(kill=True)
            raise
        self.drawn_by = (f"{count} worker process{'es' if count != 1 else ''}" if count
                         else f"this process: {why}")

    def _start_workers(self, count: int) -> None:
        """Start ``count`` workers chained by pipes: each imports after the one before it has (module docstring)."""
        wait_fd = -1
        try:
            for k in range(count):
                read_fd, done_fd = os.pipe() if k < count - 1 else (-1, -1)
                try:
                    self.workers.append(_Worker(k, self.scenario.name, wait_fd, done_fd))
                finally:  # the worker holds its own copies now; the next one waits on this pipe
                    for fd in (wait_fd, done_fd):
                        if fd >= 0:
                            os.close(fd)
                    wait_fd = read_fd
        except BaseException:
            if wait_fd >= 0:
                os.close(wait_fd)
            raise

    @classmethod
    def start(cls, scenario: Scenario, params: Mapping[str, Any],
              environ: Mapping[str, str] = os.environ) -> PlotPool:
        """The workers a command with ``params`` uses (:func:`worker_count`, at most one per figure), started."""
        count, why = worker_count(environ)
        return cls(scenario, min(count, len(scenario.plot_names(params))), why)

    def plotter(self, overrides: Sequence[str]) -> Plotter:
        """What :func:`~coopfmu.cosim.run_cosim` draws a run with, whose parameters were loaded from ``overrides``
        (``Scenario.load_params``)."""
        return Plotter(self, [str(o) for o in overrides])

    def draw(self, run_dir: Path, params: Mapping[str, Any], overrides: list[str]) -> list[Path]:
        """The run's figures, as ``Scenario.plot_run`` writes them (the same files, bytes and order)."""
        sc = self.scenario
        if not self.workers:
            return sc.plot_run(run_dir, params)
        names = sc.plot_names(params)
        groups = deal(names, sc.plot_costs, len(self.workers))
        base = {"run_dir": str(run_dir), "overrides": overrides, "params_digest": params_digest(params)}
        answers: list[dict[str, Any] | Exception] = []
        for worker, group in zip(self.workers, groups):
            try:
                worker.send({**base, "only": group}, f"drawing {', '.join(group)} in {run_dir}")
            except PlotWorkerError as exc:
                answers.append(exc)
        answers += [self._receive(w) for w in self.workers[:len(groups)] if w.proc.returncode is None]
        failures = [a for a in answers if isinstance(a, Exception) or "error" in a]
        if failures:
            raise min(failures, key=lambda a: _failure_rank(a, names))
        paths = {Path(p).name: Path(p) for a in answers for p in a["paths"]}
        return [paths[name] for name in names]

    def _receive(self, worker: _Worker) -> dict[str, Any] | Exception:
        try:
            answer = worker.receive()
        except PlotWorkerError as exc:
            return exc
        worker.relay_stderr()
        return _answered_error(answer["error"], worker.name) if "error" in answer else answer

    def close(self, kill: bool = False) -> None:
        """Stop every worker (EOF; ``kill``: at once) and wait for it."""
        workers, self.workers = self.workers, []
        for worker in workers:
            worker.close(kill)

    def __enter__(self) -> PlotPool:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(kill=exc_type is not None)


def _failure_rank(failure: Exception, names: Sequence[str]) -> tuple[int, int]:
    """Which failure a draw raises: a dead worker first, else the error of the figure first in ``names``
    (the one the same draw in one process would have raised)."""
    figure = getattr(failure, "plot_figure", None)
    return (0, 0) if isinstance(failure, PlotWorkerError) else (1, names.index(figure) if figure in names else 0)


class Plotter:
    """A pool's drawing of one run (``run_cosim(plotter=...)``): ``draw`` and what drew it."""

    def __init__(self, pool: PlotPool, overrides: list[str]) -> None:
        self.pool, self.overrides = pool, overrides

    @property
    def drawn_by(self) -> str:
        return self.pool.drawn_by

    def draw(self, run_dir: Path, params: Mapping[str, Any]) -> list[Path]:
        return self.pool.draw(run_dir, params, self.overrides)


# --- the worker process ------------------------------------------------------------------------------
def _die_with_parent(parent_pid: int) -> None:
    """On Linux: SIGTERM when the parent dies (also by SIGKILL, while this worker draws); gone already: exit."""
    if sys.platform.startswith("linux"):
        import ctypes
        pr_set_pdeathsig = 1
        ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, int(signal.SIGTERM), 0, 0, 0)
    if os.getppid() != parent_pid:
        os._exit(1)


def _answer(sc: Scenario, job: Mapping[str, Any], loaded: dict[tuple[str, ...], Any]) -> dict[str, Any]:
    """One job's answer: the written paths, or the error (of the first figure in the job's order that raises)."""
    import traceback
    figure = None
    try:
        key = tuple(job["overrides"])
        params = loaded[key] if key in loaded else loaded.setdefault(key, sc.load_params(list(key)))
        if params_digest(params) != job["params_digest"]:
            raise PlotWorkerError(f"the parameters loaded from {list(key)} differ from the run's")
        run_dir = Path(job["run_dir"])
        try:
            return {"paths": [str(p) for p in sc.plot_run(run_dir, params, only=job["only"])]}
        except Exception:
            for figure in job["only"]:  # which figure raises (a figure drawn twice is the same file)
                sc.plot_run(run_dir, params, only=[figure])
            raise
    except Exception as exc:
        try:
            args = json.loads(json.dumps(list(exc.args)))
        except (TypeError, ValueError):
            args = [str(exc)]
        return {"error": {"module": type(exc).__module__, "class": type(exc).__qualname__, "args": args,
                          "message": str(exc), "figure": figure,
                          "traceback": "".join(traceback.format_exc()[-STDERR_TAIL_CHARS:])}}


def _load_plotting(scenario: str, wait_fd: int, done_fd: int) -> Scenario:
    """The scenario named ``scenario``, its plots' modules imported in turn: after EOF on ``wait_fd`` (the worker before
    has imported, or is gone), then ``done_fd`` closed for the next (-1: none)."""
    if wait_fd >= 0:
        while os.read(wait_fd, 64):  # nothing is written: EOF when the worker before closes its end
            pass
        os.close(wait_fd)
    try:
        from .scenarios import get_scenario
        sc = get_scenario(scenario)
        sc.load_plotting()
    finally:
        if done_fd >= 0:
            os.close(done_fd)
    return sc


def worker_main(argv: Sequence[str]) -> None:
    """``python -m coopfmu.plot_workers SCENARIO PARENT_PID WAIT_FD DONE_FD``: answer jobs on stdin until EOF."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the whole process group: the parent handles it
    _die_with_parent(int(argv[1]))
    answers = os.fdopen(os.dup(1), "w", encoding="utf-8")
    os.dup2(2, 1)  # whatever the plots print goes to stderr, never into the answers
    sc = _load_plotting(argv[0], int(argv[2]), int(argv[3]))
    loaded: dict[tuple[str, ...], Any] = {}
    sys.stdin.reconfigure(encoding="utf-8")
    for line in sys.stdin:
        answers.write(json.dumps(_answer(sc, json.loads(line), loaded)) + "\n")
        answers.flush()
    # EOF: every PNG is written and closed; the interpreter's teardown of matplotlib would only delay the command
    os._exit(0)


if __name__ == "__main__":
    from coopfmu.plot_workers import worker_main as _worker_main  # its errors' classes under their module's name
    _worker_main(sys.argv[1:])
