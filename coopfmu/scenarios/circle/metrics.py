"""Per-robot figures of a circle run (spec §6), computed from recorded columns.

The same function serves the monolithic reference and the co-simulation, because both record the
same ``component.variable`` names (``foundation.signals.circle``).
"""
from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from controller import performance as perf

from foundation.params import robot_names
from foundation.signals import circle as sig


def robot_errors(params: Mapping[str, Any], series: Mapping[str, np.ndarray], robot: str):
    """(position error (N, 3) [m] world frame, force error (N,) [N]) of ``robot`` at every sample."""
    index = params["robots"][robot]["index"]
    p, c = sig.plant_component(robot), sig.controller_component(robot)
    ee = np.column_stack([series[sig.column(p, v)] for v in sig.axes("ee")])
    xd = np.column_stack([series[sig.column(c, v)] for v in sig.axes("xd")])
    lam = series[sig.column(sig.CONTACT_COMPONENT, sig.contact_port(index, "lambda"))]
    lam_d = series[sig.column(c, "lambda_d")]
    return ee - xd, lam - lam_d


def circle_summary(params: Mapping[str, Any], series: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """``{"robots": {name: {...}}}`` with the §6 indices and the secondary metrics of each robot."""
    t = series["time"]
    t_i, t_f = params["task"]["start_time_s"], params["task"]["end_time_s"]
    robots: dict[str, Any] = {}
    for r in robot_names(params):
        index = params["robots"][r]["index"]
        e_pos, e_force = robot_errors(params, series, r)
        p, o, c = sig.plant_component(r), sig.observer_component(r), sig.controller_component(r)
        qdot = np.column_stack([series[sig.column(p, v)] for v in sig.joints("qdot_true")])
        qhatdot = np.column_stack([series[sig.column(o, v)] for v in sig.joints("qhatdot")])
        u = np.column_stack([series[sig.column(c, v)] for v in sig.joints("u")])
        usat = np.column_stack([series[sig.column(c, v)] for v in sig.joints("usat")])
        lam = series[sig.column(sig.CONTACT_COMPONENT, sig.contact_port(index, "lambda"))]
        slip = series[sig.column(sig.CONTACT_COMPONENT, sig.contact_port(index, "slip"))]
        window = (t >= t_i) & (t <= t_f)
        robots[r] = {
            "position_index_m": perf.l2_index(e_pos),
            "force_index_n": perf.l2_index(e_force),
            # the motion window [t_i, t_f] is empty for runs that stop before t_i
            "position_index_motion_m": perf.l2_index(e_pos[window]) if window.any() else None,
            "force_index_motion_n": perf.l2_index(e_force[window]) if window.any() else None,
            "max_position_error_m": float(np.max(np.linalg.norm(e_pos, axis=1))),
            "max_force_error_n": float(np.max(np.abs(e_force))),
            "min_normal_force_n": float(np.min(lam)),
            "slip_samples": int(np.count_nonzero(slip > 0.5)),
            "saturated_samples": int(np.count_nonzero(np.any(usat > 0.5, axis=1))),
            "rms_command_v": float(np.max(perf.rms_per_channel(u))),  # largest per-joint RMS
            "max_command_v": float(np.max(np.abs(u))),
            "observer_rms_velocity_error_rad_s": perf.l2_index(qdot - qhatdot),
            "observer_max_velocity_error_rad_s": float(np.max(np.abs(qdot - qhatdot))),
        }
    return {"robots": robots}
