"""coopfmu master: a generic FMI 2.0 co-simulation master for SSP systems.

It knows FMI and SSP, nothing about what the FMUs model.

Public API::

    from master import run_system, inspect, read_ssp, write_ssp
    result = run_system("system.ssp", "out/", stop_time=2.0)   # -> RunResult
    result.summary["status"], result["plant.q1"]

* :func:`run_system` -- check, initialize and co-simulate (``master.run``, the execution;
  the algorithms are ``master.algorithm`` (:class:`Algorithm`, :func:`make_algorithm`), the observers
  ``master.observers`` (:class:`Observer`: ``run_system(..., observers=[...])``), the output folder
  ``master.run_folder`` (:class:`RunFolder`), results ``master.results`` (:class:`ResultsWriter`))
* :func:`inspect` -- describe an FMU or SSP system (``master.inspect``)
* :func:`read_ssp` / :func:`write_ssp` and the spec classes (``master.ssp``)
* :func:`load_system` -- only the checks before time zero (``master.system``)
* :class:`SystemCheckError` (``.problems``), :class:`MasterError` and the run outcomes
  :class:`StepDiscarded`, :class:`FmuTerminated`, :class:`RunInterrupted` (``master.errors``)
"""

from .algorithm import Algorithm, make_algorithm
from .errors import (FmuLogMessage, FmuTerminated, MasterError, Problem, ResultsWriteError, RunInterrupted,
                     StepDiscarded, SystemCheckError)
from .inspect import format_inspect, inspect
from .observers import ObservedRun, Observer
from .results import ResultsWriter
from .run import ALGORITHMS, FEEDTHROUGH, RunResult, delay_table, run_system
from .run_folder import OutputFolderError, RunFolder
from .ssp import (
    ComponentSpec,
    ConnectionSpec,
    ConnectorSpec,
    ParameterValue,
    SystemSpec,
    read_ssp,
    write_ssp,
)
from .system import System, load_system

__all__ = [
    "run_system",
    "RunResult",
    "Observer",
    "ObservedRun",
    "Algorithm",
    "make_algorithm",
    "RunFolder",
    "OutputFolderError",
    "ResultsWriter",
    "ResultsWriteError",
    "ALGORITHMS",
    "FEEDTHROUGH",
    "delay_table",
    "inspect",
    "format_inspect",
    "read_ssp",
    "write_ssp",
    "SystemSpec",
    "ComponentSpec",
    "ConnectionSpec",
    "ConnectorSpec",
    "ParameterValue",
    "load_system",
    "System",
    "SystemCheckError",
    "MasterError",
    "StepDiscarded",
    "FmuTerminated",
    "RunInterrupted",
    "Problem",
    "FmuLogMessage",
]
