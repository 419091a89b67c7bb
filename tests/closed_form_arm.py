"""Independent closed-form model of one elbow-type RRR arm, written from spec §1.2-§1.3 only.

It shares nothing with plant/robot.py except the parameter source, so the tests can check the
Pinocchio model against it. Positions in the world frame [m], joint quantities in rad and N m.
"""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np


class ClosedFormArm:
    """FK, J, Jdot, H (optionally with the rotor term), C and g of spec §1.2-§1.3."""

    def __init__(self, params: Mapping[str, Any], name: str):
        r = params["robots"][name]
        self.name = name
        self.p_b = np.array(r["base_position_m"], float)
        yaw = float(r["base_yaw_rad"])
        self.R = np.array([[math.cos(yaw), -math.sin(yaw), 0.0], [math.sin(yaw), math.cos(yaw), 0.0], [0, 0, 1.0]])
        self.d1, self.a2, self.a3 = r["d1_m"], r["a2_m"], r["a3_m"]
        self.I1z = r["I1z_kg_m2"]
        self.m2, self.lc2 = r["m2_kg"], r["lc2_m"]
        self.I2x, self.I2y, self.I2z = r["I2_kg_m2"]
        self.m3, self.lc3 = r["m3_kg"], r["lc3_m"]
        self.I3x, self.I3y, self.I3z = r["I3_kg_m2"]
        self.g0 = params["cell"]["gravity_m_per_s2"]
        motor = r["motor"]
        self.rotor = motor["gear_ratio"] ** 2 * motor["rotor_inertia_kg_m2"]

    def _trig(self, q):
        q1, q2, q3 = q
        return (math.cos(q1), math.sin(q1), math.cos(q2), math.sin(q2), math.cos(q3), math.sin(q3),
                math.cos(q2 + q3), math.sin(q2 + q3))

    def fk(self, q: np.ndarray) -> np.ndarray:
        c1, s1, c2, s2, _, _, c23, s23 = self._trig(q)
        r = self.a2 * c2 + self.a3 * c23
        Z = self.a2 * s2 + self.a3 * s23
        return self.p_b + self.R @ np.array([c1 * r, s1 * r, self.d1 + Z])

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        c1, s1, c2, s2, _, _, c23, s23 = self._trig(q)
        a3 = self.a3
        r = self.a2 * c2 + a3 * c23
        Z = self.a2 * s2 + a3 * s23
        Jb = np.array([[-s1 * r, -c1 * Z, -c1 * a3 * s23],
                       [c1 * r, -s1 * Z, -s1 * a3 * s23],
                       [0.0, r, a3 * c23]])
        return self.R @ Jb

    def jacobian_dot(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        c1, s1, c2, s2, _, _, c23, s23 = self._trig(q)
        a2, a3 = self.a2, self.a3
        v1, v2, v3 = v
        v23 = v2 + v3
        r = a2 * c2 + a3 * c23
        Z = a2 * s2 + a3 * s23
        rd = -(a2 * s2 * v2 + a3 * s23 * v23)
        Zd = a2 * c2 * v2 + a3 * c23 * v23
        Jbd = np.array([
            [-c1 * v1 * r - s1 * rd, s1 * v1 * Z - c1 * Zd, s1 * v1 * a3 * s23 - c1 * a3 * c23 * v23],
            [-s1 * v1 * r + c1 * rd, -c1 * v1 * Z - s1 * Zd, -c1 * v1 * a3 * s23 - s1 * a3 * c23 * v23],
            [0.0, rd, -a3 * s23 * v23]])
        return self.R @ Jbd

    def mass_matrix(self, q: np.ndarray, with_rotor: bool = True) -> np.ndarray:
        _, _, c2, s2, c3, _, c23, s23 = self._trig(q)
        a2, lc2, lc3, m2, m3 = self.a2, self.lc2, self.lc3, self.m2, self.m3
        A = a2 * c2 + lc3 * c23
        H11 = (self.I1z + self.I2x * s2 ** 2 + self.I2y * c2 ** 2 + self.I3x * s23 ** 2 + self.I3y * c23 ** 2
               + m2 * lc2 ** 2 * c2 ** 2 + m3 * A ** 2)
        H22 = self.I2z + self.I3z + m2 * lc2 ** 2 + m3 * (a2 ** 2 + lc3 ** 2 + 2 * a2 * lc3 * c3)
        H23 = self.I3z + m3 * (lc3 ** 2 + a2 * lc3 * c3)
        H33 = self.I3z + m3 * lc3 ** 2
        H = np.array([[H11, 0.0, 0.0], [0.0, H22, H23], [0.0, H23, H33]])
        if with_rotor:
            H += self.rotor * np.eye(3)
        return H

    def coriolis_matrix(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        _, _, c2, s2, _, s3, c23, s23 = self._trig(q)
        a2, lc2, lc3, m2, m3 = self.a2, self.lc2, self.lc3, self.m2, self.m3
        A = a2 * c2 + lc3 * c23
        B = a2 * s2 + lc3 * s23
        P2 = (2 * (self.I2x - self.I2y) * s2 * c2 + 2 * (self.I3x - self.I3y) * s23 * c23
              - 2 * m2 * lc2 ** 2 * c2 * s2 - 2 * m3 * A * B)
        P3 = 2 * (self.I3x - self.I3y) * s23 * c23 - 2 * m3 * A * lc3 * s23
        h = -m3 * a2 * lc3 * s3
        v1, v2, v3 = v
        return np.array([[0.5 * (P2 * v2 + P3 * v3), 0.5 * P2 * v1, 0.5 * P3 * v1],
                         [-0.5 * P2 * v1, h * v3, h * (v2 + v3)],
                         [-0.5 * P3 * v1, -h * v2, 0.0]])

    def gravity(self, q: np.ndarray) -> np.ndarray:
        _, _, c2, _, _, _, c23, _ = self._trig(q)
        return np.array([0.0,
                         self.g0 * (self.m2 * self.lc2 * c2 + self.m3 * (self.a2 * c2 + self.lc3 * c23)),
                         self.g0 * self.m3 * self.lc3 * c23])

    def potential_energy(self, q: np.ndarray) -> float:
        """m g z of the link centres of mass above the base plane (plus a constant)."""
        _, _, _, s2, _, _, _, s23 = self._trig(q)
        z2 = self.d1 + self.lc2 * s2
        z3 = self.d1 + self.a2 * s2 + self.lc3 * s23
        return self.g0 * (self.m2 * z2 + self.m3 * z3) + self.g0 * (self.m2 + self.m3) * self.p_b[2]
