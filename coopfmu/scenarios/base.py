"""The :class:`Scenario` base: what every scenario shares (parameter loading with option aliases, the
flat figures of a summary); each scenario's folder fills in the rest (see :mod:`coopfmu.scenarios`)."""
from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

import numpy as np

from foundation import params as P
from foundation.values import is_finite_number


class Scenario:
    """One scenario: parameter file, FMU blocks, SSP system, reference, summary, plots, comparison.

    Subclasses set the class attributes and implement the methods that raise NotImplementedError.
    """

    #: the one spelling: CLI word and ``summary["scenario"]``
    name: str = ""
    #: stem of its parameter file ``foundation/data/<parameter_file>.toml``
    parameter_file: str = ""
    #: CLI option (``--controller``) -> parameter key; also accepted as override aliases
    options: Mapping[str, str] = {}
    #: model names of the FMUs its system uses (:data:`fmus.build.BLOCKS`)
    fmu_models: tuple[str, ...] = ()
    #: file name of the SSP archive a co-simulation writes into its run folder
    ssp_file: str = ""
    #: how ``coopfmu compare`` tabulates and draws its runs (:class:`coopfmu.compare.ScenarioComparison`)
    comparison: Any = None

    # --- parameters ------------------------------------------------------------------------------
    def load_params(self, overrides: Mapping[str, Any] | Iterable[str] | None = None) -> dict[str, Any]:
        """The scenario's parameters with ``overrides`` (``"key=value"`` strings or a mapping) applied.

        An option name (``controller=baseline``) stands for its parameter key (``controller.variant``).

        Raises:
            foundation.params.ParameterError: naming the file and key (unknown, bad type, out of range).
        """
        return P.load(self.parameter_file, self._resolve_aliases(overrides))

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
        """What every summary of a run carries, also a failed run's: scenario, kind, the chosen variant."""
        raise NotImplementedError

    # --- results ---------------------------------------------------------------------------------
    def summarize(self, params: Mapping[str, Any], columns: Mapping[str, np.ndarray]) -> dict[str, Any]:
        """The scenario's figures computed from recorded columns (reference and co-simulation alike)."""
        raise NotImplementedError

    def figures(self, summary: Mapping[str, Any]) -> dict[str, float | int]:
        """Flat ``{name: number}`` of the scenario's scalar figures in ``summary`` (None values left out)."""
        raise NotImplementedError

    def figure_names(self, params: Mapping[str, Any], stop_time_s: float | None = None) -> list[str]:
        """Every name :meth:`figures` can return for a run with ``params`` (the figure columns of a
        campaign's ``runs.csv``, fixed before any run); a run may leave some out (None values)."""
        raise NotImplementedError

    def run_reference(self, params: Mapping[str, Any], out_dir: Path | None,
                      stop_time_s: float | None = None, progress: Callable[[int, int], None] | None = None):
        """The monolithic reference; with ``out_dir`` it writes ``results.csv`` and ``summary.json``.
        The result has ``.summary`` and ``.series`` (the co-simulation's column names)."""
        raise NotImplementedError

    def plot_run(self, run_dir: Path, params: Mapping[str, Any],
                 columns: Mapping[str, np.ndarray] | None = None) -> list[Path]:
        """Write the run's PNG figures into ``run_dir`` (from ``columns`` or its ``results.csv``)."""
        raise NotImplementedError

    def describe(self, summary: Mapping[str, Any]) -> list[str]:
        """Lines the CLI prints after a run: the headline figures."""
        return [f"  {k}: {v:.6g}" for k, v in self.figures(summary).items()]


def numeric_items(values: Mapping[str, Any], prefix: str = "") -> dict[str, float | int]:
    """``{prefix + key: value}`` for the finite numbers (not bools) in ``values``."""
    return {f"{prefix}{k}": v for k, v in values.items() if is_finite_number(v)}
