"""The uncertain-length scenario (seed 002, Erhart & Hirche, spec §7, §8.4): two velocity-controlled end
effectors rotate a grasped object of unknown length and estimate the length with an adaptive law.

Modules: :mod:`.system` (the SSP system of EH_Plant, EH_Object and EH_Ctrl, and why it runs jacobi),
:mod:`.reference` (the in-process reference of model (b)), :mod:`.metrics`, :mod:`.plots`.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

import numpy as np

from foundation import params as P

from ...compare import Index, ScenarioComparison
from ..base import Scenario, numeric_items
from .metrics import FIGURE_KEYS, NAME, RUN_PLOTS
from .parameters import UncertainLengthParameters, UncertainLengthRun, build_uncertain_length_parameters


def _comparison_figures(summaries, dirs, out: Path) -> list[Path]:
    from .plots import plot_length_overlay
    return [plot_length_overlay(list(dirs.values()), out / "length_overlay.png")]


COMPARISON = ScenarioComparison(
    indices=(
        Index("initial_length_m", "initial length estimate", "mm", 1e3, ".1f", required=True),
        Index("length_estimate_final_m", "final length estimate", "mm", 1e3, ".2f", required=True),
        Index("max_angle_error_deg", "max |angle error|", "deg", 1.0, ".3f"),
        Index("max_internal_force_n", "max |internal force|", "N", 1.0, ".3f"),
    ),
    figures=_comparison_figures,
    per_robot=False,
    notes=("the true length is the summary's true_length_m; force sensing converges to the compressed "
           "grasp length d - 2 F_sq / k_g",),
)


class UncertainLengthScenario(Scenario):
    name = NAME
    parameter_file = "uncertain_length"
    options = {"initial-length": "task.initial_length_m", "sensing": "sensing.mode",
               "feedthrough": "cosimulation.feedthrough", "rate": "cosimulation.rate"}
    fmu_models = ("EH_Plant", "EH_Object", "EH_Ctrl")
    ssp_file = "uncertain_length.ssp"
    comparison = COMPARISON
    run_plots = RUN_PLOTS

    def build_parameters(self, values: dict[str, Any], source: str) -> UncertainLengthParameters:
        return build_uncertain_length_parameters(values, source)

    def choices(self, key: str) -> tuple[str, ...] | None:
        from controller.adaptive_length import AdaptiveLengthParameters
        from foundation.typed import choices_of
        fields = {"sensing.mode": (AdaptiveLengthParameters, "sensing_mode"),
                  "cosimulation.feedthrough": (UncertainLengthRun, "feedthrough"),
                  "cosimulation.rate": (UncertainLengthRun, "rate")}
        return choices_of(*fields[key]) if key in fields else None

    def stop_time_s(self, params: UncertainLengthParameters, stop_time_s: float | None = None) -> float:
        return float(stop_time_s if stop_time_s is not None else params.run.stop_time_s)

    def check_run(self, params: UncertainLengthParameters, stop_time_s: float | None = None) -> None:
        """The run must be a whole number of steps from t0 (ParameterError naming the keys)."""
        from .reference import step_count
        step_count(params, stop_time_s)

    def system(self, params: Mapping[str, Any], fmu_dir: Path, stop_time_s: float | None = None):
        from .system import uncertain_length_system
        return uncertain_length_system(params, fmu_dir, stop_time_s)

    def run_keys(self, params: Mapping[str, Any], kind: str) -> dict[str, Any]:
        from .metrics import scenario_keys
        return scenario_keys(params, kind)

    def summarize_chunks(self, params: Mapping[str, Any], chunks: Iterable[Mapping[str, np.ndarray]]) -> dict[str, Any]:
        from .metrics import scenario_summary_chunks
        return scenario_summary_chunks(params, chunks)

    def figures(self, summary: Mapping[str, Any]) -> dict[str, float | int]:
        """``{"length_estimate_final_m": ..., "max_angle_error_deg": ..., "length_estimate_at_s.10": ...}``."""
        flat = numeric_items({k: summary.get(k) for k in FIGURE_KEYS})
        flat.update(numeric_items(summary.get("length_estimate_at_s") or {}, "length_estimate_at_s."))
        return flat

    def figure_names(self, params: Mapping[str, Any], stop_time_s: float | None = None) -> list[str]:
        from .metrics import SUMMARY_TIMES_S
        return [*FIGURE_KEYS, *(f"length_estimate_at_s.{t:g}" for t in SUMMARY_TIMES_S)]

    def run_reference(self, params: Mapping[str, Any], out_dir: Path | None, stop_time_s: float | None = None,
                      progress: Callable[[int, int], None] | None = None, keep_series: bool = True):
        from .reference import run
        if params.run.feedthrough != "resolve":
            # its reference is the resolved system only; a delayed one would be a different model
            raise P.ParameterError(f"cosimulation.feedthrough = {params.run.feedthrough!r}: the "
                                   "uncertain-length reference computes the resolved system only (co-simulate "
                                   "the delayed one with coopfmu run uncertain-length --feedthrough delay)")
        return run(params, stop_time_s=stop_time_s, out_dir=out_dir, progress=progress, keep_series=keep_series)

    def load_plotting(self) -> None:
        from . import plots  # noqa: F401

    def plot_run(self, run_dir: Path, params: Mapping[str, Any],
                 columns: Mapping[str, np.ndarray] | None = None, *,
                 only: Iterable[str] | None = None) -> list[Path]:
        from .plots import plot_uncertain_length_run
        names = self.plot_selection(params, only)
        return plot_uncertain_length_run(run_dir, params, columns, None if only is None else names)


SCENARIO = UncertainLengthScenario()
