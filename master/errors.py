"""Exceptions raised by the co-simulation master.

Two kinds of failure are kept apart on purpose:

* :class:`SystemCheckError` -- something is wrong with the *system description*
  (SSP file, FMU files, connections, parameters, step sizes).  Raised before
  time zero, after **all** checks have run, so one run of the checker lists every
  problem.  ``.problems`` holds one :class:`Problem` per finding.
* :class:`MasterError` -- something went wrong *while simulating*: an FMU call
  returned ``fmi2Error``/``fmi2Fatal``/``fmi2Discard``, or an output became NaN
  or infinite.  It names the component, the FMI call, the simulation time and
  carries the FMU's own log messages.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Problem:
    """One finding of the system check.

    ``where`` is the file the finding is about (SSD, SSV or FMU path),
    ``component`` and ``variable`` are empty when they do not apply.
    """

    message: str
    where: str = ""
    component: str = ""
    variable: str = ""

    def __str__(self) -> str:
        parts = []
        if self.where:
            parts.append(self.where)
        if self.component:
            name = self.component + ("." + self.variable if self.variable else "")
            parts.append(name)
        elif self.variable:
            parts.append(self.variable)
        prefix = ": ".join(parts)
        return f"{prefix}: {self.message}" if prefix else self.message


class SystemCheckError(Exception):
    """The system description has one or more problems (raised before time zero)."""

    def __init__(self, problems: list[Problem], warnings: list[str] | None = None):
        self.problems: list[Problem] = list(problems)
        self.warnings: list[str] = list(warnings or [])
        n = len(self.problems)
        lines = [f"system check failed with {n} problem{'s' if n != 1 else ''}:"]
        lines += [f"  - {p}" for p in self.problems]
        super().__init__("\n".join(lines))


@dataclass
class FmuLogMessage:
    """A message an FMU passed to the logger callback."""

    instance: str
    status: str  # "OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"
    category: str
    message: str

    def __str__(self) -> str:
        cat = f" [{self.category}]" if self.category else ""
        return f"[{self.status}]{cat} {self.message}"


class MasterError(Exception):
    """A failure during initialization or stepping.

    Attributes: ``component`` (instance name), ``call`` (FMI function name or
    ``"check"`` for NaN/Inf checks), ``time`` (simulation time in s at which the
    call was made), ``variable`` (for value checks), ``status`` (FMI status
    label or ``None``), ``fmu_messages`` (the FMU's log messages, oldest first).
    """

    def __init__(
        self,
        message: str,
        *,
        component: str = "",
        call: str = "",
        time: float | None = None,
        variable: str = "",
        status: str | None = None,
        fmu_messages: list[FmuLogMessage] | None = None,
    ):
        self.component = component
        self.call = call
        self.time = time
        self.variable = variable
        self.status = status
        self.fmu_messages: list[FmuLogMessage] = list(fmu_messages or [])
        self.reason = message
        text = message
        if self.fmu_messages:
            text += "\n  FMU log messages (last {}):".format(len(self.fmu_messages))
            text += "".join(f"\n    {m}" for m in self.fmu_messages)
        super().__init__(text)


class StepDiscarded(MasterError):
    """``fmi2DoStep`` returned fmi2Discard and the step could not be retried smaller (run status "discarded")."""


class FmuTerminated(MasterError):
    """An FMU ended the simulation itself: fmi2Discard with ``fmi2Terminated`` (run status "terminated").

    Not a failure: :func:`~master.run.run_system` returns normally. ``time`` is where the FMU's model ended
    (its ``fmi2LastSuccessfulTime`` when it tells, else the start of the step).
    """


class ResultsWriteError(MasterError):
    """A results file could not be written (disk full, file size limit, permissions): names the file and the OS
    error (run status "failed"); the file keeps every whole row written before."""

    def __init__(self, path: object, error: OSError, what: str = "write"):
        self.path = str(path)
        self.os_error = error
        reason = f"[Errno {error.errno}] {error.strerror}" if error.errno else str(error)
        super().__init__(f"cannot {what} {self.path}: {reason}", call=what)


class RunInterrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM stopped the run (status "interrupted"); ``signal_name``, ``exit_code`` (128 + signal
    number, as a shell reports it) and ``aborted`` (a second signal stopped it inside a step)."""

    def __init__(self, signum: int, aborted: bool = False):
        import signal

        self.signum = signum
        self.signal_name = signal.Signals(signum).name
        self.exit_code = 128 + signum
        self.aborted = aborted
        how = "aborted at once by a second" if aborted else "interrupted by"
        super().__init__(f"{how} {self.signal_name}")


def format_time(t_s: float | None) -> str:
    """A simulation time for messages: ``0.009 s`` (12 significant digits hide the grid's round-off, as in
    ``t0 + n*h`` = 0.009000000000000001)."""
    return "?" if t_s is None else f"{t_s:.12g} s"


@dataclass
class CheckReport:
    """Collects problems and warnings while checking; raises once at the end."""

    problems: list[Problem] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    def add(self, message: str, where: str = "", component: str = "", variable: str = "") -> None:
        self.problems.append(Problem(message, where, component, variable))

    def warn(self, message: str, where: str = "", component: str = "", variable: str = "") -> None:
        self.warnings.append(str(Problem(message, where, component, variable)))

    def raise_if_problems(self) -> None:
        if self.problems:
            raise SystemCheckError(self.problems, self.warnings)
