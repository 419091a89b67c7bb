"""Rigid-body model of one elbow-type RRR arm (joints 1-3 of a CRS A465 or A255), built with Pinocchio.

Frames and conventions (spec §0.3, §1.2):
  * world frame W: origin at the A465 base, z up, gravity (0, 0, -g0);
  * the arm base sits at ``base_position_m`` with yaw ``base_yaw_rad`` about world z;
  * q1 turns the column about the base z axis; q2 = 0 means a horizontal upper arm, q2 = pi/2 a vertical
    one; q3 = 0 means the forearm in line with the upper arm (standard DH: alpha1 = +pi/2);
  * the tool tip lies on the forearm axis at ``a3_m`` from the elbow (braked, straight wrist).

The model is the Pinocchio model (``RobotModel.model``) with the rotor inertias r^2 J_m as armature, so
``mass_matrix`` is H(q) + diag(r^2 J_m) of eq. (1.1) and ``aba`` solves (1.1) for the joint accelerations.
Friction (viscous and smoothed Coulomb) is kept outside Pinocchio in :meth:`RobotModel.friction_torque`.
The two robots differ only in their :class:`RobotParams` (and motors: the rotor inertias).
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from foundation.typed import NON_NEGATIVE, POSITIVE, FieldError, Range, Typed, param

if TYPE_CHECKING:
    from .motor import MotorParams


LWA = pin.LOCAL_WORLD_ALIGNED
#: The translational rows of one of Pinocchio's (6, 3) frame Jacobians as 9 Python floats, row-major, read in one
#: call (Pinocchio returns C-ordered arrays; one that is not raises ValueError).
translational_rows = struct.Struct("9d").unpack_from


class InverseKinematicsError(ValueError):
    """The requested tool-tip position is outside the arm's reach or joint limits."""


VECTOR3 = (0.0, 0.0, 0.0)
#: a pose inside the joint limits of both arms, the blocks' default start (shoulder at 45 deg, elbow at -90 deg)
MID_RANGE_POSE_RAD = (0.0, math.pi / 4, -math.pi / 2)


@dataclass(frozen=True)
class RobotParams(Typed):
    """Geometry, masses and friction of one arm (joints 1-3), SI units; defaults: the CRS A465 (spec §1)."""

    index: int = param(1, "the arm's number in its cell; messages name the arm 'robot <index>'", Range(1.0))
    base_position_m: tuple[float, float, float] = param(VECTOR3, "arm base position in the world frame")
    base_yaw_rad: float = param(0.0, "arm base yaw about world z")
    d1_m: float = param(0.3302, "floor to shoulder height", POSITIVE)
    a2_m: float = param(0.3048, "upper-arm length (shoulder to elbow)", POSITIVE)
    a3_m: float = param(0.5064, "elbow to tool tip (forearm, flange and tool)", POSITIVE)
    I1z_kg_m2: float = param(0.10, "column inertia about joint 1", NON_NEGATIVE)
    m2_kg: float = param(6.0, "upper-arm mass", POSITIVE)
    lc2_m: float = param(0.15, "joint 2 to the upper arm's centre of mass", POSITIVE)
    I2_kg_m2: tuple[float, float, float] = param((0.004, 0.046, 0.046), "upper-arm principal inertias (along the "
                                                 "link, normal, joint axis) about its centre of mass", NON_NEGATIVE)
    m3_kg: float = param(4.5, "forearm mass (with braked wrist, flange, sensor and tool)", POSITIVE)
    lc3_m: float = param(0.22, "joint 3 to the forearm's centre of mass", POSITIVE)
    I3_kg_m2: tuple[float, float, float] = param((0.004, 0.09, 0.09), "forearm principal inertias (along the link, "
                                                 "normal, joint axis) about its centre of mass", NON_NEGATIVE)
    viscous_N_m_s_per_rad: tuple[float, float, float] = param((2.0, 2.0, 1.5), "joint viscous friction (with the "
                                                              "reflected motor viscous term)", NON_NEGATIVE)
    coulomb_N_m: tuple[float, float, float] = param((1.0, 1.2, 0.8), "joint Coulomb friction", NON_NEGATIVE)
    coulomb_smoothing_rad_per_s: float = param(0.01, "v_s of the smoothed Coulomb term f_c tanh(qdot / v_s)",
                                               POSITIVE)
    joint_min_rad: tuple[float, float, float] = param((-3.0543261909900767, 0.0, -3.490658503988659),
                                                      "lower joint limits")
    joint_max_rad: tuple[float, float, float] = param((3.0543261909900767, 3.141592653589793, 0.3490658503988659),
                                                      "upper joint limits")

    @property
    def label(self) -> str:
        """How messages name this arm: ``robot <index>`` (a block knows no scenario's robot names)."""
        return f"robot {self.index}"

    def check_consistency(self) -> None:
        for j, (low, high) in enumerate(zip(self.joint_min_rad, self.joint_max_rad)):
            if not low < high:
                raise FieldError(f"joint_min_rad[{j + 1}]", low, "must be <", (f"joint_max_rad[{j + 1}]",))


def gravity_param(description: str = "gravity acceleration g0 (world z up, gravity along -z)") -> float:
    """The one declaration of g0 [m/s^2], a field of every block that feels gravity."""
    return param(9.81, description, NON_NEGATIVE)


@dataclass(frozen=True)
class RigidBodyParams:
    """What the Pinocchio model of one arm is built from (derived from the typed parameters, SI units)."""

    name: str
    base_position_m: np.ndarray
    base_yaw_rad: float
    d1_m: float
    a2_m: float
    a3_m: float
    I1z_kg_m2: float
    m2_kg: float
    lc2_m: float
    I2_kg_m2: np.ndarray
    m3_kg: float
    lc3_m: float
    I3_kg_m2: np.ndarray
    viscous_N_m_s_per_rad: np.ndarray
    coulomb_N_m: np.ndarray
    coulomb_smoothing_rad_per_s: float
    joint_min_rad: np.ndarray
    joint_max_rad: np.ndarray
    rotor_inertia_joint_kg_m2: np.ndarray  # r^2 J_m per joint, from the motor parameters
    gravity_m_per_s2: float

    @classmethod
    def of(cls, name: str, robot: RobotParams, motor: "MotorParams", gravity_m_per_s2: float) -> "RigidBodyParams":
        """The arm ``name`` (in messages) with geometry ``robot``, rotor inertias from ``motor``, gravity g0."""
        rotor = motor.gear_ratio ** 2 * motor.rotor_inertia_kg_m2
        return cls(
            name=name, base_position_m=np.array(robot.base_position_m, float), base_yaw_rad=robot.base_yaw_rad,
            d1_m=robot.d1_m, a2_m=robot.a2_m, a3_m=robot.a3_m, I1z_kg_m2=robot.I1z_kg_m2,
            m2_kg=robot.m2_kg, lc2_m=robot.lc2_m, I2_kg_m2=np.array(robot.I2_kg_m2, float),
            m3_kg=robot.m3_kg, lc3_m=robot.lc3_m, I3_kg_m2=np.array(robot.I3_kg_m2, float),
            viscous_N_m_s_per_rad=np.array(robot.viscous_N_m_s_per_rad, float),
            coulomb_N_m=np.array(robot.coulomb_N_m, float), coulomb_smoothing_rad_per_s=robot.coulomb_smoothing_rad_per_s,
            joint_min_rad=np.array(robot.joint_min_rad, float), joint_max_rad=np.array(robot.joint_max_rad, float),
            rotor_inertia_joint_kg_m2=np.full(3, rotor, float), gravity_m_per_s2=float(gravity_m_per_s2))

    def scaled(self, factor: float) -> "RigidBodyParams":
        """Masses, inertias and friction scaled by ``factor`` (a deliberately wrong nominal model)."""
        return replace(
            self, I1z_kg_m2=self.I1z_kg_m2 * factor, m2_kg=self.m2_kg * factor, m3_kg=self.m3_kg * factor,
            I2_kg_m2=self.I2_kg_m2 * factor, I3_kg_m2=self.I3_kg_m2 * factor,
            rotor_inertia_joint_kg_m2=self.rotor_inertia_joint_kg_m2 * factor,
            viscous_N_m_s_per_rad=self.viscous_N_m_s_per_rad * factor, coulomb_N_m=self.coulomb_N_m * factor)


def _rot_z(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def build_pinocchio_model(p: RigidBodyParams) -> tuple[pin.Model, int]:
    """Pinocchio model of the arm and the frame id of its tool tip ("tool_tip")."""
    model = pin.Model()
    model.name = p.name
    model.gravity = pin.Motion(np.array([0.0, 0.0, -p.gravity_m_per_s2]), np.zeros(3))
    base = pin.SE3(_rot_z(p.base_yaw_rad), p.base_position_m.copy())
    j1 = model.addJoint(0, pin.JointModelRZ(), base, "joint1")
    # Link 1 (the column) only contributes I1z: its centre of mass is on the joint-1 axis.
    model.appendBodyToJoint(j1, pin.Inertia(0.0, np.zeros(3), np.diag([0.0, 0.0, p.I1z_kg_m2])), pin.SE3.Identity())
    # DH alpha1 = +pi/2: joint-2 frame z is the horizontal shoulder axis, x along the upper arm.
    shoulder = pin.SE3(pin.utils.rotate("x", math.pi / 2), np.array([0.0, 0.0, p.d1_m]))
    j2 = model.addJoint(j1, pin.JointModelRZ(), shoulder, "joint2")
    model.appendBodyToJoint(j2, pin.Inertia(p.m2_kg, np.array([p.lc2_m, 0.0, 0.0]), np.diag(p.I2_kg_m2)),
                            pin.SE3.Identity())
    j3 = model.addJoint(j2, pin.JointModelRZ(), pin.SE3(np.eye(3), np.array([p.a2_m, 0.0, 0.0])), "joint3")
    model.appendBodyToJoint(j3, pin.Inertia(p.m3_kg, np.array([p.lc3_m, 0.0, 0.0]), np.diag(p.I3_kg_m2)),
                            pin.SE3.Identity())
    tip = model.addFrame(pin.Frame("tool_tip", j3, 0, pin.SE3(np.eye(3), np.array([p.a3_m, 0.0, 0.0])),
                                   pin.FrameType.OP_FRAME))
    model.armature = np.array(p.rotor_inertia_joint_kg_m2, float)
    model.lowerPositionLimit = p.joint_min_rad.copy()
    model.upperPositionLimit = p.joint_max_rad.copy()
    return model, tip


class RobotModel:
    """Kinematics and dynamics of one arm; Pinocchio model and data kept apart, as in Pinocchio's examples.

    All positions and velocities of the tool tip are in the world frame (m, m/s); joint quantities in
    rad, rad/s, rad/s^2 and N m.
    """

    def __init__(self, params: RigidBodyParams):
        self.params = params
        self.model, self.tip_frame = build_pinocchio_model(params)
        self.data = self.model.createData()
        self._R = _rot_z(params.base_yaw_rad)
        self._viscous = params.viscous_N_m_s_per_rad
        self._coulomb = params.coulomb_N_m
        self._vs = params.coulomb_smoothing_rad_per_s

    # --- kinematics ---------------------------------------------------------------------------
    def fk(self, q: np.ndarray) -> np.ndarray:
        """Tool-tip position in the world frame [m]."""
        pin.forwardKinematics(self.model, self.data, q)
        return pin.updateFramePlacement(self.model, self.data, self.tip_frame).translation.copy()

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """Translational tool-tip Jacobian in the world frame (3x3) [m/rad]."""
        return np.array(self.jacobian_rows(q)).reshape(3, 3)

    def jacobian_rows(self, q: np.ndarray) -> tuple:
        """:meth:`jacobian` as 9 Python floats, row-major (J_00, J_01, J_02, J_10, ...)."""
        return translational_rows(pin.computeFrameJacobian(self.model, self.data, q, self.tip_frame, LWA))

    def tip_state(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(position [m], velocity [m/s], Jacobian) of the tool tip in the world frame, in one pass."""
        model, data = self.model, self.data
        pin.forwardKinematics(model, data, q, v)
        x = pin.updateFramePlacement(model, data, self.tip_frame).translation.copy()
        J = pin.computeFrameJacobian(model, data, q, self.tip_frame, pin.LOCAL_WORLD_ALIGNED)[:3].copy()
        return x, J @ v, J

    def jacobian_dot(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Time derivative of the translational Jacobian along joint velocity ``v`` (3x3)."""
        return np.array(self.jacobian_dot_rows(q, v)).reshape(3, 3)

    def jacobian_dot_rows(self, q: np.ndarray, v: np.ndarray) -> tuple:
        """:meth:`jacobian_dot` as 9 Python floats, row-major."""
        pin.computeJointJacobiansTimeVariation(self.model, self.data, q, v)
        pin.updateFramePlacement(self.model, self.data, self.tip_frame)
        return translational_rows(pin.getFrameJacobianTimeVariation(self.model, self.data, self.tip_frame, LWA))

    def ik(self, x: np.ndarray) -> np.ndarray:
        """Closed-form inverse kinematics, elbow-up branch (q3 < 0), spec §1.2.

        Raises:
            InverseKinematicsError: if ``x`` is out of reach or the solution violates a joint limit.
        """
        p = self.params
        xb0, xb1, xb2 = (self._R.T @ (np.asarray(x, float) - p.base_position_m)).tolist()
        rho = math.hypot(xb0, xb1)
        zp = xb2 - p.d1_m
        D = (rho * rho + zp * zp - p.a2_m ** 2 - p.a3_m ** 2) / (2.0 * p.a2_m * p.a3_m)
        if not abs(D) < 1.0:
            raise InverseKinematicsError(
                f"{p.name}: tool-tip position {np.round(x, 6).tolist()} m is out of reach "
                f"(distance {math.hypot(rho, zp):.4f} m from the shoulder, reach "
                f"[{abs(p.a2_m - p.a3_m):.4f}, {p.a2_m + p.a3_m:.4f}] m)")
        q1 = math.atan2(xb1, xb0)
        q3 = math.atan2(-math.sqrt(1.0 - D * D), D)
        q2 = math.atan2(zp, rho) - math.atan2(p.a3_m * math.sin(q3), p.a2_m + p.a3_m * math.cos(q3))
        for j, (q_j, low, high) in enumerate(zip((q1, q2, q3), p.joint_min_rad.tolist(), p.joint_max_rad.tolist())):
            if q_j < low - 1e-12 or q_j > high + 1e-12:
                raise InverseKinematicsError(
                    f"{p.name}: tool-tip position {np.round(x, 6).tolist()} m needs q{j + 1} = {q_j:.4f} rad, "
                    f"outside the joint limits [{low:.4f}, {high:.4f}] rad")
        return np.array([q1, q2, q3])

    # --- dynamics -----------------------------------------------------------------------------
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """H(q) + diag(r^2 J_m) [kg m^2] (rotor inertias included through Pinocchio's armature)."""
        M = pin.crba(self.model, self.data, q)
        return np.triu(M) + np.triu(M, 1).T

    def coriolis_matrix(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """C(q, v) from the Christoffel symbols (so that dH/dt - 2C is skew-symmetric) [N m s/rad]."""
        return pin.computeCoriolisMatrix(self.model, self.data, q, v).copy()

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """g(q) [N m]."""
        return pin.computeGeneralizedGravity(self.model, self.data, q).copy()

    def rnea(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """(H + r^2 J_m) a + C(q, v) v + g(q), friction excluded [N m]."""
        return pin.rnea(self.model, self.data, q, v, a).copy()

    def aba(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Joint accelerations solving (H + r^2 J_m) a + C v + g = tau (friction excluded) [rad/s^2]."""
        return pin.aba(self.model, self.data, q, v, tau).copy()

    def friction_torque(self, v: np.ndarray) -> np.ndarray:
        """D v + f_c tanh(v / v_s), the joint friction of eq. (1.1) [N m]."""
        return self._viscous * v + self._coulomb * np.tanh(v / self._vs)

    def kinetic_energy(self, q: np.ndarray, v: np.ndarray) -> float:
        return 0.5 * float(v @ self.mass_matrix(q) @ v)

    def potential_energy(self, q: np.ndarray) -> float:
        return float(pin.computePotentialEnergy(self.model, self.data, q))


def robot_model(name: str, robot: RobotParams, motor: "MotorParams", gravity_m_per_s2: float) -> RobotModel:
    """The :class:`RobotModel` of arm ``name`` from its typed parameters."""
    return RobotModel(RigidBodyParams.of(name, robot, motor, gravity_m_per_s2))
