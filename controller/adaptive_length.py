"""Erhart–Hirche adaptive force/velocity control of an object of uncertain length (spec §7).

Frames and units: world frame W in the horizontal plane; metres, radians, seconds, newtons.
Robot index 1 and 2 (Python tuples are 0-based: element 0 is robot 1).

Notation (spec §7.1):
* ``n(c)`` rotates a plane vector by +90 deg.
* ``c_o`` is the unit vector from grasp point 1 to grasp point 2, ``phi_o`` its angle.
* ``c_hat_i = [cos phi_hat_i, sin phi_hat_i]`` is robot i's estimate of ``c_o``.
* ``delta_hat = 1 / d_hat`` (1/m) estimates ``delta = 1 / d``.
* ``eps_i = wrap(phi_hat_i - phi_o)`` (rad), the signed angular error.
* ``f^d = -F_sq`` (N): a squeeze ``F_sq > 0`` compresses the object (§7.2).
* Forces ``f_i`` are the forces **on end effector i from the object** (N, W frame); the internal
  force ``f > 0`` means compression.

Contents:
* :func:`interaction_force_and_rotation_speed`: closed-form ``f`` and ``psi`` of §7.3,
  generalised to ``f^d != 0`` [R, derived below; it reduces to the spec's formula at ``f^d = 0``].
* :func:`robot_reference_velocity`: a robot's feed-forward + force-feedback law (§7.2).
* :func:`sense_angle_errors`: ``eps_i`` in ``oracle`` or ``force`` mode (§7.5).
* :class:`AdaptiveLengthController`: both robots' laws and the central adaptation (§7.4) as a
  sampled block with explicit state (the merged ``EH_Ctrl`` of §8.4).
* :func:`simulate_reduced_model`: the reduced kinematic model (a) of §7.5 with ``solve_ivp``.

Derivation of the closed form with ``f^d``: with ``f_1 = -f c_o``, ``f_2 = f c_o``,
``c_o^T n(c_hat_i) = -sin eps_i``, ``c_o^T c_hat_i = cos eps_i``, ``n(c_o)^T n(c_hat_i) = cos eps_i``
and ``n(c_o)^T c_hat_i = sin eps_i``, the rigidity constraint ``c_o^T (v_2^r - v_1^r) = 0`` gives

    f (k1 C1^2 + k2 C2^2) = (S1 + S2) d_hat/2 w + (S2 - S1) v - f^d (k1 C1 + k2 C2)

and ``psi = n(c_o)^T (v_2^r - v_1^r)``

    psi = (C1 + C2) d_hat/2 w + (C2 - C1) v + f (k1 S1 C1 + k2 S2 C2) + f^d (k1 S1 + k2 S2)

with ``Ci = cos eps_i``, ``Si = sin eps_i``, ``w = dphi_o^d/dt``, ``v = v_o^d``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import numpy as np

from foundation.typed import NON_NEGATIVE, POSITIVE, FieldError, Typed, param

#: how the robots sense the object angle (spec §7.5): the simulated phi_o, or the direction of the forces
SENSING_MODES = ("oracle", "force")
#: force sensing: the direction of c_o from each robot's own force, or from the difference f_2 - f_1
FORCE_DIRECTIONS = ("per_robot", "combined")

#: Below this force magnitude (N) the force direction, hence eps in force mode, is undefined.
MIN_FORCE_FOR_DIRECTION_N = 1e-9


class AdaptiveLengthError(RuntimeError):
    """The adaptive law cannot continue (undefined force direction, singular force)."""


def wrap_angle_rad(angle_rad: float) -> float:
    """Wrap to [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def desired_rotation_rate_rad_s(t_s: float, amplitude_rad_s: float, period_s: float) -> float:
    """Excitation ``dphi_o^d/dt = A sin(2 pi t / T)`` (rad/s) [S2]."""
    return amplitude_rad_s * math.sin(2.0 * math.pi * t_s / period_s)


def interaction_force_and_rotation_speed(
        angle_error1_rad: float, angle_error2_rad: float, length_estimate_m: float,
        rotation_rate_rad_s: float, translation_speed_m_per_s: float,
        k_p1_m_per_N_s: float, k_p2_m_per_N_s: float, desired_force_N: float = 0.0) -> tuple[float, float]:
    """Closed-form internal force ``f`` (N, > 0 compressed) and ``psi`` (m/s) of §7.3.

    ``psi = n(c_o)^T (v_2^r - v_1^r)`` is the relative end-effector speed across the object, so
    that the rigid object turns at ``dphi_o/dt = psi / d``. See the module docstring for the
    derivation with ``desired_force_N = f^d``.

    Raises:
        AdaptiveLengthError: if ``k_p1 cos^2 eps_1 + k_p2 cos^2 eps_2`` vanishes (both
            estimated axes perpendicular to the object: ``f`` is undefined).
    """
    s1, c1 = math.sin(angle_error1_rad), math.cos(angle_error1_rad)
    s2, c2 = math.sin(angle_error2_rad), math.cos(angle_error2_rad)
    half_rotation_m_s = 0.5 * length_estimate_m * rotation_rate_rad_s
    denominator = k_p1_m_per_N_s * c1 * c1 + k_p2_m_per_N_s * c2 * c2
    if not denominator > 1e-12 * (k_p1_m_per_N_s + k_p2_m_per_N_s):
        raise AdaptiveLengthError(
            f"internal force undefined: angular errors {angle_error1_rad!r}, {angle_error2_rad!r} rad "
            "make both estimated axes perpendicular to the object")
    force_N = ((s1 + s2) * half_rotation_m_s + (s2 - s1) * translation_speed_m_per_s
               - desired_force_N * (k_p1_m_per_N_s * c1 + k_p2_m_per_N_s * c2)) / denominator
    psi_m_s = ((c1 + c2) * half_rotation_m_s + (c2 - c1) * translation_speed_m_per_s
               + force_N * (k_p1_m_per_N_s * s1 * c1 + k_p2_m_per_N_s * s2 * c2)
               + desired_force_N * (k_p1_m_per_N_s * s1 + k_p2_m_per_N_s * s2))
    return force_N, psi_m_s


def robot_reference_velocity(robot: int, angle_estimate_rad: float, length_estimate_m: float,
                             rotation_rate_rad_s: float, translation_speed_m_per_s: float,
                             force_N: Sequence[float], k_p_m_per_N_s: float,
                             desired_force_N: float) -> tuple[float, float]:
    """Reference velocity ``v_i^r = v_i^d + v_i^f`` of robot 1 or 2 (m/s, W frame), §7.2.

    Args:
        robot: 1 or 2.
        angle_estimate_rad: ``phi_hat_i``.
        length_estimate_m: ``d_hat``.
        rotation_rate_rad_s: ``dphi_o^d/dt``.
        translation_speed_m_per_s: ``v_o^d`` along ``n(c_o)``.
        force_N: measured force on this end effector from the object (W frame).
        k_p_m_per_N_s: ``k_p,i``.
        desired_force_N: ``f^d`` (``-F_sq``).
    """
    cx, cy = math.cos(angle_estimate_rad), math.sin(angle_estimate_rad)
    nx, ny = -cy, cx
    if robot == 1:
        feedforward_m_s = translation_speed_m_per_s - 0.5 * length_estimate_m * rotation_rate_rad_s
        force_error_N = cx * force_N[0] + cy * force_N[1] - desired_force_N
    elif robot == 2:
        feedforward_m_s = translation_speed_m_per_s + 0.5 * length_estimate_m * rotation_rate_rad_s
        force_error_N = cx * force_N[0] + cy * force_N[1] + desired_force_N
    else:
        raise ValueError(f"robot must be 1 or 2, got {robot!r}")
    feedback_m_s = k_p_m_per_N_s * force_error_N
    return nx * feedforward_m_s + cx * feedback_m_s, ny * feedforward_m_s + cy * feedback_m_s


def sensed_object_angles_rad(mode: str, object_angle_rad: float | None, force1_N: Sequence[float],
                             force2_N: Sequence[float], force_direction: str = "per_robot",
                             t_s: float | None = None) -> tuple[float, float]:
    """Each robot's measurement of ``phi_o`` (rad), §7.5.

    ``oracle``: the simulator's ``phi_o`` for both. ``force``: the direction of ``c_o`` from the
    forces, ``-f_1/|f_1|`` and ``f_2/|f_2|`` (``per_robot``) or ``(f_2 - f_1)/|f_2 - f_1|`` for
    both (``combined``); this needs a compressive internal force.

    Raises:
        AdaptiveLengthError: force too small to define a direction (naming ``t_s``).
        ValueError: unknown mode, or ``oracle`` without ``object_angle_rad``.
    """
    if mode == "oracle":
        if object_angle_rad is None:
            raise ValueError("oracle sensing needs the object angle phi_o")
        return object_angle_rad, object_angle_rad
    if mode != "force":
        raise ValueError(f"sensing mode must be one of {SENSING_MODES}, got {mode!r}")
    when = "" if t_s is None else f" at t = {t_s:.6f} s"
    if force_direction == "per_robot":
        angles = []
        for robot, (fx, fy), sign in ((1, force1_N, -1.0), (2, force2_N, 1.0)):
            if not math.hypot(fx, fy) > MIN_FORCE_FOR_DIRECTION_N:
                raise AdaptiveLengthError(
                    f"force sensing: force on end effector {robot} is {math.hypot(fx, fy):.3g} N{when}; "
                    "its direction is undefined (a squeeze_force_N > 0 must keep the object compressed)")
            angles.append(math.atan2(sign * fy, sign * fx))
        return angles[0], angles[1]
    if force_direction == "combined":
        dx, dy = force2_N[0] - force1_N[0], force2_N[1] - force1_N[1]
        if not math.hypot(dx, dy) > MIN_FORCE_FOR_DIRECTION_N:
            raise AdaptiveLengthError(
                f"force sensing: |f_2 - f_1| = {math.hypot(dx, dy):.3g} N{when}; the direction is undefined "
                "(a squeeze_force_N > 0 must keep the object compressed)")
        angle = math.atan2(dy, dx)
        return angle, angle
    raise ValueError(f"force_direction must be one of {FORCE_DIRECTIONS}, got {force_direction!r}")


@dataclass(frozen=True)
class AdaptiveLengthParameters(Typed):
    """Parameters of both robots' laws and the central adaptation (spec §7.2–§7.5); defaults: the seed-002
    scenario (``foundation/data/uncertain_length.toml``). Pairs are (robot 1, robot 2)."""

    k_p_m_per_N_s: tuple[float, float] = param((0.002, 0.002), "force-feedback gain k_p,i per robot", POSITIVE)
    k_eps_per_s: tuple[float, float] = param((1.0, 1.0), "angular-error gain k_eps,i per robot", POSITIVE)
    gamma_per_rad_m2: float = param(200.0, "adaptation gain gamma = k_delta of delta_hat", POSITIVE)
    excitation_amplitude_rad_per_s: float = param(0.061086523819801536, "amplitude A of the excitation "
                                                  "dphi_o^d/dt = A sin(2 pi t / T)")
    excitation_period_s: float = param(20.0, "period T of the excitation", POSITIVE)
    initial_length_m: float = param(0.7, "d_hat(0), the initial length estimate (delta_hat = 1 / d_hat)", POSITIVE)
    translation_speed_m_per_s: float = param(0.0, "desired object speed v_o^d along n(c_o)")
    initial_angle_estimates_rad: tuple[float, float] = param((0.0, 0.0), "phi_hat_1(0), phi_hat_2(0): initial "
                                                             "object-angle estimates")
    sensing_mode: str = param("oracle", "oracle: eps_i from the simulated phi_o; force: from the force "
                                        "direction", choices=SENSING_MODES)
    squeeze_force_N: float = param(0.0, "F_sq, the desired internal force (f^d = -F_sq); > 0 with force sensing",
                                   NON_NEGATIVE)
    force_direction: str = param("per_robot", "force sensing: c_o from each robot's force or from f_2 - f_1",
                                 choices=FORCE_DIRECTIONS)
    # The parameter projection keeps delta_hat in [1/d_max, 1/d_min], the standard remedy for an adaptive estimate
    # leaving its physical range (Ioannou & Sun, Robust Adaptive Control, 1996). S2 gives no bounds [A].
    projection_min_length_m: float = param(0.1, "d_min of the parameter projection, the shortest object length the "
                                                "estimate may take [A: half S2's smallest initial guess, 0.2 m]",
                                           POSITIVE)
    projection_max_length_m: float = param(1.5, "d_max of the parameter projection, the longest object length the "
                                                "estimate may take [A: about twice S2's largest initial guess, "
                                                "0.7 m: the span of two arms holding a planar object]", POSITIVE)
    sample_time_s: float = param(0.009, "sample period T_s of the law: it samples its inputs and updates every T_s "
                                        "(its own clock, whatever the master's step)", POSITIVE)

    def check_consistency(self) -> None:
        if not self.projection_min_length_m < self.projection_max_length_m:
            raise FieldError("projection_min_length_m", self.projection_min_length_m, "must be <",
                             ("projection_max_length_m",))
        if not self.projection_min_length_m <= self.initial_length_m <= self.projection_max_length_m:
            raise FieldError("initial_length_m", self.initial_length_m, "lies outside the projection interval",
                             ("projection_min_length_m", "projection_max_length_m"))
        if self.sensing_mode == "force" and self.squeeze_force_N == 0.0:
            raise FieldError("squeeze_force_N", self.squeeze_force_N, "must be > 0 N with sensing_mode 'force' (force "
                             "sensing needs a squeeze > 0: at zero internal force the force direction, hence the "
                             "angular error, is undefined)")

    @property
    def desired_force_N(self) -> float:
        """``f^d = -F_sq`` (N)."""
        return -self.squeeze_force_N

    def rotation_rate_rad_s(self, t_s: float) -> float:
        """``dphi_o^d/dt`` at ``t_s``."""
        return desired_rotation_rate_rad_s(t_s, self.excitation_amplitude_rad_per_s, self.excitation_period_s)


class ControllerOutputs(NamedTuple):
    """Outputs of the merged controller at a sample instant (the EH_Ctrl FMU outputs)."""

    reference_velocity1_m_s: tuple[float, float]   #: v_1^r, W frame
    reference_velocity2_m_s: tuple[float, float]   #: v_2^r, W frame
    angle_estimates_rad: tuple[float, float]       #: (phi_hat_1, phi_hat_2)
    angle_errors_rad: tuple[float, float]          #: (eps_1, eps_2) as sensed
    delta_hat_per_m: float                           #: delta_hat
    length_estimate_m: float                       #: d_hat = 1 / delta_hat
    psi_m_s: float                                 #: closed-form psi
    interaction_force_N: float                     #: closed-form f (> 0 compressed)
    rotation_rate_rad_s: float                     #: dphi_o^d/dt

    def signals(self) -> dict[str, object]:
        """The outputs EH_Ctrl and the reference record, keyed as
        :data:`foundation.signals.uncertain_length.CTRL_OUTPUTS`."""
        return {"vr1": self.reference_velocity1_m_s, "vr2": self.reference_velocity2_m_s,
                "eh_phihat1": self.angle_estimates_rad[0], "eh_phihat2": self.angle_estimates_rad[1],
                "eh_eps1": self.angle_errors_rad[0], "eh_eps2": self.angle_errors_rad[1],
                "eh_delta_hat": self.delta_hat_per_m, "eh_dhat": self.length_estimate_m, "eh_psi": self.psi_m_s,
                "eh_fint_model": self.interaction_force_N, "eh_rate_d": self.rotation_rate_rad_s}


class AdaptiveLengthController:
    """Both robots' velocity laws and the central adaptation, sampled (merged EH_Ctrl, §8.4).

    State vector layout (``get_state`` / ``set_state``)::

        [phi_hat_1, phi_hat_2, delta_hat]          (rad, rad, 1/m)

    Per sample ``t_k``: set the inputs (forces on the end effectors, and ``phi_o`` in oracle
    mode), read :meth:`outputs` (``v_i^r`` to hold over the step), then :meth:`step`, which
    integrates ``dphi_hat_i/dt = delta_hat psi - k_eps,i eps_i`` and
    ``ddelta_hat/dt = -gamma (eps_1 + eps_2) psi`` over the sample with ``eps`` and ``psi``
    held (forward Euler: a sampled controller knows the signals only at the samples).

    Parameter projection: the updated ``delta_hat`` is projected onto ``[1/d_max, 1/d_min]``
    (``projection_min_length_m``, ``projection_max_length_m``), the standard remedy that keeps an adaptive
    estimate physical when the excitation or the inputs do not (Ioannou & Sun, *Robust Adaptive Control*,
    1996, the projection modification; Goodwin & Sin, *Adaptive Filtering, Prediction and Control*, 1984).
    The interval holds the true delta, so the projection never increases the parameter error
    |delta_hat - delta| of §7.4's Lyapunov function; inside the interval the law is unchanged.
    :attr:`projected` says whether the last step was projected. (The reduced model (a),
    :func:`simulate_reduced_model`, has no projection.)
    """

    def __init__(self, parameters: AdaptiveLengthParameters) -> None:
        self.parameters = parameters
        self._state = [parameters.initial_angle_estimates_rad[0], parameters.initial_angle_estimates_rad[1],
                       1.0 / parameters.initial_length_m]
        self._force1_N = (0.0, 0.0)
        self._force2_N = (0.0, 0.0)
        self._object_angle_rad: float | None = None
        self._cache: tuple[float, ControllerOutputs] | None = None
        self._delta_bounds = (1.0 / parameters.projection_max_length_m, 1.0 / parameters.projection_min_length_m)
        #: whether the last :meth:`step` projected delta_hat onto the interval's bound
        self.projected = False

    def set_inputs(self, force1_N: Sequence[float], force2_N: Sequence[float],
                   object_angle_rad: float | None = None) -> None:
        """Forces on end effectors 1 and 2 from the object (N, W frame); ``phi_o`` (rad) for oracle mode."""
        f1 = (float(force1_N[0]), float(force1_N[1]))
        f2 = (float(force2_N[0]), float(force2_N[1]))
        if not all(math.isfinite(v) for v in f1 + f2):
            raise ValueError(f"measured forces are not finite: {f1!r}, {f2!r}")
        if object_angle_rad is not None:
            object_angle_rad = float(object_angle_rad)
            if not math.isfinite(object_angle_rad):
                raise ValueError(f"object angle is not finite: {object_angle_rad!r}")
        self._force1_N, self._force2_N, self._object_angle_rad = f1, f2, object_angle_rad
        self._cache = None

    def outputs(self, t_s: float) -> ControllerOutputs:
        """Outputs at sample time ``t_s`` from the current state and inputs."""
        if self._cache is not None and self._cache[0] == t_s:
            return self._cache[1]
        par = self.parameters
        phi_hat1, phi_hat2, delta_hat = self._state
        measured1, measured2 = sensed_object_angles_rad(par.sensing_mode, self._object_angle_rad, self._force1_N,
                                                        self._force2_N, par.force_direction, t_s)
        eps1, eps2 = wrap_angle_rad(phi_hat1 - measured1), wrap_angle_rad(phi_hat2 - measured2)
        length_estimate_m = 1.0 / delta_hat
        rate = par.rotation_rate_rad_s(t_s)
        speed = par.translation_speed_m_per_s
        force_N, psi_m_s = interaction_force_and_rotation_speed(
            eps1, eps2, length_estimate_m, rate, speed, par.k_p_m_per_N_s[0], par.k_p_m_per_N_s[1], par.desired_force_N)
        v1 = robot_reference_velocity(1, phi_hat1, length_estimate_m, rate, speed, self._force1_N,
                                      par.k_p_m_per_N_s[0], par.desired_force_N)
        v2 = robot_reference_velocity(2, phi_hat2, length_estimate_m, rate, speed, self._force2_N,
                                      par.k_p_m_per_N_s[1], par.desired_force_N)
        out = ControllerOutputs(v1, v2, (phi_hat1, phi_hat2), (eps1, eps2), delta_hat, length_estimate_m,
                                psi_m_s, force_N, rate)
        self._cache = (t_s, out)
        return out

    def step(self, t_s: float, dt_s: float) -> None:
        """Integrate the adaptation from sample ``t_s`` over ``dt_s`` (s)."""
        if not dt_s > 0.0:
            raise ValueError(f"step size must be > 0 s, got {dt_s!r} at t = {t_s!r} s")
        par = self.parameters
        out = self.outputs(t_s)
        eps1, eps2 = out.angle_errors_rad
        psi = out.psi_m_s
        phi_hat1, phi_hat2, delta_hat = self._state
        new_state = [phi_hat1 + dt_s * (delta_hat * psi - par.k_eps_per_s[0] * eps1),
                     phi_hat2 + dt_s * (delta_hat * psi - par.k_eps_per_s[1] * eps2),
                     delta_hat - dt_s * par.gamma_per_rad_m2 * (eps1 + eps2) * psi]
        t_end = t_s + dt_s
        if not all(math.isfinite(v) for v in new_state):
            raise FloatingPointError(f"adaptive controller: state not finite at t = {t_end:.6f} s: {new_state!r}")
        lo, hi = self._delta_bounds
        projected = min(max(new_state[2], lo), hi)
        self.projected = projected != new_state[2]
        new_state[2] = projected
        self._state = new_state
        self._cache = None

    def get_state(self) -> np.ndarray:
        """Flat state vector (layout in the class docstring)."""
        return np.array(self._state, dtype=float)

    def set_state(self, state: Sequence[float]) -> None:
        """Restore a vector from :meth:`get_state` (bit-exact)."""
        values = [float(s) for s in state]
        if len(values) != 3:
            raise ValueError(f"state vector must have 3 entries, got {len(values)}")
        if not (all(math.isfinite(v) for v in values) and values[2] > 0.0):
            raise ValueError(f"state must be finite with delta_hat > 0, got {values!r}")
        self._state = values
        self._cache = None


# ---------------------------------------------------------------------------------------------
# Reduced kinematic model (a), spec §7.5: rigid object, exact velocity tracking, oracle eps.

def lyapunov_function(angle_error1_rad: np.ndarray | float, angle_error2_rad: np.ndarray | float,
                      delta_hat_per_m: np.ndarray | float, true_delta_per_m: float,
                      gamma_per_rad_m2: float) -> np.ndarray | float:
    """``V = (eps_1^2 + eps_2^2)/2 + (delta_hat - delta)^2 / (2 gamma)`` of §7.4."""
    return (0.5 * (np.square(angle_error1_rad) + np.square(angle_error2_rad))
            + np.square(np.asarray(delta_hat_per_m) - true_delta_per_m) / (2.0 * gamma_per_rad_m2))


def reduced_model_rhs(t_s: float, state: Sequence[float], parameters: AdaptiveLengthParameters,
                      true_length_m: float) -> list[float]:
    """Time derivative of ``[phi_o, phi_hat_1, phi_hat_2, delta_hat]`` for model (a)."""
    phi_o, phi_hat1, phi_hat2, delta_hat = state
    eps1, eps2 = wrap_angle_rad(phi_hat1 - phi_o), wrap_angle_rad(phi_hat2 - phi_o)
    _, psi = interaction_force_and_rotation_speed(
        eps1, eps2, 1.0 / delta_hat, parameters.rotation_rate_rad_s(t_s), parameters.translation_speed_m_per_s,
        parameters.k_p_m_per_N_s[0], parameters.k_p_m_per_N_s[1], parameters.desired_force_N)
    return [psi / true_length_m,
            delta_hat * psi - parameters.k_eps_per_s[0] * eps1,
            delta_hat * psi - parameters.k_eps_per_s[1] * eps2,
            -parameters.gamma_per_rad_m2 * (eps1 + eps2) * psi]


@dataclass(frozen=True)
class ReducedModelSolution:
    """Model (a) sampled at ``time_s``; angles in rad, lengths in m, forces in N."""

    time_s: np.ndarray
    object_angle_rad: np.ndarray
    angle_estimates_rad: np.ndarray      #: shape (2, n)
    delta_hat_per_m: np.ndarray
    angle_errors_rad: np.ndarray         #: shape (2, n)
    psi_m_s: np.ndarray
    interaction_force_N: np.ndarray
    lyapunov: np.ndarray                 #: V of §7.4

    @property
    def length_estimate_m(self) -> np.ndarray:
        return 1.0 / self.delta_hat_per_m


def simulate_reduced_model(parameters: AdaptiveLengthParameters, true_length_m: float, stop_time_s: float,
                           time_s: Sequence[float] | None = None, initial_object_angle_rad: float = 0.0,
                           rtol: float = 1e-10, atol: float = 1e-12) -> ReducedModelSolution:
    """Integrate the reduced kinematic model (a) of §7.5 from t = 0 with ``solve_ivp`` (DOP853).

    States ``(phi_o, phi_hat_1, phi_hat_2, delta_hat)`` with ``dphi_o/dt = psi / d`` and the
    closed-form ``psi``; the angular errors are exact (oracle). The step is limited to 1/40 of
    the excitation period so that the solver cannot step over the excitation.

    Args:
        parameters: controller parameters (``initial_length_m`` gives ``delta_hat(0)``).
        true_length_m: d (m), > 0.
        stop_time_s: end time (s).
        time_s: output times (default: 0.01 s grid).
        initial_object_angle_rad: ``phi_o(0)``.
    """
    if not true_length_m > 0.0:
        raise ValueError(f"true_length_m must be > 0 m, got {true_length_m!r}")
    if time_s is None:
        time_s = np.linspace(0.0, stop_time_s, int(round(stop_time_s / 0.01)) + 1)
    time_s = np.asarray(time_s, dtype=float)
    y0 = [initial_object_angle_rad, *parameters.initial_angle_estimates_rad, 1.0 / parameters.initial_length_m]
    from scipy.integrate import solve_ivp  # here: scipy.integrate costs every coopfmu process 0.4 s to import

    sol = solve_ivp(reduced_model_rhs, (0.0, stop_time_s), y0, method="DOP853", t_eval=time_s,
                    args=(parameters, true_length_m), rtol=rtol, atol=atol,
                    max_step=parameters.excitation_period_s / 40.0)
    if not sol.success:
        raise AdaptiveLengthError(f"reduced model: solve_ivp failed at t = {sol.t[-1] if sol.t.size else 0.0} s: "
                                  f"{sol.message}")
    y = sol.y
    if not np.all(np.isfinite(y)):
        bad = int(np.argmax(~np.all(np.isfinite(y), axis=0)))
        raise FloatingPointError(f"reduced model: state not finite at t = {sol.t[bad]:.6f} s")
    eps = np.array([[wrap_angle_rad(a) for a in y[1] - y[0]], [wrap_angle_rad(a) for a in y[2] - y[0]]])
    force = np.empty(sol.t.size)
    psi = np.empty(sol.t.size)
    for k, t in enumerate(sol.t):
        force[k], psi[k] = interaction_force_and_rotation_speed(
            eps[0, k], eps[1, k], 1.0 / y[3, k], parameters.rotation_rate_rad_s(t), parameters.translation_speed_m_per_s,
            parameters.k_p_m_per_N_s[0], parameters.k_p_m_per_N_s[1], parameters.desired_force_N)
    lyapunov = lyapunov_function(eps[0], eps[1], y[3], 1.0 / true_length_m, parameters.gamma_per_rad_m2)
    return ReducedModelSolution(sol.t, y[0], y[1:3], y[3], eps, psi, force, lyapunov)
