"""Per-robot figures of a circle run (spec §6), computed from recorded columns.

The same function serves the monolithic reference and the co-simulation, because both record the
same ``component.variable`` names (``foundation.signals.circle``).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable, Mapping

import numpy as np

from controller import performance as perf
from foundation.signals import circle as sig

if TYPE_CHECKING:
    from .parameters import CircleParameters

#: the scenario's one spelling (CLI word, ``summary["scenario"]``)
NAME = "circle"


def scenario_keys(params: Mapping[str, Any], kind: str) -> dict[str, Any]:
    """What every summary of a run carries, also a failed one's: the scenario, the kind of run and its
    variant (controller, gains, feedthrough, rate; a co-simulation also its plant-contact step and mechanics).
    The rate changes the reference only with delayed feedthrough (:func:`.reference.read_delay_s`)."""
    keys = {"scenario": NAME, "kind": kind, "controller": params["controller"]["variant"],
            "gains": params["controller"]["gains"], "feedthrough": params["cosimulation"]["feedthrough"],
            "rate": params["cosimulation"]["rate"]}
    if kind == "co-simulation":
        keys["plant_contact_step_s"] = float(params["cosimulation"]["plant_contact_step_s"])
        keys["mechanics"] = params["cosimulation"]["mechanics"]
    return keys


def robot_errors(params: "CircleParameters", series: Mapping[str, np.ndarray], robot: str):
    """(position error (N, 3) [m] world frame, force error (N,) [N]) of ``robot`` at every sample."""
    index = params.robot(robot).index
    p, c = sig.plant_component(robot), sig.controller_component(robot)
    ee = np.column_stack([series[sig.column(p, v)] for v in sig.axes("ee")])
    xd = np.column_stack([series[sig.column(c, v)] for v in sig.axes("xd")])
    lam = series[sig.column(sig.CONTACT_COMPONENT, sig.contact_port(index, "lambda"))]
    lam_d = series[sig.column(c, "lambda_d")]
    return ee - xd, lam - lam_d


@dataclass(frozen=True)
class RobotSeries:
    """What one robot's figures are computed from, one row per recorded sample (SI units, world frame)."""

    e_pos: np.ndarray    # (N, 3) tool-tip position error x - x_d [m]
    e_force: np.ndarray  # (N,) normal-force error lambda - lambda_d [N]
    window: np.ndarray   # (N,) bool: inside the motion window [t_i, t_f]
    qdot: np.ndarray     # (N, 3) true joint velocity [rad/s]
    qhatdot: np.ndarray  # (N, 3) observed joint velocity [rad/s]
    u: np.ndarray        # (N, 3) motor command [V]
    usat: np.ndarray     # (N, 3) command saturated (> 0.5) per joint
    lam: np.ndarray      # (N,) normal force [N]
    slip: np.ndarray     # (N,) contact sliding (> 0.5)


def _in_window(index: Callable[[np.ndarray], float], values: np.ndarray, window: np.ndarray) -> float | None:
    # the motion window is empty for runs that stop before t_i
    return index(values[window]) if window.any() else None


#: the per-robot figures of :func:`circle_summary`, by name (campaign columns ``<robot>.<name>``)
ROBOT_FIGURES: dict[str, Callable[[RobotSeries], float | int | None]] = {
    "position_index_m": lambda s: perf.l2_index(s.e_pos),
    "force_index_n": lambda s: perf.l2_index(s.e_force),
    "position_index_motion_m": lambda s: _in_window(perf.l2_index, s.e_pos, s.window),
    "force_index_motion_n": lambda s: _in_window(perf.l2_index, s.e_force, s.window),
    "max_position_error_m": lambda s: float(np.max(np.linalg.norm(s.e_pos, axis=1))),
    "max_force_error_n": lambda s: float(np.max(np.abs(s.e_force))),
    "min_normal_force_n": lambda s: float(np.min(s.lam)),
    "slip_samples": lambda s: int(np.count_nonzero(s.slip > 0.5)),
    "saturated_samples": lambda s: int(np.count_nonzero(np.any(s.usat > 0.5, axis=1))),
    "rms_command_v": lambda s: float(np.max(perf.rms_per_channel(s.u))),  # largest per-joint RMS
    "max_command_v": lambda s: float(np.max(np.abs(s.u))),
    "observer_rms_velocity_error_rad_s": lambda s: perf.l2_index(s.qdot - s.qhatdot),
    "observer_max_velocity_error_rad_s": lambda s: float(np.max(np.abs(s.qdot - s.qhatdot))),
}


def robot_series(params: "CircleParameters", series: Mapping[str, np.ndarray], robot: str) -> RobotSeries:
    """The recorded columns of ``robot`` that its figures use."""
    t = series["time"]
    index = params.robot(robot).index
    e_pos, e_force = robot_errors(params, series, robot)
    p, o, c = sig.plant_component(robot), sig.observer_component(robot), sig.controller_component(robot)

    def joints(component: str, name: str) -> np.ndarray:
        return np.column_stack([series[sig.column(component, v)] for v in sig.joints(name)])

    return RobotSeries(
        e_pos=e_pos, e_force=e_force,
        window=(t >= params.task.start_time_s) & (t <= params.task.end_time_s),
        qdot=joints(p, "qdot_true"), qhatdot=joints(o, "qhatdot"), u=joints(c, "u"), usat=joints(c, "usat"),
        lam=series[sig.column(sig.CONTACT_COMPONENT, sig.contact_port(index, "lambda"))],
        slip=series[sig.column(sig.CONTACT_COMPONENT, sig.contact_port(index, "slip"))])


def at_samples(params: "CircleParameters", series: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The rows of ``series`` at the controllers' sample instants ``k * sample_time_s`` (all of them for a run
    recorded every sample; every ninth for the single-rate system, recorded every 1 ms base step)."""
    t = series["time"]
    h = params.run.sample_time_s
    on_grid = np.abs(t / h - np.round(t / h)) <= 1e-9 * np.maximum(1.0, np.abs(t / h))
    return dict(series) if on_grid.all() else {name: values[on_grid] for name, values in series.items()}


def circle_summary(params: "CircleParameters", series: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """``{"robots": {name: {...}}}`` with the §6 indices and the secondary metrics of each robot, over the
    controllers' sample instants (spec §6 counts samples)."""
    series = at_samples(params, series)
    robots: dict[str, Any] = {}
    for r in params.robot_names:
        s = robot_series(params, series, r)
        robots[r] = {name: figure(s) for name, figure in ROBOT_FIGURES.items()}
    return {"robots": robots}
