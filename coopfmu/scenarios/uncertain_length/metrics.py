"""The uncertain-length scenario's summary figures, computed from recorded columns.

The same function serves the in-process reference and the co-simulation, because both record the same
``component.variable`` names (:mod:`foundation.signals.uncertain_length`).
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any, Mapping

import numpy as np

from foundation.signals import column
from foundation.signals.uncertain_length import CTRL, OBJECT, ROBOTS

if TYPE_CHECKING:
    from .parameters import UncertainLengthParameters

#: the scenario's one spelling (CLI word, ``summary["scenario"]``)
NAME = "uncertain-length"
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
    t = np.asarray(columns["time"], float)
    d_hat = np.asarray(columns[column(CTRL, "eh_dhat")], float)
    h = params.run.sample_time_s
    at: dict[str, float | None] = {}
    for ts in SUMMARY_TIMES_S:
        k = int(round((ts - t[0]) / h))
        at[f"{ts:g}"] = float(d_hat[k]) if 0 <= k < t.size else None
    eps = np.concatenate([np.asarray(columns[column(CTRL, f"eh_eps{i}")], float) for i in ROBOTS])
    return {
        "length_estimate_final_m": float(d_hat[-1]),
        "length_estimate_at_s": at,
        "max_angle_error_deg": float(np.degrees(np.max(np.abs(eps)))),
        "max_internal_force_n": float(np.max(np.abs(columns[column(OBJECT, "eh_fint")]))),
        "final_grasp_distance_m": float(columns[column(OBJECT, "eh_dist")][-1]),
    }
