"""Decentralized observer-based hybrid force/position controller of one robot (spec §3.8, §5.1-§5.8).

Per sample t_k (spec §5.8), with the observer outputs (q_hat, q_hat_dot, q_o_dot) as inputs:

    q_r_dot  = Q [qd_dot - Lambda (q_hat - q_d)] + J_phi^+ [pd_dot - beta dp + xi F]              (5.1)
    q_r_ddot = Qdot a_t + Q [qd_ddot - Lambda (q_hat_dot - qd_dot)]
               + J_phi^+dot a_f + J_phi^+ [pd_ddot - beta (J_phi q_o_dot - pd_dot) + xi F_dot]     (5.5)
    s_o      = q_o_dot - q_r_dot
    tau      = H q_r_ddot + C(q, v_c) q_r_dot + D q_r_dot + g - K_R s_o - J_phi^T f_n              (5.6/5.7)

where F = dF (the force-error integral, N s) and f_n is the commanded normal force:

    baseline                       f_n = lambda_d - k_F dF
    proposed, tanh_variant "add"   f_n = lambda_d - k_F dF - K_T tanh(mu_T dF)                    (5.7)
    proposed, "replace"            f_n = lambda_d - K_T tanh(mu_T dF)
    proposed, "reference"          f_n = lambda_d - k_F dF, and F = tanh(mu_T dF) / mu_T in (5.1)/(5.5)
                                   (so F_dot = (1 - tanh^2(mu_T dF)) dlambda, its exact derivative)

v_c = q_r_dot (``coriolis_arg = "qr"``) or q_o_dot (``"qo"``). Qdot and J_phi^+dot are the closed forms of
spec §3.8 along q_o_dot (the measurable stand-in for qdot). H includes the rotor inertias and D the
nominal viscous friction; Coulomb friction is not compensated (spec §5.4).

Signs (spec §3.8): lambda > 0 squeezes and J_phi^T lambda is the joint torque of the object pushing the
tool tip out along n. So -J_phi^T lambda_d presses the tool in, and an excess squeeze (dlambda > 0) raises
dF, which lowers f_n and moves q_r_dot outwards (J_phi q_r_dot = xi F): the tool backs off.

The controller state is dF alone; ``outputs`` is a pure function of it and the inputs, ``update`` advances it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from controller.trajectory import CircleTask, CircleTaskParams
from foundation.typed import NON_NEGATIVE, POSITIVE, Typed, group, param
from plant.motor import MotorParams, Motors, amp_mode_param
from plant.robot import LWA, RigidBodyParams, RobotModel, RobotParams, gravity_param, robot_model, translational_rows

N_JOINTS = 3
VARIANTS = ("baseline", "proposed")
TANH_VARIANTS = ("add", "replace", "reference")
CORIOLIS_ARGS = ("qr", "qo")


@dataclass(frozen=True)
class HybridGains(Typed):
    """Controller gains of one robot (spec §5.6); defaults: the A465's G-nominal."""

    Lambda_per_s: float = param(20.0, "tangential position gain lambda_q of Lambda = lambda_q I", POSITIVE)
    K_R_N_m_s_per_rad: tuple[float, float, float] = param((36.0, 45.0, 30.0), "diagonal of the damping gain K_R "
                                                          "on s_o", POSITIVE)
    xi_m_per_N_s2: float = param(0.004, "force-integral gain xi in the nominal reference", POSITIVE)
    beta_per_s: float = param(10.0, "constraint-position gain beta", POSITIVE)
    k_F_per_s: float = param(3.0, "force-integral gain k_F in the torque", POSITIVE)
    K_T_N: float = param(5.0, "tanh force gain K_T (proposed controller only)", NON_NEGATIVE)
    mu_T_per_N_s: float = param(2.0, "tanh slope mu_T (proposed controller only)", POSITIVE)


@dataclass(frozen=True)
class HybridLaw(Typed):
    """Which control law and nominal model (spec §5.4-§5.7)."""

    variant: str = param("proposed", "baseline (eq. 5.6) or proposed (eq. 5.7, with the tanh force term)",
                         choices=VARIANTS)
    tanh_variant: str = param("add", "how the tanh term enters the proposed law (spec §5.5)", choices=TANH_VARIANTS)
    coriolis_arg: str = param("qr", "velocity in C(q, v_c) q_r_dot: q_r_dot or q_o_dot (spec §5.4)",
                              choices=CORIOLIS_ARGS)
    model_scale: float = param(1.0, "mass, inertia and friction factor of the nominal model (robustness tests)",
                               POSITIVE)


@dataclass(frozen=True)
class HybridControllerParams(Typed):
    """Everything the controller of one robot is built from (defaults: the A465 in the seed-000 task)."""

    robot: RobotParams = group(RobotParams(), "nominal geometry, masses and friction of the arm")
    motor: MotorParams = group(MotorParams(), "nominal motor constants (the drive inversion)")
    gains: HybridGains = group(HybridGains(), "controller gains")
    law: HybridLaw = group(HybridLaw(), "control law")
    task: CircleTaskParams = group(CircleTaskParams(), "the task: object, circle, squeeze")
    gravity_m_per_s2: float = gravity_param("gravity acceleration g0 of the nominal model")
    amp_mode: str = amp_mode_param()
    sample_time_s: float = param(0.009, "sample period T_s of the law: it samples its inputs and updates every "
                                        "T_s (its own clock, whatever the master's step)", POSITIVE)

    def kinematic_model(self) -> RobotModel:
        """The arm's model for the task's references (unscaled: only its kinematics are used)."""
        return robot_model(self.robot.label, self.robot, self.motor, self.gravity_m_per_s2)


class ScalarConstraint:
    """The projectors of one scalar constraint at q, and their derivatives along a joint velocity v (spec
    §3.8), as operators on 3-vectors of Python floats.

    With a = J_phi^T = J^T n [m/rad] and a_dot = Jdot(q, v)^T n [m/rad/s]:
    J_phi^+ = a / (a^T a) [rad/m], P = J_phi^+ J_phi, Q = I - P, and

        Pdot = (a_dot a^T + a a_dot^T) / (a^T a) - 2 (a^T a_dot) a a^T / (a^T a)^2,   Qdot = -Pdot,
        J_phi^+dot = a_dot / (a^T a) - 2 (a^T a_dot) a / (a^T a)^2.

    The controller applies Q and Qdot to vectors, so neither matrix is formed.
    """

    __slots__ = ("a", "a_dot", "aa", "pinv", "pinv_dot", "_c2")

    def __init__(self, a: list, a_dot: list):
        a0, a1, a2 = a
        b0, b1, b2 = a_dot
        aa = a0 * a0 + a1 * a1 + a2 * a2
        if not aa > 0.0:
            raise ValueError("the constraint Jacobian J_phi = n^T J is zero: the arm cannot move along the normal")
        c2 = 2.0 * (a0 * b0 + a1 * b1 + a2 * b2) / (aa * aa)          # 2 (a^T a_dot) / (a^T a)^2
        self.a, self.a_dot, self.aa, self._c2 = a, a_dot, aa, c2
        self.pinv = [a0 / aa, a1 / aa, a2 / aa]                               # J_phi^+
        self.pinv_dot = [b0 / aa - c2 * a0, b1 / aa - c2 * a1, b2 / aa - c2 * a2]   # J_phi^+dot

    @classmethod
    def of_jacobians(cls, jacobian, jacobian_dot, normal) -> "ScalarConstraint":
        """From J(q) and Jdot(q, v) (the world-frame translational rows, 9 floats each, row-major) and the unit
        normal n: a = J^T n, a_dot = Jdot^T n."""
        n0, n1, n2 = normal
        j00, j01, j02, j10, j11, j12, j20, j21, j22 = jacobian
        d00, d01, d02, d10, d11, d12, d20, d21, d22 = jacobian_dot
        return cls([n0 * j00 + n1 * j10 + n2 * j20, n0 * j01 + n1 * j11 + n2 * j21, n0 * j02 + n1 * j12 + n2 * j22],
                   [n0 * d00 + n1 * d10 + n2 * d20, n0 * d01 + n1 * d11 + n2 * d21, n0 * d02 + n1 * d12 + n2 * d22])

    def tangent(self, w) -> list:
        """Q w = w - J_phi^+ (a^T w)."""
        a0, a1, a2 = self.a
        p0, p1, p2 = self.pinv
        w0, w1, w2 = w
        s = a0 * w0 + a1 * w1 + a2 * w2
        return [w0 - p0 * s, w1 - p1 * s, w2 - p2 * s]

    def tangent_rate(self, w) -> list:
        """Qdot w = -Pdot w = -[(a_dot (a^T w) + a (a_dot^T w)) / (a^T a) - 2 (a^T a_dot)(a^T w) a / (a^T a)^2]."""
        a0, a1, a2 = self.a
        b0, b1, b2 = self.a_dot
        w0, w1, w2 = w
        aa, c2 = self.aa, self._c2
        s, sd = a0 * w0 + a1 * w1 + a2 * w2, b0 * w0 + b1 * w1 + b2 * w2
        return [-((b0 * s + a0 * sd) / aa - c2 * s * a0), -((b1 * s + a1 * sd) / aa - c2 * s * a1),
                -((b2 * s + a2 * sd) / aa - c2 * s * a2)]


class ControllerOutput(NamedTuple):
    """Everything one sample of the controller computes (world frame for Cartesian vectors). A named tuple,
    not a frozen dataclass: it is built once per sample and a frozen dataclass's constructor costs as much as
    the control law's arithmetic."""

    u_V: np.ndarray               # saturated amplifier command, held over the sample (3,)
    usat: np.ndarray              # True where the command was clipped (3,)
    tau_cmd_N_m: np.ndarray       # commanded joint torque before the drive inversion (3,)
    qrdd_rad_s2: np.ndarray       # nominal acceleration q_r_ddot, to the observer (3,)
    qr_dot_rad_s: np.ndarray      # nominal velocity q_r_dot (3,)
    s_o_rad_s: np.ndarray         # s_o = q_o_dot - q_r_dot (3,)
    x_m: np.ndarray               # tool tip FK(q) of the nominal model (3,)
    x_d_m: np.ndarray             # desired tool tip (3,)
    xd_dot_m_s: np.ndarray
    q_d_rad: np.ndarray
    qd_dot_rad_s: np.ndarray
    qd_ddot_rad_s2: np.ndarray
    lambda_d_N: float             # desired squeeze
    delta_lambda_N: float         # lambda_meas - lambda_d
    dF_N_s: float                 # force-error integral (controller state at t_k)
    delta_p_m: float              # phi(x) - p_d
    normal_force_cmd_N: float     # f_n: the normal force the feed-forward presses with

    def signals(self) -> dict[str, object]:
        """The outputs the controller's FMU and the reference record, keyed as
        :data:`foundation.signals.circle.CONTROLLER_OUTPUTS`."""
        return {"u": self.u_V, "qrdd": self.qrdd_rad_s2, "xd": self.x_d_m, "lambda_d": self.lambda_d_N,
                "dF": self.dF_N_s, "tau_cmd": self.tau_cmd_N_m, "usat": self.usat}


class HybridController:
    """Hybrid force/position controller of one robot.

    State layout (``get_state``): ``[dF (N s)]``, initially 0.

    Args:
        params: gains, law, nominal model (scaled by ``params.law.model_scale``), drive and task.
        task: the task shared with the other robots' controllers; built for this robot alone when omitted.
        name: the robot's name in ``task`` and in messages (default ``params.robot.label``, ``robot <index>``).
    """

    def __init__(self, params: HybridControllerParams, task: CircleTask | None = None, name: str | None = None):
        name = params.robot.label if name is None else name
        law = params.law
        self.name = name
        self.variant = law.variant
        self.tanh_variant = law.tanh_variant
        self.coriolis_arg = law.coriolis_arg
        self.model_scale = law.model_scale
        self.gains = params.gains
        self.model = RobotModel(RigidBodyParams.of(name, params.robot, params.motor, params.gravity_m_per_s2)
                                .scaled(self.model_scale))
        self.motors = Motors(params.motor, mode=params.amp_mode)
        self.task = task if task is not None else CircleTask(params.task, {name: params.kinematic_model()})
        self.face_point_m, self.face_normal = self.task.face(name)
        self.lambda_d_N = self.task.squeeze_force_N
        self.p_d_m = self.task.constraint_desired_m
        self._viscous = self.model.params.viscous_N_m_s_per_rad
        self.dF_N_s = 0.0
        # Python-float copies for the per-sample path (numpy's per-call overhead dominates on 3-vectors).
        self._normal_f = tuple(float(v) for v in self.face_normal)
        self._face_f = tuple(float(v) for v in self.face_point_m)
        self._viscous_f = tuple(float(v) for v in self._viscous)
        self._K_R_f = tuple(float(v) for v in self.gains.K_R_N_m_s_per_rad)
        self._mode_c = self.motors.mode == "C"
        mp = self.motors.p
        self._volts_per_N_m = mp.torque_per_amp_N_m_per_A * mp.amp_gain_A_per_V   # mode C: u = tau / this

    # --- the tanh variants ------------------------------------------------------------------------
    def _reference_force_integral(self, dF: float, dlambda: float) -> tuple[float, float]:
        """(F, F_dot) entering q_r_dot and q_r_ddot through xi."""
        if self.variant == "proposed" and self.tanh_variant == "reference":
            mu = self.gains.mu_T_per_N_s
            th = math.tanh(mu * dF)
            return th / mu, (1.0 - th * th) * dlambda
        return dF, dlambda

    def _normal_force_command(self, dF: float) -> float:
        """f_n of the feed-forward term -J_phi^T f_n [N]."""
        g = self.gains
        if self.variant == "baseline" or self.tanh_variant == "reference":
            return self.lambda_d_N - g.k_F_per_s * dF
        saturated = g.K_T_N * math.tanh(g.mu_T_per_N_s * dF)
        if self.tanh_variant == "add":
            return self.lambda_d_N - g.k_F_per_s * dF - saturated
        return self.lambda_d_N - saturated  # "replace"

    # --- one sample: the steps of spec §5.8 -------------------------------------------------------
    def outputs(self, t_s: float, q_rad: np.ndarray, lambda_meas_N: float, qhat_rad: np.ndarray,
                qhat_dot_rad_s: np.ndarray, qo_dot_rad_s: np.ndarray) -> ControllerOutput:
        """Command for the sample starting at ``t_s`` (pure: the state dF is not changed).

        Args:
            t_s: sample time [s].
            q_rad: encoder reading q_k (3,).
            lambda_meas_N: measured normal force lambda_k (> 0 squeezing).
            qhat_rad, qhat_dot_rad_s, qo_dot_rad_s: observer outputs at t_k (3,) each.
        """
        q, qo_dot = np.asarray(q_rad, float), np.asarray(qo_dot_rad_s, float)
        qo = qo_dot.tolist()
        # step 1: the references of §4
        x_d, xd_dot, xd_ddot, q_d, qd_dot, qd_ddot = self.task.robot_reference_floats(self.name, t_s)
        # steps 2-3 (the observer outputs are inputs): J_phi, J_phi^+, Q at q_k (§3.8); Delta p, Delta lambda (§5.1)
        x, constraint, delta_p = self._constraint_at(q, qo_dot)
        delta_lambda = float(lambda_meas_N) - self.lambda_d_N
        dF = self.dF_N_s
        # step 4: nominal reference (5.1), (5.5) and s_o (5.4)
        F, F_dot = self._reference_force_integral(dF, delta_lambda)
        qr_dot, qr_ddot = self._nominal_reference(
            constraint, delta_p, F, F_dot, q_d.tolist(), qd_dot, qd_ddot, np.asarray(qhat_rad, float).tolist(),
            np.asarray(qhat_dot_rad_s, float).tolist(), qo)
        s_o = [qo[0] - qr_dot[0], qo[1] - qr_dot[1], qo[2] - qr_dot[2]]
        qr_dot_arr, qr_ddot_arr = np.array(qr_dot), np.array(qr_ddot)
        # step 5: tau = H q_r_ddot + C q_r_dot + g + D q_r_dot - K_R s_o - J_phi^T f_n (5.6)/(5.7)
        rigid = self._rigid_body_terms(q, qo_dot, qr_dot_arr, qr_ddot_arr)
        visc, K_R, a, f_n = self._viscous_f, self._K_R_f, constraint.a, self._normal_force_command(dF)
        tau = [rigid[0] + visc[0] * qr_dot[0] - K_R[0] * s_o[0] - a[0] * f_n,
               rigid[1] + visc[1] * qr_dot[1] - K_R[1] * s_o[1] - a[1] * f_n,
               rigid[2] + visc[2] * qr_dot[2] - K_R[2] * s_o[2] - a[2] * f_n]
        # step 6: amplifier command (§2.1), saturated
        u, usat = self._command(tau, qhat_dot_rad_s)
        return ControllerOutput(
            u_V=u, usat=usat, tau_cmd_N_m=np.array(tau), qrdd_rad_s2=qr_ddot_arr, qr_dot_rad_s=qr_dot_arr,
            s_o_rad_s=np.array(s_o), x_m=np.array(x), x_d_m=np.array(x_d), xd_dot_m_s=np.array(xd_dot), q_d_rad=q_d,
            qd_dot_rad_s=np.array(qd_dot), qd_ddot_rad_s2=np.array(qd_ddot), lambda_d_N=self.lambda_d_N,
            delta_lambda_N=delta_lambda, dF_N_s=dF, delta_p_m=delta_p, normal_force_cmd_N=f_n)

    def _constraint_at(self, q: np.ndarray, qo_dot: np.ndarray) -> tuple[list, ScalarConstraint, float]:
        """(x = FK(q) [m], the constraint at q along q_o_dot, Delta p = phi(x) - p_d [m]).

        One kinematics pass of the nominal model gives x, J(q) and Jdot(q, q_o_dot), the measurable stand-in
        for Jdot(q, qdot) (§5.3); phi(x) = n^T (x - x_f) (§3.8).
        """
        model, data, frame = self.model.model, self.model.data, self.model.tip_frame
        pin.computeJointJacobiansTimeVariation(model, data, q, qo_dot)
        x = pin.updateFramePlacement(model, data, frame).translation.tolist()
        J = translational_rows(pin.getFrameJacobian(model, data, frame, LWA))
        J_dot = translational_rows(pin.getFrameJacobianTimeVariation(model, data, frame, LWA))
        (n0, n1, n2), (f0, f1, f2) = self._normal_f, self._face_f
        delta_p = (n0 * (x[0] - f0) + n1 * (x[1] - f1) + n2 * (x[2] - f2)) - self.p_d_m
        return x, ScalarConstraint.of_jacobians(J, J_dot, self._normal_f), delta_p

    def _nominal_reference(self, constraint: ScalarConstraint, delta_p: float, F: float, F_dot: float, q_d: list,
                           qd_dot: list, qd_ddot: list, qhat: list, qhat_dot: list, qo_dot: list) -> tuple[list, list]:
        """(q_r_dot [rad/s], q_r_ddot [rad/s^2]) of (5.1) and (5.5), with p_d constant (§3.8: pd_dot = pd_ddot = 0):

            q_r_dot  = Q a_t + J_phi^+ a_f,   a_t = qd_dot - Lambda (q_hat - q_d),   a_f = -beta dp + xi F
            q_r_ddot = Qdot a_t + Q w + J_phi^+dot a_f + J_phi^+ (-beta J_phi q_o_dot + xi F_dot),
                       w = qd_ddot - Lambda (q_hat_dot - qd_dot)
        """
        g = self.gains
        lam_q, beta, xi = g.Lambda_per_s, g.beta_per_s, g.xi_m_per_N_s2
        a_t = [qd_dot[0] - lam_q * (qhat[0] - q_d[0]), qd_dot[1] - lam_q * (qhat[1] - q_d[1]),
               qd_dot[2] - lam_q * (qhat[2] - q_d[2])]
        a_f = -beta * delta_p + xi * F
        w = [qd_ddot[0] - lam_q * (qhat_dot[0] - qd_dot[0]), qd_ddot[1] - lam_q * (qhat_dot[1] - qd_dot[1]),
             qd_ddot[2] - lam_q * (qhat_dot[2] - qd_dot[2])]
        a = constraint.a
        normal_acc = -beta * (a[0] * qo_dot[0] + a[1] * qo_dot[1] + a[2] * qo_dot[2]) + xi * F_dot   # J_phi q_o_dot
        p, p_dot = constraint.pinv, constraint.pinv_dot
        Q_at, Qdot_at, Q_w = constraint.tangent(a_t), constraint.tangent_rate(a_t), constraint.tangent(w)
        qr_dot = [Q_at[0] + p[0] * a_f, Q_at[1] + p[1] * a_f, Q_at[2] + p[2] * a_f]
        qr_ddot = [Qdot_at[0] + Q_w[0] + p_dot[0] * a_f + p[0] * normal_acc,
                   Qdot_at[1] + Q_w[1] + p_dot[1] * a_f + p[1] * normal_acc,
                   Qdot_at[2] + Q_w[2] + p_dot[2] * a_f + p[2] * normal_acc]
        return qr_dot, qr_ddot

    def _rigid_body_terms(self, q: np.ndarray, qo_dot: np.ndarray, qr_dot: np.ndarray,
                          qr_ddot: np.ndarray) -> list:
        """H(q) q_r_ddot + C(q, v_c) q_r_dot + g(q) [N m] of the nominal model, v_c = q_r_dot or q_o_dot (§5.4)."""
        if self.coriolis_arg == "qr":   # one RNEA pass
            return pin.rnea(self.model.model, self.model.data, q, qr_dot, qr_ddot).tolist()
        inertia_and_gravity = self.model.rnea(q, np.zeros(N_JOINTS), qr_ddot)   # H qrdd + g
        return (inertia_and_gravity + self.model.coriolis_matrix(q, qo_dot) @ qr_dot).tolist()

    def _command(self, tau: list, qhat_dot_rad_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(u [V] clipped to +-command_max_V, True where clipped) for the torque ``tau`` (§2.1)."""
        if self._mode_c:   # u = tau / (K_t K_a)
            k = self._volts_per_N_m
            u_raw = [tau[0] / k, tau[1] / k, tau[2] / k]
            u = self.motors.clip_command_floats(u_raw)
            return np.array(u), np.array([u[0] != u_raw[0], u[1] != u_raw[1], u[2] != u_raw[2]])
        u_raw_arr = self.motors.command_for_torque(np.array(tau), np.asarray(qhat_dot_rad_s, float))
        u_arr = self.motors.clip_command(u_raw_arr)
        return u_arr, u_arr != u_raw_arr

    def update(self, step_size_s: float, lambda_meas_N: float) -> None:
        """Advance the force-error integral over one sample: dF <- dF + h (lambda_k - lambda_d)."""
        self.dF_N_s += float(step_size_s) * (float(lambda_meas_N) - self.lambda_d_N)

    def get_state(self) -> np.ndarray:
        """``[dF (N s)]``."""
        return np.array([self.dF_N_s])

    def set_state(self, state: np.ndarray) -> None:
        s = np.asarray(state, float)
        if s.shape != (1,):
            raise ValueError(f"controller state must have shape (1,), got {s.shape}")
        self.dF_N_s = float(s[0])
