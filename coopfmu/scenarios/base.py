"""The :class:`Scenario` base: what every scenario shares (parameter loading with option aliases, the
flat figures of a summary); each scenario's folder fills in the rest (see :mod:`coopfmu.scenarios`)."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Mapping

import numpy as np

from foundation import params as P
from foundation.typed import param
from foundation.values import is_finite_number

#: ``cosimulation.rate``: each component at its own step (osp:StepSizeHint), or every component at the system's
#: base step (single-rate: for engines that give every component one step, e.g. OMSimulator)
RATES = ("multi", "uniform")
#: the most rows of ``results.csv`` a run's plots read by default (evenly spaced; a longer run is drawn from every
#: k-th row); a scenario whose figures draw many lines reads fewer (the circle: 2048)
PLOT_MAX_ROWS = 16384


class PlotError(ValueError):
    """The data of a run cannot be plotted (missing file or column, empty results)."""


def rate_param() -> str:
    """The one declaration of a run's ``rate`` (:data:`RATES`); the sampled blocks keep their own clock either
    way (fmus/sampled.py)."""
    return param("multi", "multi: each component at its own step; uniform: every component at the base step "
                          "(engines that give every component one step)", choices=RATES)


@dataclass(frozen=True, eq=False)
class ScenarioParameters(Mapping):
    """A scenario's parameters as loaded: the file's values after overrides (read by dotted key as a nested
    mapping, the way ``--set`` and sweeps name them) and, in a subclass, the typed values of its blocks
    built from them once. Treat it as read-only: the typed values do not follow a changed file value."""

    file_values: Mapping[str, Any]
    source: str

    def __getitem__(self, key: str) -> Any:
        return self.file_values[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self.file_values)

    def __len__(self) -> int:
        return len(self.file_values)


class Scenario:
    """One scenario: parameter file, FMU blocks, SSP system, reference, summary, plots, comparison.

    Subclasses set the class attributes and implement the methods that raise NotImplementedError.
    """

    #: the one spelling: CLI word and ``summary["scenario"]``
    name: str = ""
    #: its parameter file: a stem of ``foundation/data/<parameter_file>.toml`` or a path
    parameter_file: str | Path = ""
    #: CLI option (``--controller``) -> parameter key; also accepted as override aliases
    options: Mapping[str, str] = {}
    #: model names of the FMUs its system uses (:data:`fmus.build.BLOCKS`)
    fmu_models: tuple[str, ...] = ()
    #: file name of the SSP archive a co-simulation writes into its run folder
    ssp_file: str = ""
    #: how ``coopfmu compare`` tabulates and draws its runs (:class:`coopfmu.compare.ScenarioComparison`)
    comparison: Any = None

    # --- parameters ------------------------------------------------------------------------------
    def load_params(self, overrides: Mapping[str, Any] | Iterable[str] | None = None) -> ScenarioParameters:
        """The scenario's parameters with ``overrides`` (``"key=value"`` strings or a mapping) applied: the
        file read once, its values built into the typed values of the scenario's blocks once.

        An option name (``controller=baseline``) stands for its parameter key (``controller.variant``).

        Raises:
            foundation.params.ParameterError: naming the file and key (unknown, bad type, out of range,
                not one of the choices, used by no block).
        """
        path = self.parameter_path()
        return self.build_parameters(P.load(path=path, overrides=self._resolve_aliases(overrides)), str(path))

    def parameter_path(self) -> Path:
        """The parameter file: :attr:`parameter_file` as a path, or ``foundation/data/<stem>.toml``."""
        if isinstance(self.parameter_file, Path):
            return self.parameter_file
        return P.scenario_file(self.parameter_file)

    def build_parameters(self, values: dict[str, Any], source: str) -> ScenarioParameters:
        """The typed parameters of the scenario's blocks from the file's ``values`` (ParameterError naming
        ``source`` and the key); by default the values alone."""
        return ScenarioParameters(values, source)

    def choices(self, key: str) -> tuple[str, ...] | None:
        """The values a string parameter ``key`` may take (for the CLI's option choices), or None."""
        return None

    def _resolve_aliases(self, overrides: Mapping[str, Any] | Iterable[str] | None):
        if overrides is None:
            return None
        if isinstance(overrides, Mapping):
            return {self.options.get(k, k): v for k, v in overrides.items()}
        resolved = []
        for item in overrides:
            key, sep, value = str(item).partition("=")
            resolved.append(f"{self.options.get(key.strip(), key.strip())}{sep}{value}" if sep else item)
        return resolved

    def check_run(self, params: Mapping[str, Any], stop_time_s: float | None = None) -> None:
        """Reject, before anything is built or run, what the run cannot use (ParameterError naming the key)."""

    def stop_time_s(self, params: Mapping[str, Any], stop_time_s: float | None = None) -> float:
        """The run's end [s]: ``stop_time_s`` or the parameter file's."""
        raise NotImplementedError

    # --- co-simulation ---------------------------------------------------------------------------
    def system(self, params: Mapping[str, Any], fmu_dir: Path, stop_time_s: float | None = None):
        """The SSP system (``master.SystemSpec``) of the FMUs in ``fmu_dir`` with ``params`` bound."""
        raise NotImplementedError

    def run_keys(self, params: Mapping[str, Any], kind: str) -> dict[str, Any]:
        """What every summary of a run carries, also a failed run's: scenario, kind (and a scenario's own
        variant keys, e.g. the controller)."""
        return {"scenario": self.name, "kind": kind}

    # --- results ---------------------------------------------------------------------------------
    def summarize(self, params: Mapping[str, Any], columns: Mapping[str, np.ndarray]) -> dict[str, Any]:
        """The scenario's figures computed from recorded columns (reference and co-simulation alike)."""
        from ..results import column_chunks
        return self.summarize_chunks(params, column_chunks(columns))

    def summarize_chunks(self, params: Mapping[str, Any],
                         chunks: Iterable[Mapping[str, np.ndarray]]) -> dict[str, Any]:
        """:meth:`summarize` of columns given in consecutive chunks of rows, holding one chunk at a time (the
        same numbers, to rounding, whatever the chunks). A scenario that implements only :meth:`summarize` gets
        the chunks joined (its memory then grows with the run)."""
        if type(self).summarize is Scenario.summarize:
            raise NotImplementedError(f"scenario {self.name!r} implements neither summarize_chunks nor summarize")
        parts = list(chunks)
        return self.summarize(params, {name: np.concatenate([c[name] for c in parts]) for name in parts[0]}
                              if parts else {"time": np.zeros(0)})

    def summarize_file(self, params: Mapping[str, Any], results_csv: Path) -> dict[str, Any]:
        """:meth:`summarize` of a run's ``results.csv``, read in chunks: memory bounded whatever the run's
        length."""
        from ..results import read_csv_chunks
        return self.summarize_chunks(params, read_csv_chunks(results_csv))

    def figures(self, summary: Mapping[str, Any]) -> dict[str, float | int]:
        """Flat ``{name: number}`` of the scenario's scalar figures in ``summary`` (None values left out)."""
        raise NotImplementedError

    def figure_names(self, params: Mapping[str, Any], stop_time_s: float | None = None) -> list[str]:
        """Every name :meth:`figures` can return for a run with ``params`` (the figure columns of a
        campaign's ``runs.csv``, fixed before any run); a run may leave some out (None values)."""
        raise NotImplementedError

    def run_reference(self, params: Mapping[str, Any], out_dir: Path | None,
                      stop_time_s: float | None = None, progress: Callable[[int, int], None] | None = None,
                      keep_series: bool = True):
        """The monolithic reference; with ``out_dir`` it writes ``results.csv`` and ``summary.json``.
        The result has ``.summary`` and ``.series`` (the co-simulation's column names; with ``out_dir`` and
        ``keep_series`` False not kept: the run's memory does not grow with its length)."""
        raise NotImplementedError(f"scenario {self.name!r} has no monolithic reference (coopfmu run it)")

    #: relative drawing cost of each PNG :meth:`plot_run` writes (file name -> cost, measured; a missing name
    #: counts 1): how figures are dealt to plot workers (:mod:`coopfmu.plot_workers`)
    plot_costs: Mapping[str, float] = {}

    #: the file names of the PNGs :meth:`plot_run` writes, in its order (those of every run; a scenario whose
    #: figures depend on the parameters overrides :meth:`plot_names` instead)
    run_plots: tuple[str, ...] = ()

    def plot_names(self, params: Mapping[str, Any]) -> list[str]:
        """The file names of the PNGs :meth:`plot_run` writes for a run with ``params``, in its order
        (:attr:`run_plots`)."""
        return list(self.run_plots)

    def load_plotting(self) -> None:
        """Import what :meth:`plot_run` needs (matplotlib, the scenario's plot module) ahead of drawing: a plot
        worker does it while the run steps; nothing by default."""

    def plot_run(self, run_dir: Path, params: Mapping[str, Any],
                 columns: Mapping[str, np.ndarray] | None = None, *,
                 only: Iterable[str] | None = None) -> list[Path]:
        """Write the run's PNG figures into ``run_dir`` (from ``columns`` or a bounded read of its ``results.csv``,
        :data:`PLOT_MAX_ROWS` rows at most): all of them, or those of :meth:`plot_names` named in ``only``, in
        that order; none by default."""
        self.plot_selection(params, only)
        return []

    def plot_selection(self, params: Mapping[str, Any], only: Iterable[str] | None) -> list[str]:
        """The names of :meth:`plot_names` to draw: all, or those in ``only`` (in plot_names' order).

        Raises:
            ValueError: ``only`` names a figure the scenario does not draw.
        """
        names = self.plot_names(params)
        if only is None:
            return names
        wanted = set(only)
        unknown = sorted(wanted - set(names))
        if unknown:
            raise ValueError(f"scenario {self.name!r} draws no figure {', '.join(unknown)} (it draws "
                             f"{', '.join(names) or 'none'})")
        return [n for n in names if n in wanted]

    def describe(self, summary: Mapping[str, Any]) -> list[str]:
        """Lines the CLI prints after a run: the headline figures."""
        return [f"  {k}: {v:.6g}" for k, v in self.figures(summary).items()]


def numeric_items(values: Mapping[str, Any], prefix: str = "") -> dict[str, float | int]:
    """``{prefix + key: value}`` for the finite numbers (not bools) in ``values``."""
    return {f"{prefix}{k}": v for k, v in values.items() if is_finite_number(v)}
