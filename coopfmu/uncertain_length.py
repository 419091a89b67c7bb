"""In-process (monolithic) reference of the Erhart–Hirche scenario, compliant model (b) (spec §7.5).

Three blocks exchange signals once per communication step ``h`` (9 ms), in the order of
spec §8.4, exactly as the FMU co-simulation (EH_Object, EH_Ctrl, EH_Plant; coopfmu.uncertain_length_cosim)
does under the master's jacobi algorithm (identical results to round-off):

1. **object** (:class:`plant.planar_object.PlanarGraspedObject`): gets the end-effector positions
   and velocities at ``t_k`` and outputs the forces on the end effectors and ``phi_o``;
2. **controller + adaptation** (:class:`controller.adaptive_length.AdaptiveLengthController`):
   gets those and outputs the reference velocities ``v_i^r`` to hold over the step;
3. **plant** (:class:`plant.velocity_effector.VelocityEffectors`): gets ``v_i^r``;
4. **plant -> object**: the end-effector velocities, which without a lag are the references
   just set (the plant's velocity output has direct feedthrough from its reference input).

Then all three step from ``t_k`` to ``t_{k+1}``; grid times are ``t0 + n h`` from an integer
counter. Each signal is exchanged once per step. The forces read in 1 use the end-effector
velocity of the previous exchange, the one held over ``[t_{k-1}, t_k]`` (the left limit at
``t_k``); the object's step uses the velocity exchanged in 4, the one held over
``[t_k, t_{k+1}]``, so its linear extrapolation ``x_i(t_k) + v_i (t - t_k)`` of the end
effectors is exact (spec §7.5 b). Extrapolating with the previous step's velocity instead (the
object reading only plant outputs from before the plant got its input) lags the object's view
of the end effectors by one step; with force sensing that tilts the measured force direction
in proportion to the angular acceleration and biases d_hat by about -2.7 mm (0.4752 m instead
of 0.4779 m at 120 s).

Usage::

    python -m coopfmu.uncertain_length --set sensing.mode=force --set task.initial_length_m=0.2
"""
from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import dataclass
from typing import Any, Iterable, Mapping

import numpy as np

from controller.adaptive_length import (AdaptiveLengthController, AdaptiveLengthParameters,
                                        active_squeeze_force_N)
from foundation import params as params_mod
from plant import planar_object
from plant.planar_object import PlanarGraspedObject, PlanarObjectParameters
from plant.velocity_effector import VelocityEffectors

SCENARIO = "uncertain_length"
#: Times (s) at which the summary reports d_hat (nearest grid sample).
SUMMARY_TIMES_S = (10.0, 20.0, 40.0, 60.0)


def object_parameters(params: Mapping[str, Any]) -> PlanarObjectParameters:
    """Object parameters from the scenario parameters (inertia by ``object.inertia_rule``)."""
    return PlanarObjectParameters.from_scenario(params)


def squeeze_force_N(params: Mapping[str, Any]) -> float:
    """The active squeeze ``F_sq`` (N) of the selected sensing mode (``f^d = -F_sq``)."""
    return active_squeeze_force_N(params)


def controller_parameters(params: Mapping[str, Any]) -> AdaptiveLengthParameters:
    """Controller + adaptation parameters from the scenario parameters."""
    return AdaptiveLengthParameters.from_scenario(params)


def initial_grasp_points_m(params: Mapping[str, Any]) -> tuple[tuple[float, float], tuple[float, float]]:
    """``p_1(0), p_2(0) = x_o(0) -/+ d/2 c(phi_o(0))`` in W (m)."""
    return planar_object.initial_grasp_points_m(params)


def initial_effector_positions_m(params: Mapping[str, Any]) -> tuple[tuple[float, float], tuple[float, float]]:
    """Initial end-effector points (m, W): the grasp points moved inwards by ``F_sq / k_g`` each.

    Then the springs carry exactly the desired internal force at t = 0 with the object at rest
    (static equilibrium), so the run starts grasped and force sensing has a direction at once.
    These are the EH_Plant "initial grasp points" parameters.
    """
    return planar_object.initial_effector_positions_m(params, squeeze_force_N(params))


def check_parameters(params: Mapping[str, Any]) -> None:
    """Reject, before time zero, parameters that would make the run meaningless, naming the key.

    ``foundation.params.load`` already checks ranges (e.g. ``task.initial_length_m > 0``); this adds the
    cross-field rules of the models: force sensing needs a squeeze (the force direction is undefined
    at zero force), and the object and controller parameters must build.

    Raises:
        foundation.params.ParameterError: naming the dotted key.
    """
    sensing = params["sensing"]
    if sensing["mode"] == "force" and not float(sensing["force"]["squeeze_force_N"]) > 0.0:
        raise params_mod.ParameterError(
            f"sensing.force.squeeze_force_N = {sensing['force']['squeeze_force_N']!r} N: force sensing needs a "
            "squeeze > 0 N (at zero internal force the force direction, hence the angular error, is undefined)")
    if not float(params["task"]["initial_length_m"]) > 0.0:
        raise params_mod.ParameterError(
            f"task.initial_length_m = {params['task']['initial_length_m']!r} m: the initial length estimate "
            "must be > 0 m (delta_hat = 1/d_hat)")
    for build, what in ((object_parameters, "object"), (controller_parameters, "controller/task/sensing")):
        try:
            build(params)
        except ValueError as exc:
            raise params_mod.ParameterError(f"{what} parameters: {exc}") from None


def step_count(params: Mapping[str, Any]) -> int:
    """Number of communication steps; the run length must be a whole multiple of the sample time."""
    sim = params["simulation"]
    span = (sim["stop_time_s"] - sim["start_time_s"]) / sim["sample_time_s"]
    n_steps = int(round(span))
    if n_steps < 1 or abs(span - n_steps) > 1e-6:
        raise ValueError(
            f"simulation.stop_time_s - start_time_s = {sim['stop_time_s'] - sim['start_time_s']!r} s is not a "
            f"positive whole multiple of sample_time_s = {sim['sample_time_s']!r} s (spec §0.3)")
    return n_steps


@dataclass(frozen=True)
class UncertainLengthResult:
    """Time series on the communication grid (index n <-> t0 + n h) and the summary."""

    time_s: np.ndarray
    series: dict[str, np.ndarray]
    summary: dict[str, Any]


SERIES_NAMES = (
    "length_estimate_m", "delta_hat_per_m", "eps1_rad", "eps2_rad", "phi_hat1_rad", "phi_hat2_rad",
    "object_angle_rad", "psi_m_s", "interaction_force_closed_form_N", "internal_force_N",
    "grasp_distance_m", "f1x_N", "f1y_N", "f2x_N", "f2y_N", "vr1x_m_s", "vr1y_m_s", "vr2x_m_s", "vr2y_m_s",
    "x1_m", "y1_m", "x2_m", "y2_m", "rotation_rate_rad_s",
)


def run(params: Mapping[str, Any] | None = None,
        overrides: Mapping[str, Any] | Iterable[str] | None = None) -> UncertainLengthResult:
    """Simulate model (b) in-process.

    Args:
        params: already loaded scenario parameters (``foundation.params.load``); loaded when None.
        overrides: applied when ``params`` is None, e.g. ``{"sensing.mode": "force"}``.

    Returns:
        Series sampled at every grid point ``t0 + n h`` (n = 0..N), outputs of the blocks at that
        instant, and a summary dict (see :func:`summarize`).
    """
    if params is None:
        params = params_mod.load(SCENARIO, overrides)
    elif overrides:
        raise ValueError("give either loaded params or overrides, not both")
    check_parameters(params)
    wall_start = time.perf_counter()
    sim = params["simulation"]
    t0_s, h_s = float(sim["start_time_s"]), float(sim["sample_time_s"])
    n_steps = step_count(params)

    ctrl_par = controller_parameters(params)
    obj_par = object_parameters(params)
    grasp1, grasp2 = initial_effector_positions_m(params)
    effectors = VelocityEffectors([grasp1, grasp2], params["effectors"]["velocity_lag_s"])
    obj = PlanarGraspedObject(obj_par, params["object"]["centre_initial_m"], params["object"]["angle_initial_rad"])
    ctrl = AdaptiveLengthController(ctrl_par)
    # initialization exchange: the end effectors start at rest
    obj.set_effectors(effectors.position_m(0), effectors.velocity_m_s(0),
                      effectors.position_m(1), effectors.velocity_m_s(1))

    rec: dict[str, list[float]] = {name: [] for name in SERIES_NAMES}
    for n in range(n_steps + 1):
        t_s = t0_s + n * h_s
        # 1. object: positions at t_k; velocities still those of the previous exchange (left limit)
        x1, x2 = effectors.position_m(0), effectors.position_m(1)
        obj.set_effector_positions(x1, x2)
        o = obj.outputs()
        # 2. controller + adaptation
        ctrl.set_inputs(o.force1_N, o.force2_N, o.angle_rad)
        c = ctrl.outputs(t_s)
        # 3. plant
        effectors.set_reference_velocity(0, c.reference_velocity1_m_s)
        effectors.set_reference_velocity(1, c.reference_velocity2_m_s)
        # 4. plant -> object: the velocities held over the coming step
        obj.set_effector_velocities(effectors.velocity_m_s(0), effectors.velocity_m_s(1))

        for name, value in (
                ("length_estimate_m", c.length_estimate_m), ("delta_hat_per_m", c.delta_hat_per_m),
                ("eps1_rad", c.angle_errors_rad[0]), ("eps2_rad", c.angle_errors_rad[1]),
                ("phi_hat1_rad", c.angle_estimates_rad[0]), ("phi_hat2_rad", c.angle_estimates_rad[1]),
                ("object_angle_rad", o.angle_rad), ("psi_m_s", c.psi_m_s),
                ("interaction_force_closed_form_N", c.interaction_force_N), ("internal_force_N", o.internal_force_N),
                ("grasp_distance_m", o.grasp_distance_m), ("f1x_N", o.force1_N[0]), ("f1y_N", o.force1_N[1]),
                ("f2x_N", o.force2_N[0]), ("f2y_N", o.force2_N[1]),
                ("vr1x_m_s", c.reference_velocity1_m_s[0]), ("vr1y_m_s", c.reference_velocity1_m_s[1]),
                ("vr2x_m_s", c.reference_velocity2_m_s[0]), ("vr2y_m_s", c.reference_velocity2_m_s[1]),
                ("x1_m", x1[0]), ("y1_m", x1[1]), ("x2_m", x2[0]), ("y2_m", x2[1]),
                ("rotation_rate_rad_s", c.rotation_rate_rad_s)):
            rec[name].append(value)
        if n == n_steps:
            break
        obj.step(t_s, h_s)
        ctrl.step(t_s, h_s)
        effectors.step(h_s)

    time_s = t0_s + h_s * np.arange(n_steps + 1)
    series = {name: np.asarray(values) for name, values in rec.items()}
    summary = summarize(params, time_s, series, time.perf_counter() - wall_start)
    return UncertainLengthResult(time_s, series, summary)


def summarize(params: Mapping[str, Any], time_s: np.ndarray, series: Mapping[str, np.ndarray],
              wall_time_s: float) -> dict[str, Any]:
    """Summary dict; ``length_estimate_at_s`` uses the grid sample nearest each time (None if past the end)."""
    h_s = params["simulation"]["sample_time_s"]
    at: dict[str, float | None] = {}
    for t in SUMMARY_TIMES_S:
        index = int(round((t - time_s[0]) / h_s))
        at[f"{t:g}"] = float(series["length_estimate_m"][index]) if 0 <= index < time_s.size else None
    eps = np.concatenate([series["eps1_rad"], series["eps2_rad"]])
    return {
        "scenario": "uncertain-length",
        "true_length_m": float(params["object"]["true_length_m"]),
        "initial_length_m": float(params["task"]["initial_length_m"]),
        "length_estimate_final_m": float(series["length_estimate_m"][-1]),
        "length_estimate_at_s": at,
        "max_angle_error_deg": float(np.degrees(np.max(np.abs(eps)))),
        "max_internal_force_n": float(np.max(np.abs(series["internal_force_N"]))),
        "wall_time_s": float(wall_time_s),
        "sensing": params["sensing"]["mode"],
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="parameter override, e.g. sensing.mode=force (repeatable)")
    args = parser.parse_args(argv)
    result = run(overrides=args.set)
    print(json.dumps(result.summary, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
