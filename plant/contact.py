"""The grasped box and its two compliant contacts (spec §3), a standalone model with its own state.

World frame W (z up). Contact i = 0 is the A465 side (sigma = -1), i = 1 the A255 side (sigma = +1).
Object: 3 translational DOF, m_o xdd_o = m_o g - F_c1 - F_c2 (3.1), where F_ci is the force **on tool tip
i** from the object. Contact point c_i = x_o + sigma_i L_g/2 e_x, outward normal n_i = sigma_i e_x,
penetration delta_i = n_i.(c_i - x_i) > 0 inside the face.

Normal force (3.2): lambda_i = max(0, k_n delta_i + b_n deltadot_i) while delta_i > 0, else 0.
Tangential force, position-driven stick form of (3.3): zeta_i = P_t (x_i - x_o) - a_i, with an anchor
a_i that moves only while the contact slides, adot_i = k_t |v_t,i| zeta_i / (mu lambda_i + eps_F), and
F_t,i = -k_t zeta_i - b_t zetadot_i. Without normal force the tangential spring is released
(adot_i = zeta_i / release_time) and carries no force.

State vector (15,): x_o (3) [m], v_o (3) [m/s], a_1 (3), a_2 (3) [m] (anchors; the x entries stay 0).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from .integrate import rk4_step, substep_count

SIGMA = np.array([-1.0, 1.0])          # contact side: A465 (robot index 1) then A255 (index 2)
E_X = np.array([1.0, 0.0, 0.0])
TANGENT = np.array([0.0, 1.0, 1.0])     # diagonal of P_t = I - n n^T for n = +-e_x
STATE_SIZE = 15


@dataclass(frozen=True)
class ContactParams:
    """Object and contact constants (SI)."""

    mass_kg: float
    grasp_length_m: float
    centre_initial_m: np.ndarray
    normal_stiffness_N_m: float
    normal_damping_N_s_m: float
    tangential_stiffness_N_m: float
    tangential_damping_N_s_m: float
    friction_coefficient: float
    friction_epsilon_N: float
    slip_ratio: float
    release_time_s: float
    gravity_m_s2: float
    squeeze_force_N: float

    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> "ContactParams":
        o = params["object"]
        return cls(
            mass_kg=o["mass_kg"], grasp_length_m=o["grasp_length_m"],
            centre_initial_m=np.array(o["centre_initial_m"], float),
            normal_stiffness_N_m=o["normal_stiffness_N_m"], normal_damping_N_s_m=o["normal_damping_N_s_m"],
            tangential_stiffness_N_m=o["tangential_stiffness_N_m"],
            tangential_damping_N_s_m=o["tangential_damping_N_s_m"],
            friction_coefficient=o["friction_coefficient"], friction_epsilon_N=o["friction_epsilon_N"],
            slip_ratio=o["slip_ratio"], release_time_s=o["release_time_s"],
            gravity_m_s2=params["cell"]["gravity_m_s2"], squeeze_force_N=params["task"]["squeeze_force_N"])

    @property
    def normals(self) -> np.ndarray:
        """Outward face normals n_i (2, 3), pointing towards robot i."""
        return SIGMA[:, None] * E_X


class ContactModel:
    """Equations of the object and both contacts; no state of its own (see :class:`ObjectContact`)."""

    def __init__(self, p: ContactParams):
        self.p = p
        self._half = 0.5 * p.grasp_length_m
        self._g = np.array([0.0, 0.0, -p.gravity_m_s2])

    def contact_points(self, x_o: np.ndarray) -> np.ndarray:
        """Contact points c_i on the object faces (2, 3) [m]."""
        c = np.tile(x_o, (2, 1))
        c[:, 0] += SIGMA * self._half
        return c

    def evaluate(self, state: np.ndarray, tips_x: np.ndarray, tips_v: np.ndarray):
        """Forces and state derivative for tool tips at ``tips_x`` (2, 3) [m] moving at ``tips_v`` [m/s].

        Returns:
            (dstate (15,), F_c (2, 3) force on each tool tip [N], lambda (2,) [N], delta (2,) [m],
            stick force magnitude |k_t zeta| (2,) [N])
        """
        p = self.p
        x_o, v_o = state[0:3], state[3:6]
        anchors = state[6:12].reshape(2, 3)
        # Normal direction (world x): delta_i = sigma_i (c_i - x_i)_x.
        c_x = x_o[0] + SIGMA * self._half
        delta = SIGMA * (c_x - tips_x[:, 0])
        delta_dot = SIGMA * (v_o[0] - tips_v[:, 0])
        lam = np.where(delta > 0.0,
                       np.maximum(0.0, p.normal_stiffness_N_m * delta + p.normal_damping_N_s_m * delta_dot), 0.0)
        # Tangential (y, z): position-driven stick deflection.
        rel_x = (tips_x - x_o) * TANGENT
        v_t = (tips_v - v_o) * TANGENT
        zeta = rel_x - anchors
        speed = np.sqrt((v_t * v_t).sum(axis=1))
        holding = lam > 0.0
        rate = np.where(holding, p.tangential_stiffness_N_m * speed / (p.friction_coefficient * lam
                                                                      + p.friction_epsilon_N),
                        1.0 / p.release_time_s)
        anchor_dot = rate[:, None] * zeta
        zeta_dot = v_t - anchor_dot
        F_t = np.where(holding[:, None],
                       -p.tangential_stiffness_N_m * zeta - p.tangential_damping_N_s_m * zeta_dot, 0.0)
        F_c = F_t
        F_c[:, 0] = lam * SIGMA
        acc = self._g - (F_c[0] + F_c[1]) / p.mass_kg
        dstate = np.empty(STATE_SIZE)
        dstate[0:3] = v_o
        dstate[3:6] = acc
        dstate[6:12] = anchor_dot.ravel()
        dstate[12:15] = 0.0
        stick = p.tangential_stiffness_N_m * np.sqrt((zeta * zeta).sum(axis=1))
        return dstate, F_c, lam, delta, stick

    def slip_flags(self, lam: np.ndarray, stick_force: np.ndarray) -> np.ndarray:
        """1 where the stick force exceeds ``slip_ratio`` of the Coulomb limit mu lambda (or no contact)."""
        limit = self.p.slip_ratio * self.p.friction_coefficient * lam
        return ((stick_force > limit) | (lam <= 0.0)).astype(float)

    def initial_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Grasp equilibrium of spec §3.6: object at rest at x_o0, preload lambda_d, weight shared equally.

        Returns:
            (object state (15,), tool-tip positions (2, 3) [m]) so that lambda_i = lambda_d and the
            tangential springs carry m_o g0 / 2 each.
        """
        p = self.p
        state = np.zeros(STATE_SIZE)
        state[0:3] = p.centre_initial_m
        delta0 = p.squeeze_force_N / p.normal_stiffness_N_m
        tips = self.contact_points(p.centre_initial_m) - delta0 * p.normals
        # zeta_i(0) = m g0 / (2 k_t) e_z so that F_t,i(0) = -m g0/2 e_z; P_t (x_i - x_o) = 0 at t = 0.
        zeta0 = p.mass_kg * p.gravity_m_s2 / (2.0 * p.tangential_stiffness_N_m)
        anchors = np.zeros((2, 3))
        anchors[:, 2] = -zeta0
        state[6:12] = anchors.ravel()
        return state, tips


class ObjectContact:
    """The object/contact block with its own state, stepped with the tool-tip motion as input.

    Inside a step from t_k the tool tips move as x_i(t_k) + v_i(t_k) (t - t_k) (``extrapolate=True``,
    exact for a tip moving at constant velocity) or stay at x_i(t_k) (zero-order hold). The integration is
    RK4 with steps of at most ``internal_step_s``.
    """

    def __init__(self, params: ContactParams, internal_step_s: float, extrapolate: bool = True):
        self.model = ContactModel(params)
        self.internal_step_s = internal_step_s
        self.extrapolate = extrapolate
        self.state, tips = self.model.initial_state()
        self.tips_x = tips
        self.tips_v = np.zeros((2, 3))

    def set_tips(self, tips_x: np.ndarray, tips_v: np.ndarray) -> None:
        self.tips_x = np.array(tips_x, float).reshape(2, 3)
        self.tips_v = np.array(tips_v, float).reshape(2, 3)

    def outputs(self):
        """(F_c (2,3) [N] on each tool tip, lambda (2,) [N], delta (2,) [m], slip (2,), x_o, v_o)."""
        _, F_c, lam, delta, stick = self.model.evaluate(self.state, self.tips_x, self.tips_v)
        return F_c, lam, delta, self.model.slip_flags(lam, stick), self.state[0:3].copy(), self.state[3:6].copy()

    def step(self, dt: float) -> None:
        """Advance the object state by ``dt`` [s] with the current tool-tip inputs."""
        n = substep_count(dt, self.internal_step_s, "object/contact")
        h = dt / n
        x0, v0 = self.tips_x, self.tips_v
        extrapolate = self.extrapolate

        def f(s: float, state: np.ndarray) -> np.ndarray:
            tips = x0 + v0 * s if extrapolate else x0
            return self.model.evaluate(state, tips, v0)[0]

        state = self.state
        for k in range(n):
            state = rk4_step(f, k * h, state, h)
        if not np.isfinite(state).all():
            raise FloatingPointError("object/contact state became non-finite")
        self.state = state
        if extrapolate:
            self.tips_x = x0 + v0 * dt

    def get_state(self) -> np.ndarray:
        return np.concatenate([self.state, self.tips_x.ravel(), self.tips_v.ravel()])

    def set_state(self, flat: np.ndarray) -> None:
        flat = np.asarray(flat, float)
        self.state = flat[:STATE_SIZE].copy()
        self.tips_x = flat[STATE_SIZE:STATE_SIZE + 6].reshape(2, 3).copy()
        self.tips_v = flat[STATE_SIZE + 6:STATE_SIZE + 12].reshape(2, 3).copy()
