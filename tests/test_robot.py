"""Arm kinematics and dynamics (spec §1, §9.1): Pinocchio model vs the independent closed form and §1.4."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from closed_form_arm import ClosedFormArm
from conftest import load_circle
from plant.robot import InverseKinematicsError, RobotModel

ROBOTS = ["A465", "A255"]
# Spec §1.4 "higher-precision values" (Pinocchio and closed form agreed to 1e-14 there).
TEST_Q = np.array([0.3, 1.2, -1.6])
TEST_QDOT = np.array([0.2, -0.1, 0.3])
SPEC_TEST_POINT = {
    "A465": dict(fk=[0.55110681, 0.17047731, 0.41708406], H11=0.64528511, H22=0.88924165, H23=0.29898899,
                 Cqdot=[0.03052431, 0.02138746, -0.00907808], g23=[17.02017596, 8.94525227]),
    "A255": dict(fk=[0.76687901, -0.13738272, 0.33310138], H11=0.1953122, H22=0.26649199, H23=0.09013,
                 Cqdot=[0.00916917, 0.00645469, -0.00273285], g23=[6.1250405, 3.25281901]),
}
SPEC_INITIAL = {
    "A465": dict(x=[0.5005, 0.0, 0.400], q0=[0.0, 1.40665338, -1.88011497],
                 H=[[0.78229506, 0, 0], [0, 1.05315121, 0.21594377], [0, 0.21594377, 0.6378]],
                 g=[0.0, 12.28496784, 8.6435448]),
    "A255": dict(x=[0.8105, 0.0, 0.400], q0=[0.0, 1.53017453, -1.79970697],
                 H=[[0.20357248, 0, 0], [0, 0.30809347, 0.07205074], [0, 0.07205074, 0.17056]],
                 g=[0.0, 3.72599271, 3.40409336]),
}
SPEC_TOL = 1e-7     # the spec values carry 7-8 decimals
MODEL_TOL = 1e-9    # Pinocchio vs closed form: both exact, only round-off differs


@pytest.fixture(scope="module")
def params():
    return load_circle()


@pytest.fixture(scope="module", params=ROBOTS)
def arm(request, params):
    name = request.param
    return name, params.robot(name).plant.rigid_body_model(), ClosedFormArm(params, name)


def params_index(name: str) -> int:
    """The index the circle file gives robot ``name`` (its plant block names it ``robot <index>``)."""
    return load_circle().robot(name).index


def random_configurations(model: RobotModel, count: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    lo, hi = model.params.joint_min_rad, model.params.joint_max_rad
    return [rng.uniform(lo, hi) for _ in range(count)]


def test_spec_values_at_test_point(arm):
    name, model, closed = arm
    ref = SPEC_TEST_POINT[name]
    rotor = np.diag(model.params.rotor_inertia_joint_kg_m2)
    for H, Cv, g, x in ((model.mass_matrix(TEST_Q) - rotor, model.coriolis_matrix(TEST_Q, TEST_QDOT) @ TEST_QDOT,
                         model.gravity(TEST_Q), model.fk(TEST_Q)),
                        (closed.mass_matrix(TEST_Q, with_rotor=False),
                         closed.coriolis_matrix(TEST_Q, TEST_QDOT) @ TEST_QDOT, closed.gravity(TEST_Q),
                         closed.fk(TEST_Q))):
        np.testing.assert_allclose(x, ref["fk"], atol=SPEC_TOL)
        np.testing.assert_allclose([H[0, 0], H[1, 1], H[1, 2]], [ref["H11"], ref["H22"], ref["H23"]], atol=SPEC_TOL)
        np.testing.assert_allclose([H[0, 1], H[0, 2]], [0.0, 0.0], atol=1e-12)
        np.testing.assert_allclose(Cv, ref["Cqdot"], atol=SPEC_TOL)
        np.testing.assert_allclose(g, [0.0, *ref["g23"]], atol=SPEC_TOL)


def test_spec_values_at_initial_configuration(arm, params):
    name, model, _ = arm
    ref = SPEC_INITIAL[name]
    # §3.6: tool tip delta = lambda_d / k_n inside the face of the object at its nominal centre.
    sigma = -1.0 if params["robots"][name]["index"] == 1 else 1.0
    delta = params["task"]["squeeze_force_N"] / params["object"]["normal_stiffness_N_per_m"]
    x0 = np.array(params["object"]["centre_initial_m"]) + sigma * (
        0.5 * params["object"]["grasp_length_m"] - delta) * np.array([1.0, 0.0, 0.0])
    np.testing.assert_allclose(x0, ref["x"], atol=1e-12)
    q0 = model.ik(x0)
    np.testing.assert_allclose(q0, ref["q0"], atol=SPEC_TOL)
    np.testing.assert_allclose(model.mass_matrix(q0), ref["H"], atol=SPEC_TOL)
    np.testing.assert_allclose(model.gravity(q0), ref["g"], atol=SPEC_TOL)


def test_pinocchio_matches_closed_form(arm):
    _, model, closed = arm
    rng = np.random.default_rng(7)
    for q in random_configurations(model, 25, seed=1):
        v, a = rng.normal(size=3), rng.normal(size=3)
        H = closed.mass_matrix(q)
        C = closed.coriolis_matrix(q, v)
        g = closed.gravity(q)
        np.testing.assert_allclose(model.fk(q), closed.fk(q), atol=MODEL_TOL)
        np.testing.assert_allclose(model.jacobian(q), closed.jacobian(q), atol=MODEL_TOL)
        np.testing.assert_allclose(model.jacobian_dot(q, v), closed.jacobian_dot(q, v), atol=MODEL_TOL)
        np.testing.assert_allclose(model.mass_matrix(q), H, atol=MODEL_TOL)
        np.testing.assert_allclose(model.coriolis_matrix(q, v), C, atol=MODEL_TOL)
        np.testing.assert_allclose(model.gravity(q), g, atol=MODEL_TOL)
        np.testing.assert_allclose(model.rnea(q, v, a), H @ a + C @ v + g, atol=MODEL_TOL)
        np.testing.assert_allclose(model.aba(q, v, H @ a + C @ v + g), a, atol=MODEL_TOL)
        x, xdot, J = model.tip_state(q, v)
        np.testing.assert_allclose(x, closed.fk(q), atol=MODEL_TOL)
        np.testing.assert_allclose(xdot, closed.jacobian(q) @ v, atol=MODEL_TOL)
        np.testing.assert_allclose(model.potential_energy(q), closed.potential_energy(q), atol=MODEL_TOL)
        np.testing.assert_allclose(model.kinetic_energy(q, v), 0.5 * v @ H @ v, atol=MODEL_TOL)


def along(f, q: np.ndarray, v: np.ndarray, eps: float = 1e-6):
    """Central difference of ``f`` at ``q`` along ``v``: (f(q + eps v) - f(q - eps v)) / (2 eps)."""
    return (np.asarray(f(q + eps * v)) - np.asarray(f(q - eps * v))) / (2 * eps)


def test_jacobians_match_finite_differences(arm):
    _, model, _ = arm
    rng = np.random.default_rng(3)
    for q in random_configurations(model, 10, seed=2):
        v = rng.normal(size=3)
        np.testing.assert_allclose(model.jacobian(q), np.column_stack([along(model.fk, q, e) for e in np.eye(3)]),
                                   atol=1e-8)
        np.testing.assert_allclose(model.jacobian_dot(q, v), along(model.jacobian, q, v), atol=1e-8)


def test_gravity_is_gradient_of_potential_energy(arm):
    _, model, _ = arm
    for q in random_configurations(model, 5, seed=4):
        grad = [along(model.potential_energy, q, e) for e in np.eye(3)]
        np.testing.assert_allclose(model.gravity(q), grad, atol=1e-7)


def test_ik_round_trip_on_elbow_up_branch(arm):
    _, model, _ = arm
    p = model.params
    rng = np.random.default_rng(5)
    checked = 0
    while checked < 50:
        q = np.array([rng.uniform(-2.5, 2.5), rng.uniform(0.05, 3.0), rng.uniform(-3.0, -0.05)])
        # The closed-form IK returns q1 = atan2(y, x): it assumes the tool tip in front of the column (r > 0).
        if p.a2_m * np.cos(q[1]) + p.a3_m * np.cos(q[1] + q[2]) <= 1e-3:
            continue
        np.testing.assert_allclose(model.ik(model.fk(q)), q, atol=1e-9)
        checked += 1


def test_ik_rejects_points_out_of_reach(arm):
    name, model, _ = arm
    p = model.params
    shoulder = p.base_position_m + np.array([0.0, 0.0, p.d1_m])
    too_far = shoulder + np.array([0.0, 1.0, 0.0]) * (p.a2_m + p.a3_m) * 1.01
    too_close = shoulder + np.array([0.0, 0.0, 1.0]) * abs(p.a2_m - p.a3_m) * 0.99
    for x in (too_far, too_close):
        with pytest.raises(InverseKinematicsError, match=f"robot {params_index(name)}"):  # the block's name for it
            model.ik(x)


def test_ik_rejects_joint_limit_violation(arm):
    name, model, _ = arm
    # Upper arm pointing below the horizontal (q2 < 0) is reachable geometrically but outside the limits.
    q = np.array([0.0, -0.3, -1.0])
    with pytest.raises(InverseKinematicsError, match=rf"robot {params_index(name)}: .*q2.*joint limits"):
        model.ik(model.fk(q))


def test_hdot_minus_2c_is_skew_symmetric(arm):
    _, model, _ = arm
    rng = np.random.default_rng(8)
    for q in random_configurations(model, 10, seed=6):
        v = rng.normal(size=3)
        N = along(model.mass_matrix, q, v) - 2.0 * model.coriolis_matrix(q, v)
        np.testing.assert_allclose(N + N.T, np.zeros((3, 3)), atol=1e-8)
        # Hence the Coriolis forces do no work: v^T (Hdot/2 - C) v = 0.
        assert abs(v @ N @ v) < 1e-8


def test_energy_is_conserved_without_actuation_and_friction(arm):
    _, model, _ = arm
    q0 = np.array([0.3, 1.2, -1.6])
    v0 = np.array([1.5, -1.0, 2.0])
    rtol, atol = 1e-11, 1e-12

    def rhs(_t, s):
        return np.concatenate([s[3:], model.aba(s[:3], s[3:], np.zeros(3))])

    sol = solve_ivp(rhs, (0.0, 2.0), np.concatenate([q0, v0]), method="DOP853", rtol=rtol, atol=atol,
                    dense_output=False, t_eval=np.linspace(0.0, 2.0, 81))
    assert sol.success
    energy = np.array([model.kinetic_energy(s[:3], s[3:]) + model.potential_energy(s[:3]) for s in sol.y.T])
    kinetic = np.array([model.kinetic_energy(s[:3], s[3:]) for s in sol.y.T])
    # The arm really moves: gravity trades a good part of the kinetic energy back and forth.
    assert kinetic.max() - kinetic.min() > 0.2 * kinetic.max()
    # A relative integration error of order rtol on the state moves the energy by about rtol times its scale;
    # allow that to accumulate over the ~1e2 accepted steps. (Missing rotor inertia in aba or in the kinetic
    # energy would instead drift by a good fraction of the scale.)
    scale = kinetic.max() + np.ptp([model.potential_energy(s[:3]) for s in sol.y.T])
    assert np.ptp(energy) < 1e2 * rtol * scale


def test_friction_torque_is_viscous_plus_smoothed_coulomb(arm):
    _, model, _ = arm
    p = model.params
    fast = np.array([1.0, -2.0, 0.5])            # |v| >> v_s: Coulomb term saturated
    np.testing.assert_allclose(model.friction_torque(fast), p.viscous_N_m_s_per_rad * fast + p.coulomb_N_m * np.sign(fast),
                               rtol=1e-12)
    np.testing.assert_allclose(model.friction_torque(np.zeros(3)), np.zeros(3))
    np.testing.assert_allclose(model.friction_torque(-fast), -model.friction_torque(fast))


def test_robots_differ_only_in_parameters(params):
    a465 = params.robot("A465").plant.rigid_body_params()
    a255 = params.robot("A255").plant.rigid_body_params()
    assert (params.robot("A465").index, params.robot("A255").index) == (1, 2)
    assert a465.a3_m != a255.a3_m
    scaled = a465.scaled(1.3)
    np.testing.assert_allclose(RobotModel(scaled).mass_matrix(TEST_Q), 1.3 * RobotModel(a465).mass_matrix(TEST_Q))
    np.testing.assert_allclose(RobotModel(scaled).fk(TEST_Q), RobotModel(a465).fk(TEST_Q))
