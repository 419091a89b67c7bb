"""Monolithic reference of the circle task (spec §8.3, Architecture A): one process, the ground truth.

Both arms with their motors and the object with its contacts are integrated together as one ODE with a
fixed RK4 step (``simulation.internal_step_s``); each robot's observer and controller are sampled every
``cell.sample_time_s`` (9 ms) with zero-order hold on the commands (per-sample algorithm of §5.8). The
blocks are the same pure models the FMUs wrap (plant.arm, plant.contact, observer.velocity,
controller.hybrid); only their coupling differs: here the plant-object exchange is exact at every RK4
stage, which is what the co-simulation is checked against.

Feedthrough (``cosimulation.feedthrough``): with ``"resolve"`` each sampled block's outputs at t_k use its
inputs at t_k, as our master computes them. With ``"delay"`` the reference is the system as a master that
reads outputs only after ``doStep`` computes it (libcosim): each sampled block's direct-feedthrough outputs
at t_k use the inputs it held during the step before, y_{k-1} (y_0 at k = 0, where initialization resolves
them); its state update over [t_k, t_k+1] still uses the inputs at t_k. The command therefore acts one sample
late and the observer velocities reach it two samples late (docs/libcosim.md derives this from the
adapters). The plant-object coupling stays exact in both.

Signals are logged at every sample under the names the co-simulation records (:mod:`foundation.signals.circle`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from controller.hybrid import HybridController
from controller.trajectory import CircleTask
from observer.velocity import VelocityObserver
from plant.arm import STATE_SIZE as ARM_STATE, ArmDynamics
from plant.contact import ContactModel, ContactParams, STATE_SIZE as OBJECT_STATE
from plant.integrate import rk4_step_floats, substep_count
from plant.grasp import initial_joint_angles
from plant.sensors import Encoder, force_sensors
from foundation.params import robot_names
from foundation.signals import circle as sig

from ...results import CsvRecorder, recorded_run, write_json_atomic
from .metrics import circle_summary, scenario_keys


class SimulationError(RuntimeError):
    """The simulation diverged or produced a non-finite value; names the time and the signal."""


@dataclass
class ReferenceResult:
    summary: dict[str, Any]
    columns: list[str]
    data: np.ndarray                      # (samples, 1 + len(columns)), first column time [s]
    series: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.series = {"time": self.data[:, 0]}
        self.series.update({c: self.data[:, k + 1] for k, c in enumerate(self.columns)})


def _columns(robots: list[str]) -> list[str]:
    cols: list[str] = []
    for r in robots:
        p, o, c = sig.plant_component(r), sig.observer_component(r), sig.controller_component(r)
        cols += [sig.column(p, v) for v in sig.joints("q") + sig.joints("qdot_true") + sig.axes("ee")
                 + [f"ee_v{a}" for a in sig.AXES] + sig.joints("current") + sig.joints("tau")]
        cols += [sig.column(o, v) for v in sig.joints("qhat") + sig.joints("qhatdot") + sig.joints("qodot")]
        cols += [sig.column(c, v) for v in sig.joints("u") + sig.joints("qrdd") + sig.axes("xd")
                 + ["lambda_d", "dF"] + sig.joints("tau_cmd") + sig.joints("usat")]
    k = sig.CONTACT_COMPONENT
    for i in (1, 2):
        cols += [sig.column(k, sig.contact_port(i, v)) for v in sig.axes("Fc") + ["lambda", "pen", "slip"]]
    cols += [sig.column(k, v) for v in sig.axes("obj") + [f"obj_v{a}" for a in sig.AXES]]
    return cols


class CircleReference:
    """The coupled plant + object ODE with sampled controllers and observers."""

    def __init__(self, params: Mapping[str, Any]):
        self.params = params
        self.robots = robot_names(params)
        self.h = float(params["cell"]["sample_time_s"])
        self.internal_step_s = float(params["simulation"]["internal_step_s"])
        self.task = CircleTask(params)
        self.arms = [ArmDynamics.from_params(params, r) for r in self.robots]
        self.encoders = [Encoder.from_params(params, r) for r in self.robots]
        self.force_sensors = force_sensors(params)
        self.contact = ContactModel(ContactParams.from_params(params))
        # The controllers share the task, so the references that run_reference's reachability check computes
        # (it solves their IK and Jacobians anyway) are reused at every sample.
        self.controllers = [HybridController(params, r, self.task) for r in self.robots]
        obj_state, _ = self.contact.initial_state()
        arm_states = [arm.gravity_balanced_state(initial_joint_angles(params, r))
                      for arm, r in zip(self.arms, self.robots)]
        self.state = np.concatenate([*arm_states, obj_state])
        self.observers = [VelocityObserver.from_params(params, r, self.encoders[k].read(arm_states[k][0:3]))
                          for k, r in enumerate(self.robots)]
        self.delay_feedthrough = params["cosimulation"]["feedthrough"] == "delay"
        # per robot: the inputs each sampled block held during the last step (delayed feedthrough only)
        self._held_observer_q: list[np.ndarray | None] = [None] * len(self.robots)
        self._held_controller_inputs: list[tuple | None] = [None] * len(self.robots)
        self._arm_slices = [slice(k * ARM_STATE, (k + 1) * ARM_STATE) for k in range(len(self.robots))]
        self._obj_slice = slice(len(self.robots) * ARM_STATE, len(self.robots) * ARM_STATE + OBJECT_STATE)

    def _rhs(self, held: list) -> Callable[[float, list], list]:
        """The coupled ODE on lists of floats for commands ``held`` over one sample: both arms, then the object.

        The innermost loop of the reference: Python floats between the Pinocchio calls (one Jacobian and one
        ABA per arm and stage), because numpy's per-call overhead on 3-vectors is the cost.
        """
        (arm1, arm2), contact = self.arms, self.contact
        s1, s2, so = self._arm_slices[0], self._arm_slices[1], self._obj_slice
        held1, held2 = (np.asarray(h, float).tolist() for h in held)
        tip1, tip2, deriv1, deriv2 = arm1.tip_floats, arm2.tip_floats, arm1.derivative_floats, arm2.derivative_floats
        derivative = contact.derivative_floats

        def f(_t: float, x: list) -> list:
            x1, x2 = x[s1], x[s2]
            tip1_state, J1 = tip1(x1)
            tip2_state, J2 = tip2(x2)
            d_obj, c1, c2 = derivative(x[so], tip1_state, tip2_state)
            # c_i[0]: the contact force F_c,i on tool tip i
            return deriv1(x1, held1, J1, c1[0]) + deriv2(x2, held2, J2, c2[0]) + d_obj

        return f

    def _sample(self, t: float) -> tuple[list[float], list[np.ndarray], list[float]]:
        """Evaluate sensors, observers and controllers at sample time ``t``; return the log row."""
        x = self.state
        xl = x.tolist()
        tips = [arm.tip_floats(xl[sl])[0] for arm, sl in zip(self.arms, self._arm_slices)]
        obj = xl[self._obj_slice]
        _, F_c, lam, delta, stick = self.contact.evaluate_floats(obj, tips[0][0:3] + tips[1][0:3],
                                                                 tips[0][3:6] + tips[1][3:6])
        slip = [self.contact.slip_flag(lam[i], stick[i]) for i in range(2)]
        row: list[float] = []
        commands: list[np.ndarray] = []
        lam_meas_all: list[float] = []
        self._pending_updates = []
        for k, r in enumerate(self.robots):
            sl = self._arm_slices[k]
            xs, xsl = x[sl], xl[sl]
            q_meas = self.encoders[k].read(xs[0:3])
            lam_meas = self.force_sensors[k].read(lam[k])
            qhat, qhatdot, qodot = self.observers[k].outputs(self._feedthrough_input(self._held_observer_q, k, q_meas))
            controller_inputs = (q_meas, lam_meas, qhat, qhatdot, qodot)
            out = self.controllers[k].outputs(t, *self._feedthrough_input(self._held_controller_inputs, k,
                                                                         controller_inputs))
            commands.append(out.u_V)
            lam_meas_all.append(lam_meas)
            self._pending_updates.append((q_meas, out.qrdd_rad_s2, lam_meas))
            # plant: q, qdot_true, ee, ee_v, current, tau; observer: qhat, qhatdot, qodot;
            # controller: u, qrdd, xd, lambda_d, dF, tau_cmd, usat (the order of _columns)
            row += [*q_meas.tolist(), *xsl[3:6], *tips[k], *xsl[6:9],
                    *self.arms[k].motors.joint_torque(xs[6:9]).tolist(),
                    *qhat.tolist(), *qhatdot.tolist(), *qodot.tolist(),
                    *out.u_V.tolist(), *out.qrdd_rad_s2.tolist(), *out.x_d_m.tolist(), out.lambda_d_N, out.dF_N_s,
                    *out.tau_cmd_N_m.tolist(), *out.usat.astype(float).tolist()]
        for i in range(2):
            row += [*F_c[3 * i:3 * i + 3], lam_meas_all[i] if i < len(lam_meas_all) else lam[i], delta[i], slip[i]]
        row += obj[0:6]
        return row, commands, lam_meas_all

    def _feedthrough_input(self, held: list, k: int, current: Any) -> Any:
        """The input a block's outputs use at this sample: ``current`` (resolved), or under delayed feedthrough
        the one it held during the previous step (``current`` at the first sample); ``current`` is then held."""
        if not self.delay_feedthrough:
            return current
        used = current if held[k] is None else held[k]
        held[k] = current
        return used

    def sample_count(self, stop_time_s: float) -> int:
        """Number of samples (steps of h) to ``stop_time_s``; raises ValueError unless it is a whole number."""
        n_steps = round(stop_time_s / self.h)
        if n_steps < 1 or abs(n_steps * self.h - stop_time_s) > 1e-9 * max(1.0, stop_time_s):
            raise ValueError(f"stop time {stop_time_s} s is not a whole number of {self.h} s samples")
        return n_steps

    def run(self, stop_time_s: float, recorder: CsvRecorder | None = None,
            progress: Callable[[int, int], None] | None = None) -> np.ndarray:
        """Simulate from 0 to ``stop_time_s`` (a whole number of samples); return the logged rows."""
        h = self.h
        n_steps = self.sample_count(stop_time_s)
        n_sub = substep_count(h, self.internal_step_s, "reference")
        dt = h / n_sub
        rows = []
        for n in range(n_steps + 1):
            t = n * h  # t0 + n h on the integer grid, never accumulated
            row, commands, _ = self._sample(t)
            if not all(map(math.isfinite, row)):
                bad = [c for c, v in zip(_columns(self.robots), row) if not math.isfinite(v)]
                raise SimulationError(f"non-finite signal at t = {t:.6f} s: {', '.join(bad[:5])}")
            rows.append([t, *row])
            if recorder is not None:
                recorder.write(t, row)
            if progress is not None:
                progress(n, n_steps)
            if n == n_steps:
                break
            for k, (q_meas, qrdd, lam_meas) in enumerate(self._pending_updates):
                self.observers[k].update(q_meas, qrdd)
                self.controllers[k].update(h, lam_meas)
            held = [arm.motors.held_input_floats(commands[k].tolist()) for k, arm in enumerate(self.arms)]
            f = self._rhs(held)
            x = self.state.tolist()
            for m in range(n_sub):
                x = rk4_step_floats(f, t + m * dt, x, dt)
            if not all(map(math.isfinite, x)):
                raise SimulationError(f"state became non-finite between t = {t:.6f} s and {t + h:.6f} s")
            self.state = np.array(x)
            for sensor in self.force_sensors:  # a new noise draw per sample, as the contact FMU does
                sensor.draw()
        return np.array(rows, float)


def run_reference(params: Mapping[str, Any], out_dir: Path | None = None, stop_time_s: float | None = None,
                  progress: Callable[[int, int], None] | None = None) -> ReferenceResult:
    """Run the reference; with ``out_dir`` write ``results.csv`` (flushed as it goes) and ``summary.json``.

    Every problem that can be found before time zero (parameters, reachability of the whole circle) is
    raised before any file is created.
    """
    stop = float(stop_time_s if stop_time_s is not None else params["cell"]["stop_time_s"])
    sim = CircleReference(params)
    sim.task.check_reachable(np.arange(sim.sample_count(stop) + 1) * sim.h)
    columns = _columns(sim.robots)
    base = {**scenario_keys(params, "monolithic-reference"),
            "stop_time_s": stop, "sample_time_s": sim.h, "internal_step_s": sim.internal_step_s}
    data, wall = recorded_run(out_dir, columns, base, lambda recorder: sim.run(stop, recorder, progress))
    result = ReferenceResult(summary={}, columns=columns, data=data)
    summary = {**base, "status": "completed", "simulated_time_s": float(data[-1, 0]), "wall_time_s": wall,
               "real_time_factor": float(data[-1, 0]) / wall if wall > 0 else None}
    summary.update(circle_summary(params, result.series))
    result.summary = summary
    if out_dir is not None:
        write_json_atomic(Path(out_dir) / "summary.json", summary)
    return result
