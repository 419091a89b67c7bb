"""The projectors of a scalar plane constraint (spec §3.8) in matrix form, written from the spec for tests.

Independent of ``controller.hybrid.ScalarConstraint`` (which applies the same operators to vectors on
Python floats): here J_phi, J_phi^+, P and Q are numpy matrices built from their definitions, and the
derivatives from the closed forms of §3.8.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np


class ConstraintProjection(NamedTuple):
    """Projectors of one scalar constraint at q; a = J_phi^T."""

    a: np.ndarray            # J_phi^T (3,) [m/rad]
    J_phi_pinv: np.ndarray   # J_phi^+ = J_phi^T (J_phi J_phi^T)^-1 (3,) [rad/m]
    P: np.ndarray            # J_phi^+ J_phi (3x3), normal-space projector
    Q: np.ndarray            # I - P (3x3), tangent-space projector (rank 2)


def constraint_projection(jacobian: np.ndarray, normal: np.ndarray) -> ConstraintProjection:
    """J_phi = n^T J and its projectors for the plane constraint phi(x) = n^T (x - x_f)."""
    J_phi = (normal @ jacobian[:3]).reshape(1, -1)
    J_phi_pinv = J_phi.T @ np.linalg.inv(J_phi @ J_phi.T)
    P = J_phi_pinv @ J_phi
    return ConstraintProjection(J_phi[0], J_phi_pinv[:, 0], P, np.eye(P.shape[0]) - P)


def projection_derivatives(a: np.ndarray, a_dot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(Pdot, J_phi^+dot) for a = J_phi^T and its time derivative a_dot (spec §3.8); Qdot = -Pdot."""
    aa = float(a @ a)
    a_adot = float(a @ a_dot)
    P_dot = (np.outer(a_dot, a) + np.outer(a, a_dot)) / aa - 2.0 * a_adot * np.outer(a, a) / aa ** 2
    return P_dot, a_dot / aa - 2.0 * a_adot * a / aa ** 2
