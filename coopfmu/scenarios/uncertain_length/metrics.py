"""The uncertain-length scenario's summary figures, computed from recorded columns.

The same function serves the in-process reference and the co-simulation, because both record the same
``component.variable`` names (:mod:`foundation.signals.uncertain_length`).
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any, Iterable, Mapping

import numpy as np

from foundation.signals import column
from foundation.signals.uncertain_length import CTRL, OBJECT, ROBOTS

from ...results import column_chunks

if TYPE_CHECKING:
    from .parameters import UncertainLengthParameters

#: the scenario's one spelling (CLI word, ``summary["scenario"]``)
NAME = "uncertain-length"
#: the PNG files of one run (:func:`.plots.plot_uncertain_length_run`), in the order they are written
RUN_PLOTS = ("length_estimate.png", "angle_errors.png", "internal_force.png")
#: Times (s) at which the summary reports d_hat (nearest grid sample).
SUMMARY_TIMES_S = (10.0, 20.0, 40.0, 60.0)
#: the scalar figures of :func:`scenario_summary` (``length_estimate_at_s`` is reported per time)
FIGURE_KEYS = ("length_estimate_final_m", "max_angle_error_deg", "max_internal_force_n", "final_grasp_distance_m")


def compressed_grasp_length_m(params: "UncertainLengthParameters") -> float:
    """``d - 2 F_sq / k_g``: the end-effector distance at which both grasp springs carry the squeeze."""
    return params.object.length_m - 2.0 * params.squeeze_force_N / params.object.grasp_stiffness_N_per_m


def scenario_keys(params: "UncertainLengthParameters", kind: str) -> dict[str, Any]:
    """What every summary of a run carries, also of a failed one: the scenario, the kind of run and its
    inputs."""
    return {"scenario": NAME, "kind": kind, "sensing": params.controller.sensing_mode,
            "true_length_m": params.object.length_m, "initial_length_m": params.controller.initial_length_m,
            "squeeze_force_n": params.squeeze_force_N, "compressed_grasp_length_m": compressed_grasp_length_m(params)}


def scenario_summary(params: "UncertainLengthParameters", columns: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """The scenario's figures from the recorded columns.

    Keys: ``length_estimate_final_m``, ``length_estimate_at_s`` ({"10", "20", "40", "60"}: d_hat at the grid
    sample nearest each time, None past the end), ``max_angle_error_deg`` (max |eps_i| over both robots),
    ``max_internal_force_n`` (max |internal force| of the object), ``final_grasp_distance_m``.
    """
    return scenario_summary_chunks(params, column_chunks(columns))


def scenario_summary_chunks(params: "UncertainLengthParameters",
                            chunks: Iterable[Mapping[str, np.ndarray]]) -> dict[str, Any]:
    """:func:`scenario_summary` of the columns given in consecutive chunks of rows (one chunk held at a time)."""
    h = params.run.sample_time_s
    d_hat_name, dist_name = column(CTRL, "eh_dhat"), column(OBJECT, "eh_dist")
    at: dict[str, float | None] = {f"{ts:g}": None for ts in SUMMARY_TIMES_S}
    t0, offset, max_eps, max_fint, last = None, 0, -np.inf, -np.inf, None
    for chunk in chunks:
        n = len(chunk["time"])
        if n == 0:
            continue
        t0 = float(chunk["time"][0]) if t0 is None else t0
        d_hat = np.asarray(chunk[d_hat_name], float)
        for ts in SUMMARY_TIMES_S:
            k = int(round((ts - t0) / h)) - offset
            if 0 <= k < n:
                at[f"{ts:g}"] = float(d_hat[k])
        eps = np.concatenate([np.asarray(chunk[column(CTRL, f"eh_eps{i}")], float) for i in ROBOTS])
        max_eps = max(max_eps, float(np.max(np.abs(eps))))
        max_fint = max(max_fint, float(np.max(np.abs(chunk[column(OBJECT, "eh_fint")]))))
        last, offset = (float(d_hat[-1]), float(chunk[dist_name][-1])), offset + n
    if last is None:
        raise ValueError("no recorded rows to summarize")
    return {
        "length_estimate_final_m": last[0],
        "length_estimate_at_s": at,
        "max_angle_error_deg": float(np.degrees(max_eps)),
        "max_internal_force_n": max_fint,
        "final_grasp_distance_m": last[1],
    }
