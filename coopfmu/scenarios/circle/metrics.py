"""Per-robot figures of a circle run (spec §6), computed from recorded columns.

The same function serves the monolithic reference and the co-simulation, because both record the
same ``component.variable`` names (``foundation.signals.circle``).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Iterable, Mapping

import numpy as np

from controller import performance as perf
from foundation.signals import circle as sig

from ...results import column_chunks

if TYPE_CHECKING:
    from .parameters import CircleParameters

#: the scenario's one spelling (CLI word, ``summary["scenario"]``)
NAME = "circle"
#: the PNG files of one run (:func:`.plots.plot_circle_run`), in the order they are written
RUN_PLOTS = ("paths_yz.png", "normal_force.png", "position_error.png", "joint_velocity.png")
#: their drawing time relative to each other (seconds measured for a 13 s run, one core): how plot workers
#: share them (:mod:`coopfmu.plot_workers`)
RUN_PLOT_COSTS = {"paths_yz.png": 0.16, "normal_force.png": 0.20, "position_error.png": 0.14,
                  "joint_velocity.png": 0.32}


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


#: the per-robot figures of :func:`circle_summary`, by name (campaign columns ``<robot>.<name>``)
ROBOT_FIGURES = ("position_index_m", "force_index_n", "position_index_motion_m", "force_index_motion_n",
                 "max_position_error_m", "max_force_error_n", "min_normal_force_n", "slip_samples",
                 "saturated_samples", "rms_command_v", "max_command_v", "observer_rms_velocity_error_rad_s",
                 "observer_max_velocity_error_rad_s")


class RobotFigures:
    """One robot's :data:`ROBOT_FIGURES` accumulated over chunks of samples (:meth:`add` a chunk's
    :class:`RobotSeries`): the L2 indices (spec §6) as sums of squares, the extremes and the counts, so a run
    of any length is summarized one chunk at a time. The motion-window indices are None for a run that
    stops before t_i."""

    def __init__(self) -> None:
        self.position, self.force = perf.RunningL2(), perf.RunningL2()
        self.position_motion, self.force_motion = perf.RunningL2(), perf.RunningL2()
        self.observer, self.command = perf.RunningL2(), perf.RunningChannelRMS()
        self.largest = {"max_position_error_m": -np.inf, "max_force_error_n": -np.inf, "max_command_v": -np.inf,
                        "observer_max_velocity_error_rad_s": -np.inf, "min_normal_force_n": -np.inf}
        self.counts = {"slip_samples": 0, "saturated_samples": 0}

    def add(self, s: RobotSeries) -> None:
        if s.lam.shape[0] == 0:
            return
        velocity_error = s.qdot - s.qhatdot
        self.position.add(s.e_pos)
        self.force.add(s.e_force)
        self.position_motion.add(s.e_pos[s.window])
        self.force_motion.add(s.e_force[s.window])
        self.observer.add(velocity_error)
        self.command.add(s.u)
        for name, values in (("max_position_error_m", np.linalg.norm(s.e_pos, axis=1)),
                             ("max_force_error_n", np.abs(s.e_force)), ("max_command_v", np.abs(s.u)),
                             ("observer_max_velocity_error_rad_s", np.abs(velocity_error)),
                             ("min_normal_force_n", -s.lam)):  # the smallest force: the largest of -lambda
            self.largest[name] = max(self.largest[name], float(np.max(values)))
        self.counts["slip_samples"] += int(np.count_nonzero(s.slip > 0.5))
        self.counts["saturated_samples"] += int(np.count_nonzero(np.any(s.usat > 0.5, axis=1)))

    def figures(self) -> dict[str, float | int | None]:
        """``{name: value}`` in the order of :data:`ROBOT_FIGURES`."""
        command = self.command.value()
        values = {"position_index_m": self.position.value(), "force_index_n": self.force.value(),
                  "position_index_motion_m": self.position_motion.value(),
                  "force_index_motion_n": self.force_motion.value(),
                  **{k: float(v) for k, v in self.largest.items()},
                  "min_normal_force_n": -self.largest["min_normal_force_n"], **self.counts,
                  "rms_command_v": None if command is None else float(np.max(command)),  # largest per-joint RMS
                  "observer_rms_velocity_error_rad_s": self.observer.value()}
        return {name: values[name] for name in ROBOT_FIGURES}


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
    return circle_summary_chunks(params, column_chunks(series))


def circle_summary_chunks(params: "CircleParameters", chunks: Iterable[Mapping[str, np.ndarray]]) -> dict[str, Any]:
    """:func:`circle_summary` of the columns given in consecutive chunks of rows (e.g.
    :func:`coopfmu.results.read_csv_chunks` of a run's ``results.csv``): what it holds is one chunk."""
    figures = {r: RobotFigures() for r in params.robot_names}
    for chunk in chunks:
        chunk = at_samples(params, chunk)
        for r, accumulated in figures.items():
            accumulated.add(robot_series(params, chunk, r))
    return {"robots": {r: accumulated.figures() for r, accumulated in figures.items()}}
