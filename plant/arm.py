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

from .integrate import float_list, rk4_step_floats, substep_count
from .motor import MotorParams, Motors, amp_mode_param
from .robot import LWA, MID_RANGE_POSE_RAD, RigidBodyParams, RobotModel, RobotParams, gravity_param, translational_rows
from .sensors import Encoder, EncoderParams

STATE_SIZE = 9
#: what :meth:`ArmPlant.output_row` gives, three values each, in its order
OUTPUT_KEYS = ("q", "qdot_true", "ee", "ee_v", "current", "tau")


def output_row(q_rad: list, qdot_rad_s: list, tip_m: list, tip_m_s: list, current_A: list, tau_N_m: list) -> list:
    """An arm's outputs as one list in the order of :data:`OUTPUT_KEYS` (3 floats each: encoder angles, true joint
    velocities, tool-tip position and velocity in the world frame, motor currents, joint torques): the plant block's
    and the reference's."""
    return [*q_rad, *qdot_rad_s, *tip_m, *tip_m_s, *current_A, *tau_N_m]


class ArmWorkspace:
    """Preallocated Pinocchio inputs and outputs of one arm's right-hand side, written and read in place at every
    evaluation: q, v and tau are (3,) arrays, written item by item through the memoryviews ``q_buf``, ``v_buf``
    and ``tau_buf`` (cheaper than numpy's own item assignment); ``tip_x`` is the translation of Pinocchio's
    ``data.oMf[tool tip]``, a view of the Data that every kinematics call updates (reading it costs a third of
    fetching the translation anew)."""

    __slots__ = ("q", "v", "tau", "q_buf", "v_buf", "tau_buf", "tip_x")

    def __init__(self, tip_placement: pin.SE3) -> None:
        self.q, self.v, self.tau = np.zeros(3), np.zeros(3), np.zeros(3)
        self.q_buf, self.v_buf, self.tau_buf = memoryview(self.q), memoryview(self.v), memoryview(self.tau)
        self.tip_x = tip_placement.translation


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

    Split in two phases because the contact force depends on both arms' tool tips: ``tip_floats`` gives the
    tool-tip state and the Jacobian, which ``derivative_floats`` reuses for J^T F_c. This is the innermost loop
    of every simulation; numpy's per-call overhead on 3-vectors would cost more than the arithmetic, so both
    work on Python floats around one Pinocchio Jacobian and one ABA call into preallocated inputs
    (:class:`ArmWorkspace`), and ``tip`` gives the tool-tip state to array callers.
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
        self._ws = ArmWorkspace(self._tip_placement)

    @classmethod
    def of(cls, params: ArmPlantParams) -> "ArmDynamics":
        """The right-hand side of the arm ``params`` describes."""
        return cls(params.rigid_body_model(), Motors(params.motor, params.amp_mode))

    def tip(self, state: np.ndarray):
        """(tool-tip position [m], velocity [m/s], translational Jacobian (3, 3)) in the world frame."""
        J = pin.computeFrameJacobian(self._model, self._data, state[0:3], self._frame, LWA)[:3]
        return self._ws.tip_x.copy(), J @ state[3:6], J

    def jacobian_floats(self, q) -> tuple:
        """The translational tool-tip Jacobian J(q) [m/rad], world frame, row-major as 9 floats (J_00, J_01, J_02,
        J_10, ...), for the joint angles ``q`` (3 floats)."""
        ws = self._ws
        ws.q_buf[0], ws.q_buf[1], ws.q_buf[2] = q
        return translational_rows(pin.computeFrameJacobian(self._model, self._data, ws.q, self._frame, LWA))

    def tip_floats(self, s) -> tuple[list, tuple]:
        """The tool tip's (position [m] and velocity J qdot [m/s] as 6 floats, x, y, z, vx, vy, vz; the Jacobian
        of :meth:`jacobian_floats`), world frame, for the arm state ``s`` (9 floats: q, qdot, i; the currents
        are not used)."""
        q0, q1, q2, v0, v1, v2, _, _, _ = s
        ws = self._ws   # jacobian_floats, written out: this is called at every stage
        ws.q_buf[0], ws.q_buf[1], ws.q_buf[2] = q0, q1, q2
        J = j00, j01, j02, j10, j11, j12, j20, j21, j22 = translational_rows(
            pin.computeFrameJacobian(self._model, self._data, ws.q, self._frame, LWA))
        x, y, z = ws.tip_x.tolist()
        return [x, y, z, j00 * v0 + j01 * v1 + j02 * v2, j10 * v0 + j11 * v1 + j12 * v2,
                j20 * v0 + j21 * v1 + j22 * v2], J

    def derivative_floats(self, s, held, J: tuple | None, F) -> list:
        """d/dt of the arm state on Python floats, the innermost loop of every simulation.

        Eq. (1.1) solved for qddot by Pinocchio's ABA (H + r^2 J_m, C, g in the model) with the joint torque
        tau = eta r K_t i + J^T F_c - (D qdot + f_c tanh(qdot / v_s)) (2.2, §1.3); the currents follow the
        mode-C current loop tau_c di/dt = i_ref - i or the mode-V armature circuit (2.1) (§2.1).

        Args:
            s: the state, 9 floats (q, qdot, i).
            held: amplifier input for the step (i_ref or v_a), 3 floats.
            J: the tool-tip Jacobian at q (:meth:`jacobian_floats`, 9 floats), or None to compute it here (a
                caller that needs no tool-tip state, as the plant's own steps with F_c held: one call per stage).
            F: the contact force F_c on the tool tip [N], world frame, 3 floats.

        Returns:
            the 9 state derivatives (qdot, qddot, di/dt) as floats.
        """
        kt, inv_vs, ws = self._kt_joint, self._inv_vs, self._ws
        b0, b1, b2 = self._viscous_f
        c0, c1, c2 = self._coulomb_f
        q0, q1, q2, v0, v1, v2, i0, i1, i2 = s
        q, v, tau = ws.q_buf, ws.v_buf, ws.tau_buf
        q[0], q[1], q[2] = q0, q1, q2
        if J is None:
            J = translational_rows(pin.computeFrameJacobian(self._model, self._data, ws.q, self._frame, LWA))
        j00, j01, j02, j10, j11, j12, j20, j21, j22 = J
        F0, F1, F2 = F
        v[0], v[1], v[2] = v0, v1, v2
        tau[0] = (kt * i0 + (F0 * j00 + F1 * j10 + F2 * j20)) - (b0 * v0 + c0 * math.tanh(v0 * inv_vs))
        tau[1] = (kt * i1 + (F0 * j01 + F1 * j11 + F2 * j21)) - (b1 * v1 + c1 * math.tanh(v1 * inv_vs))
        tau[2] = (kt * i2 + (F0 * j02 + F1 * j12 + F2 * j22)) - (b2 * v2 + c2 * math.tanh(v2 * inv_vs))
        a0, a1, a2 = pin.aba(self._model, self._data, ws.q, ws.v, ws.tau).tolist()
        h0, h1, h2 = held
        if self._mode_c:
            inv_tau = self._inv_tau_c
            return [v0, v1, v2, a0, a1, a2, (h0 - i0) * inv_tau, (h1 - i1) * inv_tau, (h2 - i2) * inv_tau]
        ra, kbr, la = self._mode_v
        return [v0, v1, v2, a0, a1, a2,
                (h0 - ra * i0 - kbr * v0) / la, (h1 - ra * i1 - kbr * v1) / la, (h2 - ra * i2 - kbr * v2) / la]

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
        self._what = f"plant {self.name}"   # in messages
        self.dynamics = ArmDynamics.of(params)
        self.encoder = Encoder.of(params.encoder, params.motor.gear_ratio)
        self.internal_step_s = params.internal_step_s
        self.state = self.dynamics.gravity_balanced_state(np.array(params.q_start_rad, float))
        self.command_V = np.zeros(3)
        self.contact_force_N = np.zeros(3)

    def step(self, dt: float) -> None:
        n = substep_count(dt, self.internal_step_s, self._what)
        h = dt / n
        dyn = self.dynamics
        held = dyn.motors.held_input_floats(float_list(self.command_V, 3))
        F = float_list(self.contact_force_N, 3)
        derivative = dyn.derivative_floats

        def f(_t: float, x: list) -> list:
            return derivative(x, held, None, F)

        x = self.state.tolist()
        for k in range(n):
            x = rk4_step_floats(f, k * h, x, h)
        if not all(map(math.isfinite, x)):
            raise FloatingPointError(f"{self._what}: state became non-finite")
        self.state = np.array(x)

    def output_row(self) -> list[float]:
        """The outputs as 18 floats, three per key of :data:`OUTPUT_KEYS` in its order: encoder angles [rad], true
        joint velocity [rad/s] (logging only), tool-tip position [m] and velocity [m/s] (world frame), motor
        currents [A], joint torques [N m]. Python floats throughout: an FMU reads them at every exchange."""
        x = self.state
        xl = x.tolist()
        tip_x, tip_v, _ = self.dynamics.tip(x)
        current = xl[6:9]
        return output_row(self.encoder.read_floats(xl[0:3]), xl[3:6], tip_x.tolist(), tip_v.tolist(), current,
                          self.dynamics.motors.joint_torque_floats(current))

    def outputs(self) -> dict[str, np.ndarray]:
        """:meth:`output_row` as a (3,) array per key of :data:`OUTPUT_KEYS`."""
        row = self.output_row()
        return {key: np.array(row[3 * k:3 * k + 3]) for k, key in enumerate(OUTPUT_KEYS)}
