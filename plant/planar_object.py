"""Planar rigid object held by two end effectors through grasp spring–dampers (spec §7.5 b) [A].

Frames and units: world frame W in the horizontal plane (no gravity), metres, radians, seconds,
newtons. The object is a rigid body with centre ``x_o`` and heading ``phi_o``; its axis is
``c(phi_o) = [cos phi_o, sin phi_o]`` and its grasp points are

    p_1 = x_o - d/2 c(phi_o),      p_2 = x_o + d/2 c(phi_o).

Grasp point i is tied to end effector i (position ``x_i``, velocity ``v_i``) by an isotropic
spring–damper. The force **on end effector i from the object** is

    f_i = k_g (p_i - x_i) + b_g (dp_i/dt - v_i),

and the object feels ``-f_i`` at ``p_i``:

    m_o d2x_o/dt2 = -(f_1 + f_2),    I_o d2phi_o/dt2 = sum_i (p_i - x_o) x (-f_i).

Under a pure internal force, ``f_1 = -f_2 = -f c_o`` with ``f > 0`` when the object is
compressed (each end effector pushed outwards), as in spec §7.2.

Inside a step from ``t_k`` the end effectors move linearly, ``x_i(t_k) + v_i(t_k)(t - t_k)``
(exact when their velocity is held over the step), and the object sub-steps itself with
classic RK4 at ``internal_step_s`` (0.5 ms by default; the step is split into equal sub-steps
no longer than that).

State vector layout (``get_state`` / ``set_state``)::

    [x_o, y_o, phi_o, vx_o, vy_o, omega_o]      (m, m, rad, m/s, m/s, rad/s)

``phi_o`` is not wrapped (continuous). The end-effector positions and velocities are inputs,
not state, and are kept as set (a step does not move them): set the values for the new time
(``set_effectors``) before reading outputs or stepping again.

Sampled force at a communication point (how the scenario uses it, spec §7.5 b). With
velocity-held end effectors the end-effector velocity jumps at ``t_k`` when the new reference
takes effect. The force a sampled sensor reads at ``t_k`` is the left limit: the positions
``x_i(t_k)`` and the velocities held over the step that just ended. So, per step: set the new
positions only (:meth:`set_effector_positions`, the velocities keep the last step's values),
read :meth:`outputs`, and only then set the velocities held over the coming step
(:meth:`set_effector_velocities`) and :meth:`step`. Reading the force with the new velocity
instead closes an algebraic loop force -> controller -> velocity -> damper force, and its
(non-causal) solution biases the force-sensed length estimate by about -2 mm.
:meth:`effector_inputs` / :meth:`set_effector_inputs` save and restore these held inputs.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import numpy as np

from foundation.typed import NON_NEGATIVE, POSITIVE, Typed, param


def slender_rod_inertia_kg_m2(mass_kg: float, length_m: float) -> float:
    """Moment of inertia of a uniform slender rod about its centre, ``m d^2 / 12`` (kg m^2)."""
    return mass_kg * length_m * length_m / 12.0


@dataclass(frozen=True)
class PlanarObjectParameters(Typed):
    """The grasped object and its grasp springs (defaults: the seed-002 object, spec §7.5 b)."""

    length_m: float = param(0.48, "d, distance between the two grasp points", POSITIVE)
    mass_kg: float = param(2.0, "object mass m_o", POSITIVE)
    inertia_kg_m2: float = param(0.0384, "I_o about the centre, normal to the plane", POSITIVE)
    grasp_stiffness_N_per_m: float = param(5000.0, "k_g of each isotropic grasp spring", POSITIVE)
    grasp_damping_N_s_per_m: float = param(100.0, "b_g of each isotropic grasp damper", NON_NEGATIVE)
    internal_step_s: float = param(0.0005, "largest RK4 sub-step", POSITIVE)
    centre_initial_m: tuple[float, float] = param((0.0, 0.0), "object centre x_o(0), world frame")
    angle_initial_rad: float = param(0.0, "object angle phi_o(0)")


def initial_grasp_points_m(params: PlanarObjectParameters) -> tuple[tuple[float, float], tuple[float, float]]:
    """``p_1(0), p_2(0) = x_o(0) -/+ d/2 c(phi_o(0))`` in W (m)."""
    half = 0.5 * params.length_m
    (x, y), phi = params.centre_initial_m, params.angle_initial_rad
    c, s = math.cos(phi), math.sin(phi)
    return (x - half * c, y - half * s), (x + half * c, y + half * s)


def initial_effector_positions_m(params: PlanarObjectParameters, squeeze_force_N: float
                                 ) -> tuple[tuple[float, float], tuple[float, float]]:
    """Initial end-effector points (m, W): the grasp points moved inwards by ``F_sq / k_g`` each.

    Then the springs carry exactly the squeeze ``F_sq`` (N) at t = 0 with the object at rest
    (static equilibrium), so the run starts grasped and force sensing has a direction at once.
    """
    (p1x, p1y), (p2x, p2y) = initial_grasp_points_m(params)
    preload_m = squeeze_force_N / params.grasp_stiffness_N_per_m
    phi = params.angle_initial_rad
    c, s = math.cos(phi), math.sin(phi)
    return (p1x + preload_m * c, p1y + preload_m * s), (p2x - preload_m * c, p2y - preload_m * s)


def squeeze_equilibrium_forces_N(squeeze_force_N: float, angle_rad: float
                                 ) -> tuple[tuple[float, float], tuple[float, float]]:
    """Forces on end effectors 1 and 2 from the object (N, W) in the static squeeze equilibrium of
    :func:`initial_effector_positions_m`: ``f_1 = -F_sq c(phi_o)``, ``f_2 = +F_sq c(phi_o)``."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return (-squeeze_force_N * c, -squeeze_force_N * s), (squeeze_force_N * c, squeeze_force_N * s)


class ObjectOutputs(NamedTuple):
    """Outputs at the current state and inputs (the EH_Object FMU outputs)."""

    force1_N: tuple[float, float]     #: force on end effector 1 from the object, W frame
    force2_N: tuple[float, float]     #: force on end effector 2 from the object, W frame
    angle_rad: float                  #: phi_o (oracle), unwrapped
    grasp_distance_m: float           #: |x_2 - x_1|, distance between the end effectors
    internal_force_N: float           #: c_o^T (f_2 - f_1) / 2 with c_o the object axis; > 0 compressed

    def signals(self) -> dict[str, object]:
        """The outputs EH_Object and the reference record, keyed as
        :data:`foundation.signals.uncertain_length.OBJECT_OUTPUTS`."""
        return {"f1": self.force1_N, "f2": self.force2_N, "eh_phio": self.angle_rad,
                "eh_dist": self.grasp_distance_m, "eh_fint": self.internal_force_N}


class PlanarGraspedObject:
    """The object component: own state, end-effector inputs, RK4 sub-stepping.

    Args:
        parameters: see :class:`PlanarObjectParameters`.
        centre_m: initial ``x_o`` in W (m); default ``parameters.centre_initial_m``.
        angle_rad: initial ``phi_o`` (rad); default ``parameters.angle_initial_rad``.
        velocity_m_s: initial centre velocity (m/s).
        angular_velocity_rad_s: initial ``omega_o`` (rad/s).
    """

    STATE_NAMES = ("x_o_m", "y_o_m", "phi_o_rad", "vx_o_m_s", "vy_o_m_s", "omega_o_rad_s")

    def __init__(self, parameters: PlanarObjectParameters, centre_m: Sequence[float] | None = None,
                 angle_rad: float | None = None, velocity_m_s: Sequence[float] = (0.0, 0.0),
                 angular_velocity_rad_s: float = 0.0) -> None:
        self.parameters = parameters
        centre_m = parameters.centre_initial_m if centre_m is None else centre_m
        angle_rad = parameters.angle_initial_rad if angle_rad is None else angle_rad
        self._state = [float(centre_m[0]), float(centre_m[1]), float(angle_rad),
                       float(velocity_m_s[0]), float(velocity_m_s[1]), float(angular_velocity_rad_s)]
        self._check_finite(self._state, "initial state", None)
        p1, p2 = self.grasp_points_m()
        # Default inputs: end effectors at rest on the grasp points (zero force).
        self._effectors = [p1[0], p1[1], 0.0, 0.0, p2[0], p2[1], 0.0, 0.0]

    # -- inputs -------------------------------------------------------------------------------
    def set_effectors(self, position1_m: Sequence[float], velocity1_m_s: Sequence[float],
                      position2_m: Sequence[float], velocity2_m_s: Sequence[float]) -> None:
        """End-effector positions (m) and velocities (m/s) in W at the current time."""
        values = [float(position1_m[0]), float(position1_m[1]), float(velocity1_m_s[0]), float(velocity1_m_s[1]),
                  float(position2_m[0]), float(position2_m[1]), float(velocity2_m_s[0]), float(velocity2_m_s[1])]
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"end-effector inputs are not finite: {values!r}")
        self._effectors = values

    def set_effector_positions(self, position1_m: Sequence[float], position2_m: Sequence[float]) -> None:
        """End-effector positions (m, W) at the current time; velocities keep their last values."""
        e = self._effectors
        self.set_effectors(position1_m, (e[2], e[3]), position2_m, (e[6], e[7]))

    def set_effector_velocities(self, velocity1_m_s: Sequence[float], velocity2_m_s: Sequence[float]) -> None:
        """End-effector velocities (m/s, W); positions keep their last values."""
        e = self._effectors
        self.set_effectors((e[0], e[1]), velocity1_m_s, (e[4], e[5]), velocity2_m_s)

    def effector_inputs(self) -> tuple[float, ...]:
        """The end-effector inputs as set: ``(x1, y1, vx1, vy1, x2, y2, vx2, vy2)`` (m, m/s)."""
        return tuple(self._effectors)

    def set_effector_inputs(self, values: Sequence[float]) -> None:
        """Restore a tuple from :meth:`effector_inputs`."""
        if len(values) != 8:
            raise ValueError(f"end-effector inputs need 8 values, got {len(values)}")
        self.set_effectors(values[0:2], values[2:4], values[4:6], values[6:8])

    # -- outputs ------------------------------------------------------------------------------
    def grasp_points_m(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """``(p_1, p_2)`` in W (m)."""
        x, y, phi = self._state[0], self._state[1], self._state[2]
        half = 0.5 * self.parameters.length_m
        cx, cy = half * math.cos(phi), half * math.sin(phi)
        return (x - cx, y - cy), (x + cx, y + cy)

    def outputs(self) -> ObjectOutputs:
        """Forces on the end effectors, phi_o, grasp distance and internal force (see :class:`ObjectOutputs`)."""
        f1x, f1y, f2x, f2y = self._effector_forces(self._state, 0.0)
        phi = self._state[2]
        c, s = math.cos(phi), math.sin(phi)
        x1, y1, _, _, x2, y2, _, _ = self._effectors
        return ObjectOutputs(
            force1_N=(f1x, f1y),
            force2_N=(f2x, f2y),
            angle_rad=phi,
            grasp_distance_m=math.hypot(x2 - x1, y2 - y1),
            internal_force_N=0.5 * (c * (f2x - f1x) + s * (f2y - f1y)),
        )

    # -- dynamics -----------------------------------------------------------------------------
    def _effector_forces(self, state: Sequence[float], elapsed_s: float) -> tuple[float, float, float, float]:
        """Forces on both end effectors at ``elapsed_s`` after the inputs' time (EEs extrapolated)."""
        par = self.parameters
        k, b, half = par.grasp_stiffness_N_per_m, par.grasp_damping_N_s_per_m, 0.5 * par.length_m
        x, y, phi, vx, vy, w = state
        x1, y1, v1x, v1y, x2, y2, v2x, v2y = self._effectors
        x1 += v1x * elapsed_s
        y1 += v1y * elapsed_s
        x2 += v2x * elapsed_s
        y2 += v2y * elapsed_s
        hc, hs = half * math.cos(phi), half * math.sin(phi)
        # grasp-point velocities: d/dt (+-half c) = +-half omega n(c) = +-omega (-hs, hc)
        f1x = k * (x - hc - x1) + b * (vx + w * hs - v1x)
        f1y = k * (y - hs - y1) + b * (vy - w * hc - v1y)
        f2x = k * (x + hc - x2) + b * (vx - w * hs - v2x)
        f2y = k * (y + hs - y2) + b * (vy + w * hc - v2y)
        return f1x, f1y, f2x, f2y

    def _derivative(self, state: Sequence[float], elapsed_s: float) -> tuple[float, ...]:
        par = self.parameters
        f1x, f1y, f2x, f2y = self._effector_forces(state, elapsed_s)
        phi = state[2]
        half = 0.5 * par.length_m
        c, s = math.cos(phi), math.sin(phi)
        # torque of -f_1 at -half c plus -f_2 at +half c
        torque = half * (c * (f1y - f2y) - s * (f1x - f2x))
        return (state[3], state[4], state[5],
                -(f1x + f2x) / par.mass_kg, -(f1y + f2y) / par.mass_kg, torque / par.inertia_kg_m2)

    def step(self, t_s: float, dt_s: float) -> None:
        """Advance from ``t_s`` (the time the current inputs refer to) by ``dt_s`` (s)."""
        if not dt_s > 0.0:
            raise ValueError(f"step size must be > 0 s, got {dt_s!r} at t = {t_s!r} s")
        n_sub = max(1, math.ceil(dt_s / self.parameters.internal_step_s - 1e-9))
        h = dt_s / n_sub
        y = self._state
        deriv = self._derivative
        for j in range(n_sub):
            tau = j * h  # from the integer counter: no accumulated rounding in the extrapolation time
            try:
                k1 = deriv(y, tau)
                k2 = deriv([yi + 0.5 * h * ki for yi, ki in zip(y, k1)], tau + 0.5 * h)
                k3 = deriv([yi + 0.5 * h * ki for yi, ki in zip(y, k2)], tau + 0.5 * h)
                k4 = deriv([yi + h * ki for yi, ki in zip(y, k3)], tau + h)
            except (ValueError, OverflowError) as exc:  # math.cos(inf) and friends: the RK4 diverged
                raise FloatingPointError(f"planar object: integration diverged at t = {t_s + tau:.6f} s "
                                         f"(internal_step_s too large for the grasp stiffness?): {exc}") from exc
            y = [yi + (h / 6.0) * (a + 2.0 * b + 2.0 * c + d) for yi, a, b, c, d in zip(y, k1, k2, k3, k4)]
            self._check_finite(y, "state", t_s + tau + h)
        self._state = y

    @staticmethod
    def _check_finite(values: Sequence[float], what: str, t_s: float | None) -> None:
        if not all(math.isfinite(v) for v in values):
            when = "" if t_s is None else f" at t = {t_s:.6f} s"
            raise FloatingPointError(f"planar object: {what} is not finite{when}: {list(values)!r}")

    # -- state --------------------------------------------------------------------------------
    def get_state(self) -> np.ndarray:
        """Flat state vector (layout in the module docstring)."""
        return np.array(self._state, dtype=float)

    def set_state(self, state: Sequence[float]) -> None:
        """Restore a vector from :meth:`get_state` (bit-exact)."""
        values = [float(s) for s in state]
        if len(values) != len(self.STATE_NAMES):
            raise ValueError(f"state vector must have {len(self.STATE_NAMES)} entries, got {len(values)}")
        self._check_finite(values, "restored state", None)
        self._state = values
