"""Desired object motion, grasp faces and per-robot references of the circle task (spec §3.8, §4).

The object centre follows a circle in the world y-z plane, driven by a quintic path angle:

    omega(t) = 2 pi (10 tau^3 - 15 tau^4 + 6 tau^5),   tau = clip((t - t_i) / (t_f - t_i), 0, 1)
    x_o^d(t) = x_cc + r_c [0, cos omega, sin omega],     x_cc = x_o0 - r_c e_y  (so x_o^d(0) = x_o0)

Robot i grasps the face whose outward normal n_i = sigma_i e_x points towards it (sigma_1 = -1 for the
A465, +1 for the A255); the face plane passes through x_f,i = x_o0 + sigma_i L_g/2 e_x and the robot's
holonomic constraint is phi_i(x) = n_i^T (x - x_f,i), positive outside the object. The tool tip is
commanded delta_d = lambda_d / k_n_hat inside the face, i.e. p_d = -delta_d, the static penetration of the
compliant contact at the desired squeeze.

All positions are in the world frame W [m]; joint references in rad, rad/s, rad/s^2.

Example::

    task = CircleTask(CircleTaskParams(), {"A465": model})   # model: a plant.robot.RobotModel
    task.check_reachable([0.0, 0.009, 0.018])  # raises InverseKinematicsError before a run
    ref = task.robot_reference("A465", 2.5)    # ref.q_d, ref.qd_dot, ...
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, Iterator, Mapping, NamedTuple

import numpy as np

from foundation.typed import NON_NEGATIVE, POSITIVE, FieldError, Typed, param
from plant.robot import InverseKinematicsError, RobotModel

FULL_TURN_RAD = 2.0 * math.pi
_E_X = np.array([1.0, 0.0, 0.0])


class PathAngle(NamedTuple):
    """Path angle omega [rad] and its first two time derivatives [rad/s, rad/s^2]."""

    omega_rad: float
    omega_dot_rad_s: float
    omega_ddot_rad_s2: float


class ObjectReference(NamedTuple):
    """Desired object-centre position [m], velocity [m/s] and acceleration [m/s^2], world frame."""

    x_o: np.ndarray
    xo_dot: np.ndarray
    xo_ddot: np.ndarray


class RobotReference(NamedTuple):
    """Tool-tip path (world frame: m, m/s, m/s^2) and joint references (rad, rad/s, rad/s^2) of one robot."""

    x_d: np.ndarray
    xd_dot: np.ndarray
    xd_ddot: np.ndarray
    q_d: np.ndarray
    qd_dot: np.ndarray
    qd_ddot: np.ndarray


def quintic_path_angle(t_s: float, start_time_s: float, end_time_s: float,
                       total_angle_rad: float = FULL_TURN_RAD) -> PathAngle:
    """Quintic rest-to-rest path angle from 0 (t <= t_i) to ``total_angle_rad`` (t >= t_f).

    Velocity and acceleration vanish at both ends and outside [t_i, t_f].
    """
    duration_s = end_time_s - start_time_s
    if not duration_s > 0.0:
        raise ValueError(f"the motion must end after it starts (t_i = {start_time_s} s, t_f = {end_time_s} s)")
    tau = min(max((t_s - start_time_s) / duration_s, 0.0), 1.0)
    tau2 = tau * tau
    omega = total_angle_rad * tau2 * tau * (10.0 - 15.0 * tau + 6.0 * tau2)
    omega_dot = total_angle_rad * tau2 * (30.0 - 60.0 * tau + 30.0 * tau2) / duration_s
    omega_ddot = total_angle_rad * tau * (60.0 - 180.0 * tau + 120.0 * tau2) / duration_s ** 2
    return PathAngle(omega, omega_dot, omega_ddot)


@dataclass(frozen=True)
class CircleTaskParams(Typed):
    """The circle task of spec §4 as the controllers know it (defaults: the seed-000 task)."""

    squeeze_force_N: float = param(10.0, "lambda_d, the desired squeeze of each robot", NON_NEGATIVE)
    start_time_s: float = param(1.0, "t_i, start of the circle motion")
    end_time_s: float = param(11.0, "t_f, end of the circle motion")
    circle_radius_m: float = param(0.05, "r_c, radius of the circle in the y-z plane", POSITIVE)
    controller_stiffness_estimate_N_per_m: float = param(2.0e4, "k_n hat, the contact stiffness the controllers "
                                                         "assume (p_d = -lambda_d / k_n hat)", POSITIVE)
    grasp_length_m: float = param(0.311, "L_g, distance between the two grasped faces", POSITIVE)
    centre_initial_m: tuple[float, float, float] = param((0.6555, 0.0, 0.400), "object centre x_o0 at t = 0, "
                                                         "world frame")

    def check_consistency(self) -> None:
        if not self.start_time_s < self.end_time_s:
            raise FieldError("start_time_s", self.start_time_s, "must be <", ("end_time_s",))


class CircleTask:
    """The circle task of spec §4 for the robots of ``models``.

    Args:
        params: the task.
        models: kinematic models keyed by robot name (the order of the robots). Only their kinematics are
            used, so a mass-scaled nominal model gives the same references. Robot ``name`` grasps the face
            on the side of its base.
    """

    def __init__(self, params: CircleTaskParams, models: Mapping[str, RobotModel]):
        self.start_time_s = params.start_time_s
        self.end_time_s = params.end_time_s
        self.circle_radius_m = params.circle_radius_m
        self.squeeze_force_N = params.squeeze_force_N
        self.stiffness_estimate_N_per_m = params.controller_stiffness_estimate_N_per_m
        self.grasp_length_m = params.grasp_length_m
        self.object_centre_initial_m = np.array(params.centre_initial_m, float)
        self.circle_centre_m = self.object_centre_initial_m - self.circle_radius_m * np.array([0.0, 1.0, 0.0])
        # Static penetration of the compliant contact at lambda_d; the constraint reference p_d = -delta_d.
        self.penetration_desired_m = self.squeeze_force_N / self.stiffness_estimate_N_per_m
        self.constraint_desired_m = -self.penetration_desired_m

        self.models = dict(models)
        self.robot_names = list(self.models)
        self._sign: dict[str, float] = {}
        for name in self.robot_names:
            # The grasp axis is world x; the face robot i holds is the one on the side of its base.
            side_m = float(self.models[name].params.base_position_m[0]) - self.object_centre_initial_m[0]
            if side_m == 0.0:
                raise ValueError(f"robot {name}: its base is level with the object centre along x, "
                                 "so the face it grasps is undefined")
            self._sign[name] = math.copysign(1.0, side_m)
        # Python-float copies for the per-sample path (numpy's per-call overhead dominates on 3-vectors).
        self._centre_f = tuple(float(c) for c in self.circle_centre_m)
        self._offset_f = {name: tuple(float(v) for v in self.face(name)[1]
                                      * (0.5 * self.grasp_length_m - self.penetration_desired_m))
                          for name in self.robot_names}
        # (tool-tip path, IK solution, Jacobian) at the times of the last check_reachable, which computes them
        # anyway, reused by robot_reference at the same times.
        self._reference_memo: dict[tuple[str, float], tuple] = {}

    # --- geometry -------------------------------------------------------------------------------
    def face_sign(self, name: str) -> float:
        """sigma_i: -1 if robot ``name`` holds the -x face of the object (A465), +1 for the +x face (A255)."""
        try:
            return self._sign[name]
        except KeyError:
            raise KeyError(f"unknown robot {name!r} (known: {self.robot_names})") from None

    def face(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(x_f,i [m], n_i): a point of robot ``name``'s constraint plane and its outward unit normal."""
        sigma = self.face_sign(name)
        return self.object_centre_initial_m + sigma * 0.5 * self.grasp_length_m * _E_X, sigma * _E_X

    def constraint(self, name: str, x_m: np.ndarray) -> float:
        """phi_i(x) = n_i^T (x - x_f,i) [m]; > 0 outside the object, -lambda/k_n at a compliant contact."""
        point, normal = self.face(name)
        return float(normal @ (np.asarray(x_m, float) - point))

    # --- references -----------------------------------------------------------------------------
    def path_angle(self, t_s: float) -> PathAngle:
        return quintic_path_angle(t_s, self.start_time_s, self.end_time_s)

    def _object_reference_floats(self, t_s: float) -> tuple[list, list, list]:
        """:meth:`object_reference` as three lists of Python floats (same arithmetic)."""
        omega, omega_dot, omega_ddot = self.path_angle(t_s)
        c, s = math.cos(omega), math.sin(omega)
        r = self.circle_radius_m
        cx, cy, cz = self._centre_f
        rv = r * omega_dot
        ra, rw2 = r * omega_ddot, r * omega_dot ** 2
        # x = x_cc + r [0, c, s]; v = r omega_dot [0, -s, c]; a = r omega_ddot [0, -s, c] - r omega_dot^2 [0, c, s]
        return ([cx + r * 0.0, cy + r * c, cz + r * s], [rv * 0.0, rv * -s, rv * c],
                [ra * 0.0 - rw2 * 0.0, ra * -s - rw2 * c, ra * c - rw2 * s])

    def object_reference(self, t_s: float) -> ObjectReference:
        """Desired object-centre motion at time ``t_s`` [s]."""
        x, v, a = self._object_reference_floats(t_s)
        return ObjectReference(np.array(x), np.array(v), np.array(a))

    def _tool_tip_path_floats(self, name: str, t_s: float) -> tuple[list, list, list]:
        x, v, a = self._object_reference_floats(t_s)
        try:
            o0, o1, o2 = self._offset_f[name]
        except KeyError:
            raise KeyError(f"unknown robot {name!r} (known: {self.robot_names})") from None
        return [x[0] + o0, x[1] + o1, x[2] + o2], v, a

    def tool_tip_path(self, name: str, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """x_d,i = x_o^d + n_i (L_g/2 - delta_d) and its derivatives (world frame, m, m/s, m/s^2)."""
        x, v, a = self._tool_tip_path_floats(name, t_s)
        return np.array(x), np.array(v), np.array(a)

    def _inverse_kinematics(self, name: str, t_s: float, x_d) -> np.ndarray:
        try:
            return self.models[name].ik(np.array(x_d))
        except InverseKinematicsError as exc:
            raise InverseKinematicsError(f"robot {name}: reference at t = {t_s:.4f} s is unreachable: {exc}") from exc

    def _reference_from(self, name: str, path: tuple, q_d: np.ndarray, jacobian: tuple) -> tuple:
        """(x_d, xd_dot, xd_ddot, q_d, qd_dot, qd_ddot) from the tool-tip path (x_d, xd_dot, xd_ddot), q_d = IK(x_d)
        and J(q_d) (9 floats, row-major): qd_dot = J^-1 xd_dot, qd_ddot = J^-1 (xd_ddot - Jdot(q_d, qd_dot) qd_dot)."""
        x_d, xd_dot, xd_ddot = path
        solve = _Solve3(jacobian)
        qd_dot = solve(xd_dot)
        k00, k01, k02, k10, k11, k12, k20, k21, k22 = self.models[name].jacobian_dot_rows(q_d, np.array(qd_dot))
        v0, v1, v2 = qd_dot
        rhs = [xd_ddot[0] - (k00 * v0 + k01 * v1 + k02 * v2),
               xd_ddot[1] - (k10 * v0 + k11 * v1 + k12 * v2),
               xd_ddot[2] - (k20 * v0 + k21 * v1 + k22 * v2)]
        return x_d, xd_dot, xd_ddot, q_d, qd_dot, solve(rhs)

    def robot_reference_floats(self, name: str, t_s: float) -> tuple:
        """:meth:`robot_reference` as (x_d, xd_dot, xd_ddot, q_d (array), qd_dot, qd_ddot), sequences of Python
        floats except q_d (the controllers' per-sample path). At the path points of the last
        :meth:`check_reachable` the tool-tip path, the IK solution and the Jacobian come from its memo."""
        memo = self._reference_memo.get((name, self._path_time(t_s)))
        if memo is not None:
            path, q_d, jacobian = memo
            return self._reference_from(name, path, q_d.copy(), jacobian)
        path = self._tool_tip_path_floats(name, t_s)
        q_d = self._inverse_kinematics(name, t_s, path[0])
        return self._reference_from(name, path, q_d, self.models[name].jacobian_rows(q_d))

    def robot_reference(self, name: str, t_s: float) -> RobotReference:
        """Tool-tip path and joint references of robot ``name`` at ``t_s``.

        q_d = IK(x_d), qd_dot = J^-1 xd_dot, qd_ddot = J^-1 (xd_ddot - Jdot(q_d, qd_dot) qd_dot).

        Raises:
            InverseKinematicsError: naming the robot and the time if x_d is unreachable.
        """
        x_d, xd_dot, xd_ddot, q_d, qd_dot, qd_ddot = self.robot_reference_floats(name, t_s)
        return RobotReference(np.array(x_d), np.array(xd_dot), np.array(xd_ddot), q_d, np.array(qd_dot),
                              np.array(qd_ddot))

    def _path_time(self, t_s: float) -> float:
        """The time in [t_i, t_f] whose path point is that of ``t_s``: the path angle is the quintic of the
        clamped time, so before t_i and after t_f it is the same point, bit for bit (the memo's key)."""
        return min(max(t_s, self.start_time_s), self.end_time_s)

    def sample_times(self, sample_time_s: float, n_samples: int) -> Iterator[float]:
        """The sample times ``k * sample_time_s`` (k = 0..n_samples) at which the path can differ: the first,
        those in [t_i, t_f] with one sample on either side, and the last -- before t_i and after t_f the path
        stands still, so checking these is checking every sample, in a count bounded by the task, not the run."""
        h = sample_time_s
        first = max(0, math.floor(self.start_time_s / h) - 1)
        last = min(n_samples, math.ceil(self.end_time_s / h) + 1)
        yield 0.0
        yield from (k * h for k in range(max(first, 1), last + 1))
        if last < n_samples:
            yield n_samples * h

    def check_reachable(self, times_s: Iterable[float], max_condition_number: float = 1.0e3) -> None:
        """Reject a task before a run: every robot's path must be reachable and away from singularities.

        Args:
            times_s: times to check, in order (a run checks :meth:`sample_times`, i.e. every sample).
            max_condition_number: largest accepted condition number of J(q_d) (J^-1 is used for the rates).

        Raises:
            InverseKinematicsError: naming the first robot and time that fail.
        """
        times: dict[float, float] = {}  # path time -> the first given time with that path point
        for t in np.asarray(list(times_s), float).ravel().tolist():
            times.setdefault(self._path_time(t), t)
        self._reference_memo = {}
        memo: dict[tuple[str, float], tuple] = {}
        for name in self.robot_names:
            memo.update(self._check_path(name, times, max_condition_number))
        self._reference_memo = memo

    def _check_path(self, name: str, times: dict[float, float], max_condition_number: float) -> dict:
        """:meth:`check_reachable` for robot ``name``: its memo entries, or InverseKinematicsError."""
        model = self.models[name]
        paths, jacobians, solutions, ik_error = [], [], [], None
        for t in times.values():
            path = self._tool_tip_path_floats(name, t)
            try:
                q_d = model.ik(np.array(path[0]))
            except InverseKinematicsError as exc:
                ik_error = InverseKinematicsError(f"robot {name}: reference at t = {t:.4f} s is unreachable: {exc}")
                ik_error.__cause__ = exc
                break
            paths.append(path)
            solutions.append(q_d)
            jacobians.append(model.jacobian_rows(q_d))
        given = list(times.values())
        # The first failing time wins, whether it fails on the condition number or on reach.
        if jacobians:
            conds = np.linalg.cond(np.array(jacobians).reshape(-1, 3, 3))
            bad = np.flatnonzero(~(conds <= max_condition_number))
            if bad.size:
                k = int(bad[0])
                raise InverseKinematicsError(
                    f"robot {name}: reference at t = {given[k]:.4f} s is too close to a singularity "
                    f"(cond(J) = {conds[k]:.3g} > {max_condition_number:.3g}) at q = "
                    f"{np.round(solutions[k], 4).tolist()} rad")
        if ik_error is not None:
            raise ik_error
        # the paths as tuples: a caller cannot change the memo through what robot_reference_floats returns
        return {(name, key): (tuple(map(tuple, path)), q_d, J)
                for key, path, q_d, J in zip(times, paths, solutions, jacobians)}


class _Solve3:
    """b -> J^-1 b for a 3x3 matrix ``J`` given as 9 floats, row-major, and 3 floats ``b``, by the cofactor
    inverse (J is well conditioned on the task: check_reachable bounds its condition number). A singular J
    falls back to LAPACK, which raises as np.linalg.solve does."""

    __slots__ = ("J", "inverse")

    def __init__(self, J: tuple):
        self.J = J
        a, b, c, d, e, f, g, h, i = J
        A, B, C = e * i - f * h, f * g - d * i, d * h - e * g
        det = a * A + b * B + c * C
        if not (det != 0.0 and math.isfinite(det)):
            self.inverse = None
            return
        inv = 1.0 / det
        self.inverse = ((A * inv, (c * h - b * i) * inv, (b * f - c * e) * inv),
                        (B * inv, (a * i - c * g) * inv, (c * d - a * f) * inv),
                        (C * inv, (b * g - a * h) * inv, (a * e - b * d) * inv))

    def __call__(self, rhs: list) -> list:
        if self.inverse is None:
            return np.linalg.solve(np.array(self.J).reshape(3, 3), np.array(rhs)).tolist()
        x, y, z = rhs
        return [r0 * x + r1 * y + r2 * z for r0, r1, r2 in self.inverse]
