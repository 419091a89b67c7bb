"""The circle task (seed 001, spec §1-§6, §8.1-§8.3): two CRS arms carry a box around a circle in the y-z plane
while squeezing it; baseline or proposed (tanh) hybrid force/position controller.

Modules: :mod:`.system` (the SSP system of seven FMU instances), :mod:`.reference` (the monolithic
reference, the ground truth), :mod:`.metrics` (the §6 indices from recorded columns), :mod:`.plots`.

Coupling (measured, spec §8.5; see ``benchmarks/bench_cosim.py``): the plants and the object/contact FMU
exchange every ``cosimulation.plant_contact_step_s`` = 1 ms while controllers and observers run at 9 ms.
The contact FMU moves the tool tips linearly from their state at the start of its step, so it must
receive start-of-step values: the scenario runs the master's ``jacobi`` algorithm (``cosimulation.algorithm``,
the SSP's ``cf:Algorithm``), in which every component steps from the consistent values at t_k (the master
still resolves direct feedthrough at each communication point, so the controller's command reaches the
plant without delay). With Gauss-Seidel the contact would receive the plants' end-of-step state and
extrapolate it one step ahead.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

import numpy as np

from foundation import params as P

from ...compare import COMPARISON_PNG, Index, ScenarioComparison
from ..base import Scenario, numeric_items
from .metrics import NAME, RUN_PLOT_COSTS, RUN_PLOTS, scenario_keys
from .parameters import CircleParameters, CircleRun, build_circle_parameters


def _comparison_figures(summaries, dirs, out: Path) -> list[Path]:
    from .plots import plot_comparison
    return [plot_comparison(summaries, out / COMPARISON_PNG)]


COMPARISON = ScenarioComparison(
    indices=(
        Index("position_index_m", "position index", "mm", 1e3, ".4f", required=True, relative=True),
        Index("force_index_n", "force index", "N", 1.0, ".4f", required=True, relative=True),
        Index("position_index_motion_m", "position index, motion", "mm", 1e3, ".4f", relative=True),
        Index("force_index_motion_n", "force index, motion", "N", 1.0, ".4f", relative=True),
        Index("max_position_error_m", "max |position error|", "mm", 1e3, ".3f"),
        Index("max_force_error_n", "max |force error|", "N", 1.0, ".3f"),
        Index("slip_samples", "slip samples", "-", 1.0, ".0f"),
    ),
    figures=_comparison_figures,
    notes=("indices are RMS values over the whole run; 'motion' = over the circle motion [t_i, t_f]",),
)


class CircleScenario(Scenario):
    name = NAME
    parameter_file = "circle"
    options = {"controller": "controller.variant", "gains": "controller.gains",
               "feedthrough": "cosimulation.feedthrough", "mechanics": "cosimulation.mechanics",
               "rate": "cosimulation.rate"}
    fmu_models = ("CoopfmuPlant", "CoopfmuObjectContact", "CoopfmuVelocityObserver", "CoopfmuHybridController")
    ssp_file = "circle.ssp"
    comparison = COMPARISON
    run_plots, plot_costs = RUN_PLOTS, RUN_PLOT_COSTS

    def build_parameters(self, values: dict[str, Any], source: str) -> CircleParameters:
        return build_circle_parameters(values, source)

    def choices(self, key: str) -> tuple[str, ...] | None:
        from controller.hybrid import HybridLaw
        from foundation.typed import choices_of
        section, _, field = key.partition(".")
        return choices_of({"controller": HybridLaw, "cosimulation": CircleRun}.get(section), field)

    def stop_time_s(self, params: CircleParameters, stop_time_s: float | None = None) -> float:
        return float(stop_time_s if stop_time_s is not None else params.run.stop_time_s)

    def check_run(self, params: CircleParameters, stop_time_s: float | None = None) -> None:
        """The whole circle must be reachable (inverse kinematics at every sample: at the samples where the path
        moves, :meth:`~controller.trajectory.CircleTask.sample_times`) before time zero; first, the run must be one
        the master takes (its step limit)."""
        from master.system import check_step_count
        h = params.run.sample_time_s
        stop = self.stop_time_s(params, stop_time_s)
        check_step_count(0.0, stop, params.run.plant_contact_step_s, self.name,
                         "cosimulation.plant_contact_step_s (--set)")
        task = params.circle_task()
        task.check_reachable(task.sample_times(h, round(stop / h)))
        if params.run.mechanics == "container":
            from ...container import fmucontainer_missing_reason
            reason = fmucontainer_missing_reason()
            if reason is not None:
                raise P.ParameterError(f"cosimulation.mechanics = 'container' needs fmucontainer: {reason}")

    def system(self, params: Mapping[str, Any], fmu_dir: Path, stop_time_s: float | None = None):
        # the SSP carries the file's stop time; the run's own stop time is given to the master
        from .system import circle_system
        return circle_system(params, fmu_dir)

    def run_keys(self, params: Mapping[str, Any], kind: str) -> dict[str, Any]:
        return scenario_keys(params, kind)

    def summarize_chunks(self, params: Mapping[str, Any], chunks: Iterable[Mapping[str, np.ndarray]]) -> dict[str, Any]:
        from .mechanics import member_columns
        from .metrics import circle_summary_chunks
        return circle_summary_chunks(params, map(member_columns, chunks))

    def figures(self, summary: Mapping[str, Any]) -> dict[str, float | int]:
        """``{"A465.position_index_m": ..., "A465.slip_samples": ..., "A255.force_index_n": ...}``."""
        flat: dict[str, float | int] = {}
        for robot, values in summary.get("robots", {}).items():
            flat.update(numeric_items(values, f"{robot}."))
        return flat

    def figure_names(self, params: CircleParameters, stop_time_s: float | None = None) -> list[str]:
        from .metrics import ROBOT_FIGURES
        return [f"{robot}.{name}" for robot in params.robot_names for name in ROBOT_FIGURES]

    def run_reference(self, params: Mapping[str, Any], out_dir: Path | None, stop_time_s: float | None = None,
                      progress: Callable[[int, int], None] | None = None, keep_series: bool = True):
        from .reference import run_reference
        return run_reference(params, out_dir, stop_time_s, progress, keep_series)

    def load_plotting(self) -> None:
        from . import plots  # noqa: F401

    def plot_run(self, run_dir: Path, params: Mapping[str, Any],
                 columns: Mapping[str, np.ndarray] | None = None, *,
                 only: Iterable[str] | None = None) -> list[Path]:
        from .plots import plot_circle_run
        names = self.plot_selection(params, only)
        return plot_circle_run(run_dir, params, columns, None if only is None else names)

    def describe(self, summary: Mapping[str, Any]) -> list[str]:
        return [f"  {name}: position index {r['position_index_m'] * 1e3:.3f} mm, force index "
                f"{r['force_index_n']:.4f} N, max |force error| {r['max_force_error_n']:.3f} N, "
                f"slip samples {r['slip_samples']}, saturated samples {r['saturated_samples']}"
                for name, r in summary.get("robots", {}).items()]


SCENARIO = CircleScenario()
