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
from typing import Any, Mapping, NamedTuple

import numpy as np
import pinocchio as pin

from controller.trajectory import CircleTask
from plant.motor import MotorParams, Motors
from plant.robot import RobotModel, RobotParams

N_JOINTS = 3
VARIANTS = ("baseline", "proposed")
TANH_VARIANTS = ("add", "replace", "reference")
CORIOLIS_ARGS = ("qr", "qo")


@dataclass(frozen=True)
class HybridGains:
    """Controller gains of one robot (spec §5.6)."""

    Lambda_per_s: float           # lambda_q of Lambda = lambda_q I
    K_R_N_m_s_per_rad: np.ndarray   # diagonal of K_R, (3,)
    xi_m_per_N_s2: float
    beta_per_s: float
    k_F_per_s: float
    K_T_N: float                # proposed controller only
    mu_T_per_N_s: float

    @classmethod
    def from_params(cls, params: Mapping[str, Any], name: str) -> "HybridGains":
        g = params["robots"][name]["gains"]
        return cls(Lambda_per_s=float(g["Lambda_per_s"]), K_R_N_m_s_per_rad=np.array(g["K_R_N_m_s_per_rad"], float),
                   xi_m_per_N_s2=float(g["xi_m_per_N_s2"]), beta_per_s=float(g["beta_per_s"]), k_F_per_s=float(g["k_F_per_s"]),
                   K_T_N=float(g["K_T_N"]), mu_T_per_N_s=float(g["mu_T_per_N_s"]))


class ConstraintProjection(NamedTuple):
    """Projectors of one scalar constraint at q (spec §3.8); a = J_phi^T."""

    a: np.ndarray            # J_phi^T (3,) [m/rad]
    J_phi_pinv: np.ndarray   # J_phi^+ = a / (a^T a) (3,) [rad/m]
    P: np.ndarray            # J_phi^+ J_phi (3x3), normal-space projector
    Q: np.ndarray            # I - P (3x3), tangent-space projector (rank 2)


def constraint_projection(jacobian: np.ndarray, normal: np.ndarray) -> ConstraintProjection:
    """J_phi = n^T J and its projectors, for the plane constraint phi(x) = n^T (x - x_f)."""
    a = jacobian.T @ normal
    aa = float(a @ a)
    if not aa > 0.0:
        raise ValueError("the constraint Jacobian J_phi = n^T J is zero: the arm cannot move along the normal")
    J_phi_pinv = a / aa
    P = np.outer(J_phi_pinv, a)
    return ConstraintProjection(a, J_phi_pinv, P, np.eye(a.size) - P)


def projection_derivatives(a: np.ndarray, a_dot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(Pdot, J_phi^+dot) for a scalar constraint with a = J_phi^T and its time derivative a_dot (spec §3.8).

    Qdot = -Pdot.
    """
    aa = float(a @ a)
    a_adot = float(a @ a_dot)
    P_dot = (np.outer(a_dot, a) + np.outer(a, a_dot)) / aa - 2.0 * a_adot * np.outer(a, a) / aa ** 2
    J_phi_pinv_dot = a_dot / aa - 2.0 * a_adot * a / aa ** 2
    return P_dot, J_phi_pinv_dot


@dataclass(frozen=True)
class ControllerOutput:
    """Everything one sample of the controller computes (world frame for Cartesian vectors)."""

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


class HybridController:
    """Hybrid force/position controller of robot ``name`` (``"A465"`` or ``"A255"``).

    Reads from ``params``: the robot's gains, ``controller.variant``, ``controller.tanh_variant``,
    ``controller.coriolis_arg``, ``controller.model_scale`` (mass, inertia and friction factor of the
    nominal model), ``simulation.amp_mode`` and the task (§4).

    State layout (``get_state``): ``[dF (N s)]``, initially 0.

    Args:
        params: nested parameters from :func:`coopfmu.params.load`.
        name: robot name.
        task: the shared task description; built from ``params`` when omitted (pass one built from the
            same ``params`` to share it between the two controllers).
    """

    def __init__(self, params: Mapping[str, Any], name: str, task: CircleTask | None = None):
        if name not in params["robots"]:
            raise KeyError(f"unknown robot {name!r} (known: {sorted(params['robots'])})")
        ctrl = params["controller"]
        self.name = name
        self.variant = str(ctrl["variant"])
        self.tanh_variant = str(ctrl["tanh_variant"])
        self.coriolis_arg = str(ctrl["coriolis_arg"])
        self.model_scale = float(ctrl["model_scale"])
        for label, value, choices in (("variant", self.variant, VARIANTS),
                                      ("tanh_variant", self.tanh_variant, TANH_VARIANTS),
                                      ("coriolis_arg", self.coriolis_arg, CORIOLIS_ARGS)):
            if value not in choices:
                raise ValueError(f"controller.{label} = {value!r} is not one of {choices}")
        if not self.model_scale > 0.0:
            raise ValueError(f"controller.model_scale must be > 0, got {self.model_scale!r}")

        self.gains = HybridGains.from_params(params, name)
        self.model = RobotModel(RobotParams.from_params(params, name).scaled(self.model_scale))
        self.motors = Motors(MotorParams.from_params(params, name), mode=str(params["simulation"]["amp_mode"]))
        self.task = task if task is not None else CircleTask(params)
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
        self._u_max = float(mp.command_max_V)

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

    # --- one sample -----------------------------------------------------------------------------
    def outputs(self, t_s: float, q_rad: np.ndarray, lambda_meas_N: float, qhat_rad: np.ndarray,
                qhat_dot_rad_s: np.ndarray, qo_dot_rad_s: np.ndarray) -> ControllerOutput:
        """Command for the sample starting at ``t_s`` (pure: the state dF is not changed).

        Args:
            t_s: sample time [s].
            q_rad: encoder reading q_k (3,).
            lambda_meas_N: measured normal force lambda_k (> 0 squeezing).
            qhat_rad, qhat_dot_rad_s, qo_dot_rad_s: observer outputs at t_k (3,) each.
        """
        q = np.asarray(q_rad, float)
        qo_dot_arr = np.asarray(qo_dot_rad_s, float)
        qh0, qh1, qh2 = np.asarray(qhat_rad, float).tolist()
        qhd0, qhd1, qhd2 = np.asarray(qhat_dot_rad_s, float).tolist()
        qo0, qo1, qo2 = qo_dot_arr.tolist()
        g = self.gains
        lam_q, beta, xi = g.Lambda_per_s, g.beta_per_s, g.xi_m_per_N_s2
        x_d, xd_dot, xd_ddot, q_d, qd_dot, qd_ddot = self.task.robot_reference_floats(self.name, t_s)
        qd0, qd1, qd2 = q_d.tolist()
        qdd0, qdd1, qdd2 = qd_dot
        qddd0, qddd1, qddd2 = qd_ddot

        # One kinematics pass of the nominal model gives x = FK(q), J(q) and Jdot(q, q_o_dot).
        model, data, frame = self.model.model, self.model.data, self.model.tip_frame
        pin.computeJointJacobiansTimeVariation(model, data, q, qo_dot_arr)
        x = pin.updateFramePlacement(model, data, frame).translation.tolist()
        J = pin.getFrameJacobian(model, data, frame, pin.LOCAL_WORLD_ALIGNED).tolist()
        Jd = pin.getFrameJacobianTimeVariation(model, data, frame, pin.LOCAL_WORLD_ALIGNED).tolist()
        n0, n1, n2 = self._normal_f
        # a = J_phi^T = J^T n and a_dot = Jdot^T n (spec §3.8)
        a0, a1, a2 = (n0 * J[0][0] + n1 * J[1][0] + n2 * J[2][0], n0 * J[0][1] + n1 * J[1][1] + n2 * J[2][1],
                      n0 * J[0][2] + n1 * J[1][2] + n2 * J[2][2])
        b0, b1, b2 = (n0 * Jd[0][0] + n1 * Jd[1][0] + n2 * Jd[2][0], n0 * Jd[0][1] + n1 * Jd[1][1] + n2 * Jd[2][1],
                      n0 * Jd[0][2] + n1 * Jd[1][2] + n2 * Jd[2][2])
        aa = a0 * a0 + a1 * a1 + a2 * a2
        if not aa > 0.0:
            raise ValueError("the constraint Jacobian J_phi = n^T J is zero: the arm cannot move along the normal")
        p0, p1, p2 = a0 / aa, a1 / aa, a2 / aa                      # J_phi^+ = a / (a^T a)
        ab = a0 * b0 + a1 * b1 + a2 * b2
        c2 = 2.0 * ab / (aa * aa)
        pd0, pd1, pd2 = b0 / aa - c2 * a0, b1 / aa - c2 * a1, b2 / aa - c2 * a2   # J_phi^+dot

        f0, f1, f2 = self._face_f
        delta_p = (n0 * (x[0] - f0) + n1 * (x[1] - f1) + n2 * (x[2] - f2)) - self.p_d_m
        delta_lambda = float(lambda_meas_N) - self.lambda_d_N
        dF = self.dF_N_s
        F, F_dot = self._reference_force_integral(dF, delta_lambda)
        # p_d is constant (spec §3.8), so pd_dot = pd_ddot = 0.
        at0, at1, at2 = qdd0 - lam_q * (qh0 - qd0), qdd1 - lam_q * (qh1 - qd1), qdd2 - lam_q * (qh2 - qd2)
        a_f = -beta * delta_p + xi * F
        # Q w = w - J_phi^+ (a^T w); Qdot w = -Pdot w with
        # Pdot w = (a_dot (a^T w) + a (a_dot^T w)) / aa - 2 (a^T a_dot)(a^T w) a / aa^2 (spec §3.8).
        a_at = a0 * at0 + a1 * at1 + a2 * at2
        b_at = b0 * at0 + b1 * at1 + b2 * at2
        w0, w1, w2 = (qddd0 - lam_q * (qhd0 - qdd0), qddd1 - lam_q * (qhd1 - qdd1), qddd2 - lam_q * (qhd2 - qdd2))
        a_w = a0 * w0 + a1 * w1 + a2 * w2
        normal_acc = -beta * (a0 * qo0 + a1 * qo1 + a2 * qo2) + xi * F_dot
        qr_dot = [at0 - p0 * a_at + p0 * a_f, at1 - p1 * a_at + p1 * a_f, at2 - p2 * a_at + p2 * a_f]
        qr_ddot = [-((b0 * a_at + a0 * b_at) / aa - c2 * a_at * a0) + (w0 - p0 * a_w) + pd0 * a_f + p0 * normal_acc,
                   -((b1 * a_at + a1 * b_at) / aa - c2 * a_at * a1) + (w1 - p1 * a_w) + pd1 * a_f + p1 * normal_acc,
                   -((b2 * a_at + a2 * b_at) / aa - c2 * a_at * a2) + (w2 - p2 * a_w) + pd2 * a_f + p2 * normal_acc]
        s_o = [qo0 - qr_dot[0], qo1 - qr_dot[1], qo2 - qr_dot[2]]
        qr_dot_arr, qr_ddot_arr = np.array(qr_dot), np.array(qr_ddot)

        if self.coriolis_arg == "qr":
            dynamics = pin.rnea(model, data, q, qr_dot_arr, qr_ddot_arr).tolist()  # H qrdd + C(q, qr_dot) qr_dot + g
        else:
            dynamics = (self.model.rnea(q, np.zeros(N_JOINTS), qr_ddot_arr)
                        + self.model.coriolis_matrix(q, qo_dot_arr) @ qr_dot_arr).tolist()
        f_n = self._normal_force_command(dF)
        visc, K_R = self._viscous_f, self._K_R_f
        tau = [dynamics[0] + visc[0] * qr_dot[0] - K_R[0] * s_o[0] - a0 * f_n,
               dynamics[1] + visc[1] * qr_dot[1] - K_R[1] * s_o[1] - a1 * f_n,
               dynamics[2] + visc[2] * qr_dot[2] - K_R[2] * s_o[2] - a2 * f_n]
        tau_arr = np.array(tau)

        if self._mode_c:
            k, u_max = self._volts_per_N_m, self._u_max
            u_raw = [tau[0] / k, tau[1] / k, tau[2] / k]
            u_l = [-u_max if v < -u_max else (u_max if v > u_max else v) for v in u_raw]   # np.clip semantics
            u = np.array(u_l)
            usat = np.array([a != b for a, b in zip(u_l, u_raw)])
        else:
            u_raw_arr = self.motors.command_for_torque(tau_arr, np.asarray(qhat_dot_rad_s, float))
            u = self.motors.clip_command(u_raw_arr)
            usat = u != u_raw_arr
        return ControllerOutput(
            u_V=u, usat=usat, tau_cmd_N_m=tau_arr, qrdd_rad_s2=qr_ddot_arr, qr_dot_rad_s=qr_dot_arr,
            s_o_rad_s=np.array(s_o), x_m=np.array(x), x_d_m=np.array(x_d), xd_dot_m_s=np.array(xd_dot), q_d_rad=q_d,
            qd_dot_rad_s=np.array(qd_dot), qd_ddot_rad_s2=np.array(qd_ddot), lambda_d_N=self.lambda_d_N,
            delta_lambda_N=delta_lambda, dF_N_s=dF, delta_p_m=delta_p, normal_force_cmd_N=f_n)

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
