"""One arm with its three DC drives: rigid-body dynamics (Pinocchio) + motors + friction (eq. 1.1, §2).

State vector (9,): q (3) [rad], qdot (3) [rad/s], motor currents i (3) [A].
Inputs: amplifier command u (3) [V], held over a step; contact force F_c on the tool tip (world, N).
"""
from __future__ import annotations

from typing import Any, Mapping

import numpy as np
import pinocchio as pin

from .integrate import rk4_step, substep_count
from .motor import MotorParams, Motors
from .robot import RobotModel, RobotParams
from .sensors import Encoder

STATE_SIZE = 9


class ArmDynamics:
    """Right-hand side of one arm; no state of its own.

    Split in two phases because the contact force depends on both arms' tool tips: ``tip`` gives the
    tool-tip state (and the Jacobian, reused by ``derivative`` for J^T F_c). This is the innermost loop of
    every simulation, so it keeps numpy calls on 3-vectors to a minimum (their overhead, not Pinocchio,
    is the cost).
    """

    def __init__(self, robot: RobotModel, motors: Motors):
        self.robot = robot
        self.motors = motors
        self._model, self._data, self._frame = robot.model, robot.data, robot.tip_frame
        p = robot.params
        self._viscous = p.viscous_N_m_s_per_rad
        self._coulomb = p.coulomb_N_m
        self._inv_vs = 1.0 / p.coulomb_smoothing_rad_per_s
        self._kt_joint = motors.p.torque_per_amp_N_m_per_A
        self._mode_c = motors.mode == "C"
        self._inv_tau_c = 1.0 / motors.p.current_loop_time_constant_s

    @classmethod
    def from_params(cls, params: Mapping[str, Any], name: str) -> "ArmDynamics":
        robot = RobotModel(RobotParams.from_params(params, name))
        return cls(robot, Motors(MotorParams.from_params(params, name), params["simulation"]["amp_mode"]))

    def tip(self, state: np.ndarray):
        """(tool-tip position [m], velocity [m/s], translational Jacobian (3, 3)) in the world frame."""
        J = pin.computeFrameJacobian(self._model, self._data, state[0:3], self._frame,
                                     pin.LOCAL_WORLD_ALIGNED)[:3]
        return self._data.oMf[self._frame].translation.copy(), J @ state[3:6], J

    def derivative(self, state: np.ndarray, held: np.ndarray, tau_ext: np.ndarray) -> np.ndarray:
        """d/dt of the state for amplifier input ``held`` (i_ref or v_a) and external joint torque
        ``tau_ext`` = J^T F_c [N m]."""
        v, i = state[3:6], state[6:9]
        tau = (self._kt_joint * i + tau_ext) - (self._viscous * v + self._coulomb * np.tanh(v * self._inv_vs))
        qdd = pin.aba(self._model, self._data, state[0:3], v, tau)
        if self._mode_c:
            di = (held - i) * self._inv_tau_c
        else:
            di = self.motors.current_derivative(i, held, v)
        return np.concatenate((v, qdd, di))

    def gravity_balanced_state(self, q0: np.ndarray) -> np.ndarray:
        """At rest at ``q0`` with currents balancing gravity, i(0) = g(q0) / (eta r K_t) (spec §3.6)."""
        state = np.zeros(STATE_SIZE)
        state[0:3] = q0
        state[6:9] = self.motors.equilibrium_current(self.robot.gravity(q0))
        return state


class ArmPlant:
    """One arm as a block: command and contact force held over each step, RK4 inside."""

    def __init__(self, params: Mapping[str, Any], name: str, internal_step_s: float | None = None):
        self.name = name
        self.dynamics = ArmDynamics.from_params(params, name)
        self.encoder = Encoder.from_params(params, name)
        self.internal_step_s = float(internal_step_s or params["simulation"]["internal_step_s"])
        self.state = np.zeros(STATE_SIZE)
        self.command_V = np.zeros(3)
        self.contact_force_N = np.zeros(3)

    def initialize_at_tip(self, tip_position_m: np.ndarray) -> None:
        """Start at rest with the tool tip at ``tip_position_m`` and gravity-balancing currents."""
        self.state = self.dynamics.gravity_balanced_state(self.dynamics.robot.ik(tip_position_m))

    def step(self, dt: float) -> None:
        n = substep_count(dt, self.internal_step_s, f"plant {self.name}")
        h = dt / n
        dyn = self.dynamics
        held = dyn.motors.held_input(self.command_V)
        F = self.contact_force_N

        def f(_t: float, x: np.ndarray) -> np.ndarray:
            _, _, J = dyn.tip(x)
            return dyn.derivative(x, held, J.T @ F)

        x = self.state
        for k in range(n):
            x = rk4_step(f, k * h, x, h)
        if not np.isfinite(x).all():
            raise FloatingPointError(f"plant {self.name}: state became non-finite")
        self.state = x

    def outputs(self) -> dict[str, np.ndarray]:
        """Encoder angles, true joint velocity (logging only), tool-tip state, currents, joint torques."""
        x = self.state
        tip_x, tip_v, _ = self.dynamics.tip(x)
        return {"q": self.encoder.read(x[0:3]), "qdot_true": x[3:6].copy(), "ee": tip_x, "ee_v": tip_v,
                "current": x[6:9].copy(), "tau": self.dynamics.motors.joint_torque(x[6:9])}
