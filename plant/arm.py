"""One arm with its three DC drives: rigid-body dynamics (Pinocchio) + motors + friction (eq. 1.1, §2).

State vector (9,): q (3) [rad], qdot (3) [rad/s], motor currents i (3) [A].
Inputs: amplifier command u (3) [V], held over a step; contact force F_c on the tool tip (world, N).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from foundation.typed import POSITIVE, Typed, group, param

from .integrate import rk4_step, substep_count
from .motor import MotorParams, Motors, amp_mode_param
from .robot import MID_RANGE_POSE_RAD, RigidBodyParams, RobotModel, RobotParams, gravity_param
from .sensors import Encoder, EncoderParams

STATE_SIZE = 9


@dataclass(frozen=True)
class ArmPlantParams(Typed):
    """Everything one arm as a block is built from (defaults: the CRS A465 at rest in a mid-range pose)."""

    robot: RobotParams = group(RobotParams(), "geometry, masses and friction of the arm")
    motor: MotorParams = group(MotorParams(), "motors, amplifiers and gears of its joints")
    encoder: EncoderParams = group(EncoderParams(), "its joint encoders")
    gravity_m_per_s2: float = gravity_param()
    internal_step_s: float = param(0.001, "largest RK4 step inside a communication step", POSITIVE)
    amp_mode: str = amp_mode_param()
    q_start_rad: tuple[float, float, float] = param(MID_RANGE_POSE_RAD, "initial joint angles q(0), at rest, "
                                                    "currents balancing gravity")

    def rigid_body_params(self) -> RigidBodyParams:
        """What the Pinocchio model of this arm is built from (rotor inertias from its motors)."""
        return RigidBodyParams.of(self.robot.label, self.robot, self.motor, self.gravity_m_per_s2)

    def rigid_body_model(self) -> RobotModel:
        """The Pinocchio model of this arm."""
        return RobotModel(self.rigid_body_params())


class ArmDynamics:
    """Right-hand side of one arm; no state of its own.

    Split in two phases because the contact force depends on both arms' tool tips: ``tip`` gives the
    tool-tip state (and the Jacobian, reused by ``derivative`` for J^T F_c). This is the innermost loop of
    every simulation, and numpy's per-call overhead on 3-vectors, not Pinocchio, is its cost; so the work
    is done by ``tip_floats`` and ``derivative_floats`` on Python floats between one Pinocchio Jacobian and
    one ABA call, and ``tip``/``derivative`` wrap them for array callers.
    """

    def __init__(self, robot: RobotModel, motors: Motors):
        self.robot = robot
        self.motors = motors
        self._model, self._data, self._frame = robot.model, robot.data, robot.tip_frame
        p = robot.params
        self._inv_vs = 1.0 / p.coulomb_smoothing_rad_per_s
        self._kt_joint = motors.p.torque_per_amp_N_m_per_A
        self._mode_c = motors.mode == "C"
        self._inv_tau_c = 1.0 / motors.p.current_loop_time_constant_s
        # Python floats for the float-level helpers (numpy's per-call overhead dominates on 3-vectors).
        self._viscous_f = tuple(float(b) for b in p.viscous_N_m_s_per_rad)
        self._coulomb_f = tuple(float(c) for c in p.coulomb_N_m)
        mp = motors.p
        self._mode_v = (mp.armature_resistance_ohm, mp.back_emf_V_s_per_rad * mp.gear_ratio, mp.armature_inductance_H)
        # Pinocchio's data.oMf[frame], an internal reference that every kinematics call updates in place.
        self._tip_placement = self._data.oMf[self._frame]

    @classmethod
    def of(cls, params: ArmPlantParams) -> "ArmDynamics":
        """The right-hand side of the arm ``params`` describes."""
        return cls(params.rigid_body_model(), Motors(params.motor, params.amp_mode))

    def tip(self, state: np.ndarray):
        """(tool-tip position [m], velocity [m/s], translational Jacobian (3, 3)) in the world frame."""
        J = pin.computeFrameJacobian(self._model, self._data, state[0:3], self._frame,
                                     pin.LOCAL_WORLD_ALIGNED)[:3]
        return self._tip_placement.translation.copy(), J @ state[3:6], J

    def tip_floats(self, q: np.ndarray, v: list) -> tuple[list, list, list]:
        """Tool-tip (position [m], velocity [m/s], Jacobian rows) as Python floats.

        Args:
            q: joint angles (3,) array (Pinocchio needs an array).
            v: joint velocities as 3 floats.

        Returns:
            (position: 3 floats, velocity J v: 3 floats, J: the 6 rows of Pinocchio's frame Jacobian, of
            which the first 3 are the translational Jacobian), world frame.
        """
        r0, r1, r2, _, _, _ = J = pin.computeFrameJacobian(self._model, self._data, q, self._frame,
                                                           pin.LOCAL_WORLD_ALIGNED).tolist()
        v0, v1, v2 = v
        return (self._tip_placement.translation.tolist(),
                [r0[0] * v0 + r0[1] * v1 + r0[2] * v2, r1[0] * v0 + r1[1] * v1 + r1[2] * v2,
                 r2[0] * v0 + r2[1] * v1 + r2[2] * v2], J)

    def derivative_floats(self, q: np.ndarray, v: np.ndarray, sl: list, held: list, tau_ext: list) -> list:
        """:meth:`derivative` on Python floats, the innermost loop of every simulation.

        Args:
            q, v: joint angles and velocities (3,) arrays (for Pinocchio).
            sl: the state as floats; its first 9 entries are used (q, qdot, i).
            held: amplifier input for the step (i_ref or v_a), 3 floats.
            tau_ext: external joint torque J^T F_c [N m], 3 floats.

        Returns:
            the 9 state derivatives (qdot, qddot, di/dt) as floats.
        """
        kt, inv_vs = self._kt_joint, self._inv_vs
        b0, b1, b2 = self._viscous_f
        c0, c1, c2 = self._coulomb_f
        _, _, _, v0, v1, v2, i0, i1, i2 = sl[0:9]
        tau = np.array([(kt * i0 + tau_ext[0]) - (b0 * v0 + c0 * math.tanh(v0 * inv_vs)),
                        (kt * i1 + tau_ext[1]) - (b1 * v1 + c1 * math.tanh(v1 * inv_vs)),
                        (kt * i2 + tau_ext[2]) - (b2 * v2 + c2 * math.tanh(v2 * inv_vs))])
        a0, a1, a2 = pin.aba(self._model, self._data, q, v, tau).tolist()
        h0, h1, h2 = held
        if self._mode_c:
            inv_tau = self._inv_tau_c
            return [v0, v1, v2, a0, a1, a2, (h0 - i0) * inv_tau, (h1 - i1) * inv_tau, (h2 - i2) * inv_tau]
        ra, kbr, la = self._mode_v
        return [v0, v1, v2, a0, a1, a2,
                (h0 - ra * i0 - kbr * v0) / la, (h1 - ra * i1 - kbr * v1) / la, (h2 - ra * i2 - kbr * v2) / la]

    @staticmethod
    def joint_torque_floats(J: list, F: list) -> list:
        """J^T F [N m] for the Jacobian rows ``J`` of :meth:`tip_floats` and a tool-tip force ``F`` (3 floats)."""
        r0, r1, r2 = J[0], J[1], J[2]
        F0, F1, F2 = F
        return [F0 * r0[0] + F1 * r1[0] + F2 * r2[0], F0 * r0[1] + F1 * r1[1] + F2 * r2[1],
                F0 * r0[2] + F1 * r1[2] + F2 * r2[2]]

    def derivative(self, state: np.ndarray, held: np.ndarray, tau_ext: np.ndarray) -> np.ndarray:
        """d/dt of the state for amplifier input ``held`` (i_ref or v_a) and external joint torque
        ``tau_ext`` = J^T F_c [N m]."""
        return np.array(self.derivative_floats(state[0:3], state[3:6], state.tolist(),
                                               np.asarray(held, float).tolist(), np.asarray(tau_ext, float).tolist()))

    def gravity_balanced_state(self, q0: np.ndarray) -> np.ndarray:
        """At rest at ``q0`` with currents balancing gravity, i(0) = g(q0) / (eta r K_t) (spec §3.6)."""
        state = np.zeros(STATE_SIZE)
        state[0:3] = q0
        state[6:9] = self.motors.equilibrium_current(self.robot.gravity(q0))
        return state


class ArmPlant:
    """One arm as a block: command and contact force held over each step, RK4 inside; it starts at rest at
    ``params.q_start_rad`` with the currents balancing gravity (spec §3.6)."""

    def __init__(self, params: ArmPlantParams):
        self.name = params.robot.label
        self.dynamics = ArmDynamics.of(params)
        self.encoder = Encoder.of(params.encoder, params.motor.gear_ratio)
        self.internal_step_s = params.internal_step_s
        self.state = self.dynamics.gravity_balanced_state(np.array(params.q_start_rad, float))
        self.command_V = np.zeros(3)
        self.contact_force_N = np.zeros(3)

    def step(self, dt: float) -> None:
        n = substep_count(dt, self.internal_step_s, f"plant {self.name}")
        h = dt / n
        dyn = self.dynamics
        held = np.asarray(dyn.motors.held_input(self.command_V), float).tolist()
        F = np.asarray(self.contact_force_N, float).reshape(3).tolist()

        def f(_t: float, x: np.ndarray) -> np.ndarray:
            xl = x.tolist()
            q = x[0:3]
            _, _, J = dyn.tip_floats(q, xl[3:6])
            return np.array(dyn.derivative_floats(q, x[3:6], xl, held, dyn.joint_torque_floats(J, F)))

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
