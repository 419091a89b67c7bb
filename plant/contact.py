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

Two bounds keep the model well posed where (3.3) becomes infinitely stiff (a contact that slides while
its normal force vanishes: the anchor rate k_t |v_t| / (mu lambda + eps_F) grows without bound): the
anchor rate is at most ``max_bristle_rate_per_s`` (the bristles cannot relax faster than that), and the
tangential force never exceeds the Coulomb limit mu lambda. Neither bound acts while the contact sticks
or slides at a normal force far from zero (the circle task: rate < 100 1/s, |F_t| ~ 2 N < mu lambda = 5 N).

State vector (12,): x_o (3) [m], v_o (3) [m/s], a_1 (3), a_2 (3) [m] (anchors; the x entries stay 0).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from foundation.typed import NON_NEGATIVE, POSITIVE, Range, Typed, group, param

from .integrate import float_list, rk4_step_floats, substep_count
from .robot import gravity_param
from .sensors import ForceSensor, ForceSensorParams

SIGMA = np.array([-1.0, 1.0])          # contact side: A465 (robot index 1) then A255 (index 2)
E_X = np.array([1.0, 0.0, 0.0])
STATE_SIZE = 12


@dataclass(frozen=True)
class ContactParams(Typed):
    """Object and contact constants (SI); defaults: the 0.4 kg box of the circle task (spec §3)."""

    mass_kg: float = param(0.400, "object mass m_o", POSITIVE)
    grasp_length_m: float = param(0.311, "L_g, distance between the two grasped end faces", POSITIVE)
    centre_initial_m: tuple[float, float, float] = param((0.6555, 0.0, 0.400), "object centre x_o0 at t = 0, "
                                                         "world frame (the grasp axis is world x)")
    normal_stiffness_N_per_m: float = param(2.0e4, "contact normal stiffness k_n", NON_NEGATIVE)
    normal_damping_N_s_per_m: float = param(60.0, "contact normal damping b_n", NON_NEGATIVE)
    tangential_stiffness_N_per_m: float = param(2.0e4, "contact tangential stiffness k_t", NON_NEGATIVE)
    tangential_damping_N_s_per_m: float = param(60.0, "contact tangential damping b_t", NON_NEGATIVE)
    friction_coefficient: float = param(0.5, "Coulomb friction coefficient mu", NON_NEGATIVE)
    friction_epsilon_N: float = param(1.0e-3, "eps_F of the stick-slip anchor rate (keeps it finite at lambda = 0)",
                                      NON_NEGATIVE)
    slip_ratio: float = param(0.95, "slip flag when |k_t zeta| > slip_ratio mu lambda",
                              Range(0.0, 1.0, low_open=True))
    release_time_s: float = param(0.002, "time constant of the tangential spring's release once lambda = 0",
                                  POSITIVE)
    max_bristle_rate_per_s: float = param(1000.0, "upper bound of the stick-slip anchor rate "
                                                  "k_t |v_t| / (mu lambda + eps_F)", POSITIVE)
    gravity_m_per_s2: float = gravity_param()
    squeeze_force_N: float = param(10.0, "lambda_d: the squeeze the object is held with at t = 0 (grasp "
                                         "equilibrium)", NON_NEGATIVE)

    @property
    def normals(self) -> np.ndarray:
        """Outward face normals n_i (2, 3), pointing towards robot i."""
        return SIGMA[:, None] * E_X


@dataclass(frozen=True)
class ObjectContactParams(Typed):
    """Everything the object/contact block is built from: the object, its integration and both force sensors
    (sensor i on the side of robot index i)."""

    object: ContactParams = group(ContactParams(), "the object and its two contacts")
    internal_step_s: float = param(0.001, "largest RK4 step inside a communication step", POSITIVE)
    extrapolate_inputs: bool = param(True, "move the tool tips linearly inside a step (true) or hold them (false)")
    sensor1: ForceSensorParams = group(ForceSensorParams(seed=1), "force sensor of contact 1 (A465 side)")
    sensor2: ForceSensorParams = group(ForceSensorParams(seed=2), "force sensor of contact 2 (A255 side)")


def _one_contact_law(kn: float, bn: float, kt: float, bt: float, mu: float, eps: float, half: float,
                     release_rate: float, max_rate: float):
    """The law of one contact (spec §3.2-§3.4) on Python floats, with the contact constants bound: k_n, b_n
    [N/m, N s/m], k_t, b_t, mu, eps_F [N], L_g/2 [m], 1/release_time [1/s] and max_bristle_rate [1/s].

    The constants are bound in a closure because this is the innermost call of every simulation with the
    object: reading them from the instance costs about a tenth of the call.
    """

    def one_contact(sigma: float, xo: float, yo: float, zo: float, vxo: float, vyo: float, vzo: float,
                    tip, ay: float, az: float) -> tuple:
        """One contact on Python floats (the same law for both; spec §3.2-§3.4).

        Args:
            sigma: the side sigma_i (-1 A465, +1 A255), so n_i = sigma_i e_x and P_t,i keeps y and z.
            xo .. vzo: object centre x_o [m] and velocity v_o [m/s], world frame.
            tip: tool tip x_i [m] and velocity v_i [m/s], 6 floats (x, y, z, vx, vy, vz).
            ay, az: the tangential anchor a_i [m] (its x entry is 0).

        Returns:
            (F_c,i [N] on the tool tip as a list of 3, lambda_i [N], delta_i [m], adot_i y, z [m/s],
            zeta_i y, z [m])
        """
        x, y, z, vx, vy, vz = tip
        # §3.2: delta_i = n_i^T (c_i - x_i) with c_i = x_o + sigma_i L_g/2 e_x; deltadot_i = n_i^T (v_o - v_i)
        delta = sigma * (xo + sigma * half - x)
        delta_rate = sigma * (vxo - vx)
        # (3.2): unilateral spring-damper; the clip at zero stops the damper from pulling
        lam = kn * delta + bn * delta_rate if delta > 0.0 else 0.0
        if lam < 0.0:
            lam = 0.0
        # §3.4, position-driven form: zeta_i = P_t (x_i - x_o) - a_i, v_t,i = P_t (v_i - v_o)
        zeta_y, zeta_z = (y - yo) - ay, (z - zo) - az
        vt_y, vt_z = vy - vyo, vz - vzo
        if lam > 0.0:
            # adot_i = k_t |v_t,i| zeta_i / (mu lambda_i + eps_F), at most max_bristle_rate_per_s
            rate = kt * math.sqrt(vt_y * vt_y + vt_z * vt_z) / (mu * lam + eps)
            if rate > max_rate:
                rate = max_rate
            ad_y, ad_z = rate * zeta_y, rate * zeta_z
            # (3.3): F_t,i = -k_t zeta_i - b_t zetadot_i, zetadot_i = v_t,i - adot_i
            ft_y = -kt * zeta_y - bt * (vt_y - ad_y)
            ft_z = -kt * zeta_z - bt * (vt_z - ad_z)
            ft, limit = math.sqrt(ft_y * ft_y + ft_z * ft_z), mu * lam
            if ft > limit:  # Coulomb: the tangential force cannot exceed mu lambda
                ft_y, ft_z = ft_y * (limit / ft), ft_z * (limit / ft)
        else:   # no normal force: the tangential spring is released and carries no force
            ad_y, ad_z = release_rate * zeta_y, release_rate * zeta_z
            ft_y = ft_z = 0.0
        # F_c,i = lambda_i n_i + F_t,i
        return [sigma * lam, ft_y, ft_z], lam, delta, ad_y, ad_z, zeta_y, zeta_z

    return one_contact


class ContactModel:
    """Equations of the object and both contacts; no state of its own (see :class:`ObjectContact`)."""

    def __init__(self, p: ContactParams):
        self.p = p
        self._half = 0.5 * p.grasp_length_m
        self._g0 = float(p.gravity_m_per_s2)
        self._inv_m = 1.0 / p.mass_kg
        self._contact_floats = _one_contact_law(*(float(v) for v in (
            p.normal_stiffness_N_per_m, p.normal_damping_N_s_per_m, p.tangential_stiffness_N_per_m,
            p.tangential_damping_N_s_per_m, p.friction_coefficient, p.friction_epsilon_N, self._half,
            1.0 / p.release_time_s, p.max_bristle_rate_per_s)))

    def contact_points(self, x_o: np.ndarray) -> np.ndarray:
        """Contact points c_i on the object faces (2, 3) [m]."""
        c = np.tile(x_o, (2, 1))
        c[:, 0] += SIGMA * self._half
        return c

    def evaluate(self, state: np.ndarray, tips_x: np.ndarray, tips_v: np.ndarray):
        """Forces and state derivative for tool tips at ``tips_x`` (2, 3) [m] moving at ``tips_v`` [m/s].

        Returns:
            (dstate (12,), F_c (2, 3) force on each tool tip [N], lambda (2,) [N], delta (2,) [m],
            stick force magnitude |k_t zeta| (2,) [N])
        """
        dstate, F, lam, delta, stick = self.evaluate_floats(
            np.asarray(state, float).tolist(), np.asarray(tips_x, float).reshape(6).tolist(),
            np.asarray(tips_v, float).reshape(6).tolist())
        return (np.array(dstate), np.array(F).reshape(2, 3), np.array(lam), np.array(delta), np.array(stick))

    def evaluate_floats(self, state: list, tips_x: list, tips_v: list):
        """:meth:`evaluate` on Python floats (the arrays are tiny, so numpy's per-call overhead would dominate).

        Args:
            state: the 12 state values (list of floats).
            tips_x, tips_v: tool-tip positions and velocities, 6 floats each (tip 1 x, y, z, tip 2 x, y, z).

        Returns:
            (dstate: list of 12, F_c: list of 6 (tip 1 then tip 2), lambda: (2,), delta: (2,), |k_t zeta|: (2,))
            as Python floats.
        """
        dstate, (F1, l1, d1, _, _, zy1, zz1), (F2, l2, d2, _, _, zy2, zz2) = self.derivative_floats(
            state, tips_x[0:3] + tips_v[0:3], tips_x[3:6] + tips_v[3:6])
        kt = self.p.tangential_stiffness_N_per_m
        return (dstate, F1 + F2, (l1, l2), (d1, d2),
                (kt * math.sqrt(zy1 * zy1 + zz1 * zz1), kt * math.sqrt(zy2 * zy2 + zz2 * zz2)))

    def derivative_floats(self, state: list, tip1: list, tip2: list) -> tuple[list, tuple, tuple]:
        """The object's state derivative and both contacts on Python floats: the innermost loop of every
        simulation with the object.

        Args:
            state: the 12 state values (list of floats).
            tip1, tip2: tool tip i's position [m] and velocity [m/s], 6 floats each (x, y, z, vx, vy, vz).

        Returns:
            (dstate: list of 12, contact 1, contact 2), contact i as the law gives it: (F_c,i [N] on tool tip i
            as a list of 3, lambda_i [N], delta_i [m], adot_i y, z [m/s], zeta_i y, z [m]).
        """
        xo, yo, zo, vxo, vyo, vzo, _, ay1, az1, _, ay2, az2 = state
        contact = self._contact_floats
        c1 = (fx1, fy1, fz1), _, _, ady1, adz1, _, _ = contact(-1.0, xo, yo, zo, vxo, vyo, vzo, tip1, ay1, az1)
        c2 = (fx2, fy2, fz2), _, _, ady2, adz2, _, _ = contact(1.0, xo, yo, zo, vxo, vyo, vzo, tip2, ay2, az2)
        # (3.1): xdd_o = g - (F_c1 + F_c2) / m_o, with g = -g0 e_z
        inv_m = self._inv_m
        dstate = [vxo, vyo, vzo,
                  -(fx1 + fx2) * inv_m, -(fy1 + fy2) * inv_m, -self._g0 - (fz1 + fz2) * inv_m,
                  0.0, ady1, adz1, 0.0, ady2, adz2]
        return dstate, c1, c2

    def slip_flags(self, lam: np.ndarray, stick_force: np.ndarray) -> np.ndarray:
        """:meth:`slip_flag` of each contact: lambda [N] and stick force [N] of shape (2,) -> flags (2,)."""
        return np.array([self.slip_flag(float(l_i), float(s_i)) for l_i, s_i in zip(lam, stick_force)])

    def slip_flag(self, lam: float, stick_force: float) -> float:
        """1 where the stick force [N] exceeds ``slip_ratio`` of the Coulomb limit mu lambda (or no contact)."""
        return 1.0 if (stick_force > self.p.slip_ratio * self.p.friction_coefficient * lam or lam <= 0.0) else 0.0

    def initial_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Grasp equilibrium of spec §3.6: object at rest at x_o0, preload lambda_d, weight shared equally.

        Returns:
            (object state (12,), tool-tip positions (2, 3) [m]) so that lambda_i = lambda_d and the
            tangential springs carry m_o g0 / 2 each.
        """
        p = self.p
        state = np.zeros(STATE_SIZE)
        state[0:3] = p.centre_initial_m
        delta0 = p.squeeze_force_N / p.normal_stiffness_N_per_m
        tips = self.contact_points(p.centre_initial_m) - delta0 * p.normals
        # zeta_i(0) = m g0 / (2 k_t) e_z so that F_t,i(0) = -m g0/2 e_z; P_t (x_i - x_o) = 0 at t = 0.
        zeta0 = p.mass_kg * p.gravity_m_per_s2 / (2.0 * p.tangential_stiffness_N_per_m)
        anchors = np.zeros((2, 3))
        anchors[:, 2] = -zeta0
        state[6:12] = anchors.ravel()
        return state, tips


def output_row(F_c: list, sensed_N: Sequence[float], delta_m: Sequence[float], slip: Sequence[float],
               object_state: list) -> list:
    """The object/contact outputs as one list (the contact block's and the reference's): for contact 1, then 2, the
    force on its tool tip (3 of ``F_c``'s 6, world frame), the sensed normal force, the penetration and the slip flag;
    then the object centre and velocity (``object_state``'s 6 floats)."""
    return [*F_c[0:3], sensed_N[0], delta_m[0], slip[0], *F_c[3:6], sensed_N[1], delta_m[1], slip[1], *object_state]


class ObjectContact:
    """The object/contact block with its own state, stepped with the tool-tip motion as input.

    Inside a step from t_k the tool tips move as x_i(t_k) + v_i(t_k) (t - t_k) (``extrapolate=True``,
    exact for a tip moving at constant velocity) or stay at x_i(t_k) (zero-order hold). The integration is
    RK4 with steps of at most ``internal_step_s``.
    """

    @classmethod
    def of(cls, params: ObjectContactParams) -> "ObjectContact":
        """The block with its force sensors, from its typed parameters."""
        return cls(params.object, params.internal_step_s, extrapolate=params.extrapolate_inputs,
                   force_sensors=[ForceSensor.of(params.sensor1), ForceSensor.of(params.sensor2)])

    def __init__(self, params: ContactParams, internal_step_s: float, extrapolate: bool = True,
                 force_sensors: "list[ForceSensor] | None" = None):
        self.model = ContactModel(params)
        self.internal_step_s = internal_step_s
        self.extrapolate = extrapolate
        self.state, tips = self.model.initial_state()
        # both tool tips' positions [m] and velocities [m/s] as 6 floats each, tip 1 first: read at every stage
        self._tips_x, self._tips_v = tips.reshape(6).tolist(), [0.0] * 6
        self.force_sensors = force_sensors

    @property
    def tips_x(self) -> np.ndarray:
        """Both tool tips' positions [m] (2, 3), world frame, as the block holds them (a copy)."""
        return np.array(self._tips_x).reshape(2, 3)

    @property
    def tips_v(self) -> np.ndarray:
        """Both tool tips' velocities [m/s] (2, 3), world frame (a copy)."""
        return np.array(self._tips_v).reshape(2, 3)

    def set_tips(self, tips_x: np.ndarray | Sequence[float], tips_v: np.ndarray | Sequence[float]) -> None:
        """Both tool tips' positions [m] and velocities [m/s], each as 2 x 3 or 6 values, tip 1 first."""
        self._tips_x, self._tips_v = float_list(tips_x, 6), float_list(tips_v, 6)

    def output_row(self) -> list[float]:
        """The outputs as 18 Python floats (an FMU reads them at every exchange): for contact 1, then contact 2, the
        force F_c,i on tool tip i [N] (3, world frame), the normal force lambda_i as its sensor reads it [N], the
        penetration delta_i [m] and the slip flag; then the object centre x_o [m] and velocity v_o [m/s] (3 each)."""
        model, state = self.model, self.state.tolist()
        _, F_c, lam, delta, stick = model.evaluate_floats(state, self._tips_x, self._tips_v)
        sensors = self.force_sensors
        sensed = lam if sensors is None else [s.read(v) for s, v in zip(sensors, lam)]
        return output_row(F_c, sensed, delta, [model.slip_flag(v, f) for v, f in zip(lam, stick)], state[0:6])

    def outputs(self):
        """:meth:`output_row` as (F_c (2,3) [N] on each tool tip, sensed lambda (2,) [N], delta (2,) [m], slip (2,),
        x_o (3,) [m], v_o (3,) [m/s])."""
        row = self.output_row()
        contacts = np.array(row[0:12]).reshape(2, 6)
        return (contacts[:, 0:3].copy(), contacts[:, 3].copy(), contacts[:, 4].copy(), contacts[:, 5].copy(),
                np.array(row[12:15]), np.array(row[15:18]))

    def step(self, dt: float) -> None:
        """Advance the object state by ``dt`` [s] with the current tool-tip inputs."""
        n = substep_count(dt, self.internal_step_s, "object/contact")
        h = dt / n
        extrapolate = self.extrapolate
        x1, y1, z1, x2, y2, z2 = self._tips_x
        u1, v1, w1, u2, v2, w2 = self._tips_v
        derivative = self.model.derivative_floats
        held1, held2 = [x1, y1, z1, u1, v1, w1], [x2, y2, z2, u2, v2, w2]

        if extrapolate:
            def f(s: float, state: list) -> list:   # x_i(t_k) + v_i(t_k) s
                return derivative(state, [x1 + u1 * s, y1 + v1 * s, z1 + w1 * s, u1, v1, w1],
                                  [x2 + u2 * s, y2 + v2 * s, z2 + w2 * s, u2, v2, w2])[0]
        else:
            def f(s: float, state: list) -> list:
                return derivative(state, held1, held2)[0]

        state = self.state.tolist()
        for k in range(n):
            state = rk4_step_floats(f, k * h, state, h)
        if self.force_sensors is not None:
            for sensor in self.force_sensors:
                sensor.draw()
        if not all(map(math.isfinite, state)):
            raise FloatingPointError("object/contact state became non-finite")
        self.state = np.array(state)
        if extrapolate:
            self._tips_x = [x1 + u1 * dt, y1 + v1 * dt, z1 + w1 * dt, x2 + u2 * dt, y2 + v2 * dt, z2 + w2 * dt]

    def get_state(self) -> dict:
        """Everything the block's future depends on: object and anchor state, held tool-tip inputs and
        the force sensors' noise generators."""
        return {"state": self.state.copy(), "tips_x": self.tips_x, "tips_v": self.tips_v,
                "sensors": None if self.force_sensors is None else [s.get_state() for s in self.force_sensors]}

    def set_state(self, state: dict) -> None:
        self.state = np.array(state["state"], float)
        self.set_tips(np.array(state["tips_x"], float).reshape(2, 3), np.array(state["tips_v"], float).reshape(2, 3))
        if self.force_sensors is not None:
            for sensor, s in zip(self.force_sensors, state["sensors"]):
                sensor.set_state(s)
