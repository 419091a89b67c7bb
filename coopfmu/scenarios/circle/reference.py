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
adapters). With ``cosimulation.rate = "uniform"`` (every component at the 1 ms base step, the sampled blocks
keeping their 9 ms clock) such a master reads the outputs at t_k one base step b after the inputs were set:
the command over [t_k, t_k + b] uses q(t_k - b), lambda(t_k - b) and the observer outputs of the previous
sample, the one over [t_k + b, t_k+1] the inputs at t_k (:meth:`CircleReference._observe_and_command`).
The plant-object coupling stays exact in all.

Signals are logged at every sample under the names the co-simulation records (:mod:`foundation.signals.circle`).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from controller.hybrid import HybridController
from foundation.signals import circle as sig
from foundation.signals import names, row as signal_row
from master.system import check_step_count
from observer.velocity import VelocityObserver
from plant.arm import STATE_SIZE as ARM_STATE, ArmDynamics, output_row as arm_output_row
from plant.contact import ContactModel, STATE_SIZE as OBJECT_STATE, output_row as contact_output_row
from plant.integrate import rk4_step_floats, substep_count
from plant.sensors import Encoder, ForceSensor

from ...results import CsvRecorder, column_chunks, read_csv_chunks, recorded_run, write_json_atomic
from .metrics import circle_summary_chunks, scenario_keys
from .parameters import CircleParameters, CircleRun


def read_delay_s(run: CircleRun) -> float | None:
    """How late a master that reads outputs only after ``doStep`` hands on the sampled blocks' direct-feedthrough
    outputs [s]: None under ``feedthrough = "resolve"``; else the step the controllers and observers
    communicate at: one base step ``plant_contact_step_s`` in the uniform system of separate mechanics, one
    sample ``sample_time_s`` otherwise (multi-rate system, container)."""
    if run.feedthrough == "resolve":
        return None
    if run.rate == "uniform" and run.mechanics == "separate":
        return run.plant_contact_step_s
    return run.sample_time_s


class SimulationError(RuntimeError):
    """The simulation diverged or produced a non-finite value; names the time and the signal."""


@dataclass
class ReferenceResult:
    summary: dict[str, Any]
    columns: list[str]
    data: np.ndarray | None               # (samples, 1 + len(columns)), first column time [s]; None: not kept
    series: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.data is None:
            return
        self.series = {"time": self.data[:, 0]}
        self.series.update({c: self.data[:, k + 1] for k, c in enumerate(self.columns)})


def _columns(robots: list[str]) -> list[str]:
    """The recorded columns: each robot's plant, observer and controller outputs, then the contact's (the
    co-simulation's names, each block's outputs in the order its FMU declares them)."""
    cols: list[str] = []
    for r in robots:
        for component, table in ((sig.plant_component(r), sig.PLANT_OUTPUTS), (sig.observer_component(r),
                                 sig.OBSERVER_OUTPUTS), (sig.controller_component(r), sig.CONTROLLER_OUTPUTS)):
            cols += [sig.column(component, n) for n in names(table)]
    return cols + [sig.column(sig.CONTACT_COMPONENT, n) for n in names(sig.CONTACT_OUTPUTS)]


class CircleReference:
    """The coupled plant + object ODE with sampled controllers and observers."""

    def __init__(self, params: CircleParameters):
        self.params = params
        self.robots = params.robot_names
        self.h = params.run.sample_time_s
        self.internal_step_s = params.contact.internal_step_s
        self.task = params.circle_task()
        self.arms = [ArmDynamics.of(r.plant) for r in params.robots]
        self.encoders = [Encoder.of(r.plant.encoder, r.plant.motor.gear_ratio) for r in params.robots]
        self.force_sensors = [ForceSensor.of(params.contact.sensor1), ForceSensor.of(params.contact.sensor2)]
        self.contact = ContactModel(params.contact.object)
        # The controllers share the task, so the references that run_reference's reachability check computes
        # (it solves their IK and Jacobians anyway) are reused at every sample.
        self.controllers = [HybridController(r.controller, self.task, r.name) for r in params.robots]
        obj_state, _ = self.contact.initial_state()
        arm_states = [arm.gravity_balanced_state(np.array(r.plant.q_start_rad, float))
                      for arm, r in zip(self.arms, params.robots)]
        self.state = np.concatenate([*arm_states, obj_state])
        # each observer starts at its robot's first encoder reading
        self.observers = [VelocityObserver(dataclasses.replace(r.observer, qhat_start_rad=tuple(
            self.encoders[k].read(arm_states[k][0:3]).tolist()))) for k, r in enumerate(params.robots)]
        #: how late a read-after-step master hands on a sampled block's direct-feedthrough outputs [s]:
        #: None (resolved), one sample (multi-rate or container system) or one base step (uniform system)
        self.read_delay_s = read_delay_s(params.run)
        # per robot: the inputs each sampled block held during the last step (one-sample delay only)
        self._held_observer_q: list[np.ndarray | None] = [None] * len(self.robots)
        self._held_controller_inputs: list[tuple | None] = [None] * len(self.robots)
        # per robot, base-step delay: the controller's inputs one base step before the next sample
        self._stale_inputs: list[tuple | None] = [None] * len(self.robots)
        self._held_observer_outputs: list[tuple | None] = [None] * len(self.robots)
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
            # c_i[0]: the contact force F_c,i on tool tip i; one list extended (no intermediate copies)
            d = deriv1(x1, held1, J1, c1[0])
            d += deriv2(x2, held2, J2, c2[0])
            d += d_obj
            return d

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
        for k in range(len(self.robots)):
            sl = self._arm_slices[k]
            xs, xsl = x[sl], xl[sl]
            q_meas = self.encoders[k].read(xs[0:3])
            lam_meas = self.force_sensors[k].read(lam[k])
            (qhat, qhatdot, qodot), out, later = self._observe_and_command(k, t, q_meas, lam_meas)
            commands.append((out.u_V, later.u_V if later is not None else out.u_V))
            lam_meas_all.append(lam_meas)
            self._pending_updates.append((q_meas, out.qrdd_rad_s2, lam_meas))
            row += arm_output_row(q_meas.tolist(), xsl[3:6], tips[k][0:3], tips[k][3:6], xsl[6:9],
                                  self.arms[k].motors.joint_torque_floats(xsl[6:9]))
            row += signal_row(sig.OBSERVER_OUTPUTS, {"qhat": qhat, "qhatdot": qhatdot, "qodot": qodot})
            row += signal_row(sig.CONTROLLER_OUTPUTS, out.signals())
        row += contact_output_row(F_c, lam_meas_all, delta, slip, obj[0:6])
        return row, commands, lam_meas_all

    def _observe_and_command(self, k: int, t: float, q_meas: np.ndarray, lam_meas: float):
        """Robot ``k``'s observer outputs and command at sample ``t`` as the master hands them on:
        ``(observer outputs, controller outputs, controller outputs from one base step on or None)``.

        Resolved: both from the inputs at ``t``. One-sample delay: each from the inputs it held during the step
        before. Base-step delay (uniform system, sampled blocks keeping their clock, fmus/sampled.py): read at
        ``t`` right after the step that ended there, the outputs use the inputs set one base step ``b`` before,
        q(t - b), lambda(t - b) and the observer outputs held then (those of the previous sample); the
        step from ``t`` samples the inputs set at ``t`` (q(t), lambda(t), the observer outputs just read) and
        the command computed from them acts from ``t + b`` on. The updates use the inputs at ``t``.
        """
        observer, controller = self.observers[k], self.controllers[k]
        if self.read_delay_s is None or self.read_delay_s == self.h:
            o = observer.outputs(self._feedthrough_input(self._held_observer_q, k, q_meas))
            inputs = self._feedthrough_input(self._held_controller_inputs, k, (q_meas, lam_meas, *o))
            return o, controller.outputs(t, *inputs), None
        q_before, lam_before, o_before = self._stale_inputs[k] or (q_meas, lam_meas, observer.outputs(q_meas))
        o_read = observer.outputs(q_before)
        first = controller.outputs(t, q_before, lam_before, *o_before)
        later = controller.outputs(t, q_meas, lam_meas, *o_read)
        self._held_observer_outputs[k] = observer.outputs(q_meas)  # what it shows until the next sample
        return o_read, first, later

    def _sense_before_sample(self, x: list) -> None:
        """Base-step delay: the controllers' inputs one base step before the coming sample (state ``x``, floats)."""
        tips = [arm.tip_floats(x[sl])[0] for arm, sl in zip(self.arms, self._arm_slices)]
        _, _, lam, _, _ = self.contact.evaluate_floats(x[self._obj_slice], tips[0][0:3] + tips[1][0:3],
                                                       tips[0][3:6] + tips[1][3:6])
        for k, sl in enumerate(self._arm_slices):
            self._stale_inputs[k] = (self.encoders[k].read(x[sl][0:3]), self.force_sensors[k].read(lam[k]),
                                     self._held_observer_outputs[k])

    def _feedthrough_input(self, held: list, k: int, current: Any) -> Any:
        """The input a block's outputs use at this sample: ``current`` (resolved), or under delayed feedthrough
        the one it held during the previous step (``current`` at the first sample); ``current`` is then held."""
        if self.read_delay_s is None:
            return current
        used = current if held[k] is None else held[k]
        held[k] = current
        return used

    def _integrate_sample(self, t: float, commands: list[tuple[np.ndarray, np.ndarray]], n_sub: int) -> list:
        """The state at ``t + h`` (floats) from ``self.state`` at ``t``: the first command of each robot over the
        first base step, the second one after it (the same command unless the feedthrough is delayed by one base
        step)."""
        h, x = self.h, self.state.tolist()
        pieces = [(0.0, h, 1)]
        if self.read_delay_s is not None and self.read_delay_s < h:
            b = self.read_delay_s  # [t, t+b] first command; [t+b, t+h-b] and [t+h-b, t+h] the second one
            pieces = [(start, end, which) for start, end, which in ((0.0, b, 0), (b, h - b, 1), (h - b, h, 1))
                      if end > start]
        for start, end, which in pieces:
            f = self._rhs([arm.motors.held_input_floats(commands[k][which].tolist())
                           for k, arm in enumerate(self.arms)])
            n = n_sub if len(pieces) == 1 else substep_count(end - start, self.internal_step_s, "reference")
            dt = (end - start) / n
            for m in range(n):
                x = rk4_step_floats(f, t + start + m * dt, x, dt)
            if len(pieces) > 1 and end == h - self.read_delay_s:
                self._sense_before_sample(x)
        return x

    def sample_count(self, stop_time_s: float) -> int:
        """Number of samples (steps of h) to ``stop_time_s``; raises ValueError unless it is a whole number."""
        n_steps = round(stop_time_s / self.h)
        if n_steps < 1 or abs(n_steps * self.h - stop_time_s) > 1e-9 * max(1.0, stop_time_s):
            raise ValueError(f"stop time {stop_time_s} s is not a whole number of {self.h} s samples")
        return n_steps

    def run(self, stop_time_s: float, recorder: CsvRecorder | None = None,
            progress: Callable[[int, int], None] | None = None, keep_rows: bool = True) -> np.ndarray | None:
        """Simulate from 0 to ``stop_time_s`` (a whole number of samples); return the logged rows (None unless
        ``keep_rows``: then only ``recorder`` gets them, and the run's memory does not grow with its length)."""
        h = self.h
        n_steps = self.sample_count(stop_time_s)
        n_sub = substep_count(h, self.internal_step_s, "reference")
        rows = []
        for n in range(n_steps + 1):
            t = n * h  # t0 + n h on the integer grid, never accumulated
            row, commands, _ = self._sample(t)
            if not all(map(math.isfinite, row)):
                bad = [c for c, v in zip(_columns(self.robots), row) if not math.isfinite(v)]
                raise SimulationError(f"non-finite signal at t = {t:.6f} s: {', '.join(bad[:5])}")
            if keep_rows:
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
            x = self._integrate_sample(t, commands, n_sub)
            if not all(map(math.isfinite, x)):
                raise SimulationError(f"state became non-finite between t = {t:.6f} s and {t + h:.6f} s")
            self.state = np.array(x)
            for sensor in self.force_sensors:  # a new noise draw per sample, as the contact FMU does
                sensor.draw()
        return np.array(rows, float) if keep_rows else None


def run_reference(params: CircleParameters, out_dir: Path | None = None, stop_time_s: float | None = None,
                  progress: Callable[[int, int], None] | None = None, keep_series: bool = True) -> ReferenceResult:
    """Run the reference; with ``out_dir`` write ``results.csv`` (flushed as it goes) and ``summary.json``.

    Every problem that can be found before time zero (more samples than the master's step limit, parameters,
    reachability of the whole circle) is raised before any file is created. ``keep_series`` False (with
    ``out_dir``): the rows go to ``results.csv`` only and the summary is computed from it read back in chunks,
    so the memory the run takes does not grow with its length (``result.series`` is then empty).
    """
    stop = float(stop_time_s if stop_time_s is not None else params.run.stop_time_s)
    sim = CircleReference(params)
    check_step_count(0.0, stop, sim.h, "the circle reference (cell.sample_time_s)", "cell.sample_time_s (--set)")
    n_samples = sim.sample_count(stop)
    sim.task.check_reachable(sim.task.sample_times(sim.h, n_samples))
    columns = _columns(sim.robots)
    base = {**scenario_keys(params, "monolithic-reference"),
            "stop_time_s": stop, "sample_time_s": sim.h, "internal_step_s": sim.internal_step_s}
    keep = keep_series or out_dir is None
    data, wall = recorded_run(out_dir, columns, base, lambda recorder: sim.run(stop, recorder, progress, keep))
    result = ReferenceResult(summary={}, columns=columns, data=data)
    end_s = n_samples * sim.h  # the last sample's time, as the run computes it
    summary = {**base, "status": "completed", "simulated_time_s": end_s, "wall_time_s": wall,
               "real_time_factor": end_s / wall if wall > 0 else None}
    chunks = column_chunks(result.series) if keep else read_csv_chunks(Path(out_dir) / "results.csv")
    summary.update(circle_summary_chunks(params, chunks))
    result.summary = summary
    if out_dir is not None:
        write_json_atomic(Path(out_dir) / "summary.json", summary)
    return result
