"""Discrete velocity observer of one robot (spec §5.2, §5.8 step 7), for joint-position-only feedback.

Continuous observer (Arteaga-Kelly form), per joint, with the observation error z = q - q_hat:

    d/dt q_hat = w + (Lambda_z + k_d) z,     d/dt w = qrdd + k_d Lambda_z z

Outputs: the velocity estimate q_hat_dot = w + (Lambda_z + k_d) z and the control velocity
q_o_dot = q_hat_dot - Lambda_z z = w + k_d z.

Discretization: over one sample of length h the innovation z_k and qrdd_k are held (zero-order hold)
and (q_hat, w) is advanced exactly, x_{k+1} = Phi x_k + Gamma [z_k, qrdd_k]^T with

    Phi = [[1, h], [0, 1]],
    Gamma = [[h (Lambda_z + k_d) + h^2/2 k_d Lambda_z, h^2/2], [h k_d Lambda_z, h]].

Holding the innovation, not q itself, is what makes ramps and parabolas exact when qrdd equals the true
acceleration (spec §5.8: holding q biases the estimate by about (Lambda_z + k_d) h / 2).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from foundation.typed import POSITIVE, Typed, param
from plant.robot import MID_RANGE_POSE_RAD

N_JOINTS = 3


@dataclass(frozen=True)
class ObserverParams(Typed):
    """The velocity observer of one arm: its gains (defaults: the A465's G-nominal), its sample time and its
    initial estimate."""

    Lambda_z_per_s: float = param(20.0, "observer gain Lambda_z (pole -Lambda_z of the error dynamics)", POSITIVE)
    k_d_per_s: float = param(80.0, "observer gain k_d (pole -k_d)", POSITIVE)
    sample_time_s: float = param(0.009, "sample time h the observer is discretized for", POSITIVE)
    qhat_start_rad: tuple[float, float, float] = param(MID_RANGE_POSE_RAD, "initial estimate q_hat(0) (= q(0))")


def zoh_matrices(Lambda_z_per_s: float, k_d_per_s: float, step_size_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(Phi, Gamma) of the held-innovation ZOH step for one joint, state (q_hat, w), input (z, qrdd)."""
    h = step_size_s
    Phi = np.array([[1.0, h], [0.0, 1.0]])
    Gamma = np.array([[h * (Lambda_z_per_s + k_d_per_s) + 0.5 * h * h * k_d_per_s * Lambda_z_per_s, 0.5 * h * h],
                      [h * k_d_per_s * Lambda_z_per_s, h]])
    return Phi, Gamma


class VelocityObserver:
    """Observer of the three joint velocities of one robot.

    State layout (``get_state``): ``[q_hat_1..3 (rad), w_1..3 (rad/s)]``; initially q_hat = q0, w = 0.

    Args:
        params: gains, sample time h and initial estimate q_hat(0) (the first encoder reading).
    """

    def __init__(self, params: ObserverParams):
        self.Lambda_z_per_s = params.Lambda_z_per_s
        self.k_d_per_s = params.k_d_per_s
        self.step_size_s = params.sample_time_s
        self._Phi, self._Gamma = zoh_matrices(self.Lambda_z_per_s, self.k_d_per_s, self.step_size_s)
        # The same coefficients as Python floats for the per-sample update.
        self._coefficients = tuple(float(c) for c in (*self._Phi.ravel(), *self._Gamma.ravel()))
        self._gain_hat = self.Lambda_z_per_s + self.k_d_per_s
        self.q_hat_rad = np.array(params.qhat_start_rad, float)
        self.w_rad_s = np.zeros(N_JOINTS)

    @staticmethod
    def _joint_vector(value: np.ndarray, label: str) -> np.ndarray:
        v = np.asarray(value, float)
        if v.shape != (N_JOINTS,):
            raise ValueError(f"{label} must have shape ({N_JOINTS},), got {v.shape}")
        return v

    def outputs(self, q_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q_hat [rad], q_hat_dot [rad/s], q_o_dot [rad/s]) from the state and the current reading q.

        Pure: does not change the state. On Python floats per joint (numpy's per-call overhead dominates on
        3-vectors): z = q - q_hat, q_hat_dot = w + (Lambda_z + k_d) z, q_o_dot = w + k_d z.
        """
        q0, q1, q2 = self._joint_vector(q_rad, "q").tolist()
        (h0, h1, h2), (w0, w1, w2) = self.q_hat_rad.tolist(), self.w_rad_s.tolist()
        z0, z1, z2 = q0 - h0, q1 - h1, q2 - h2
        g, kd = self._gain_hat, self.k_d_per_s
        return (self.q_hat_rad.copy(), np.array([w0 + g * z0, w1 + g * z1, w2 + g * z2]),
                np.array([w0 + kd * z0, w1 + kd * z1, w2 + kd * z2]))

    def update(self, q_rad: np.ndarray, qrdd_rad_s2: np.ndarray) -> None:
        """Advance one sample, holding z_k = q_k - q_hat_k and qrdd_k over it: x_{k+1} = Phi x_k + Gamma [z_k, qrdd_k]^T
        per joint, on Python floats."""
        q0, q1, q2 = self._joint_vector(q_rad, "q").tolist()
        r0, r1, r2 = self._joint_vector(qrdd_rad_s2, "qrdd").tolist()
        p11, p12, p21, p22, g11, g12, g21, g22 = self._coefficients
        (h0, h1, h2), (w0, w1, w2) = self.q_hat_rad.tolist(), self.w_rad_s.tolist()
        z0, z1, z2 = q0 - h0, q1 - h1, q2 - h2
        self.q_hat_rad = np.array([p11 * h0 + p12 * w0 + g11 * z0 + g12 * r0, p11 * h1 + p12 * w1 + g11 * z1 + g12 * r1,
                                   p11 * h2 + p12 * w2 + g11 * z2 + g12 * r2])
        self.w_rad_s = np.array([p21 * h0 + p22 * w0 + g21 * z0 + g22 * r0, p21 * h1 + p22 * w1 + g21 * z1 + g22 * r1,
                                 p21 * h2 + p22 * w2 + g21 * z2 + g22 * r2])

    def get_state(self) -> np.ndarray:
        """``[q_hat (3), w (3)]`` as a flat float vector (a copy)."""
        return np.concatenate([self.q_hat_rad, self.w_rad_s])

    def set_state(self, state: np.ndarray) -> None:
        """Restore a vector from :meth:`get_state`."""
        s = np.asarray(state, float)
        if s.shape != (2 * N_JOINTS,):
            raise ValueError(f"observer state must have shape ({2 * N_JOINTS},), got {s.shape}")
        self.q_hat_rad = s[:N_JOINTS].copy()
        self.w_rad_s = s[N_JOINTS:].copy()
