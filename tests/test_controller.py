"""Hybrid force/position controller (spec §3.8, §5): projectors, control law identities, closed loop."""
from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest

from closed_form_arm import ClosedFormArm
from controller.hybrid import HybridController, ScalarConstraint
from controller.performance import l2_index
from conftest import load_circle
from observer.velocity import VelocityObserver
from plant.motor import Motors

ROBOTS = ["A465", "A255"]
TORQUE_TOL = 1e-9   # N m; identities of the law hold to round-off
WALL_SIM_STEP_S = 0.25e-3   # RK4 step of the in-test plant (spec §8.3), independent of the product's setting


def controller(variant: str = "baseline", name: str = "A465", **overrides) -> HybridController:
    ov = {"controller.variant": variant}
    ov.update({k.replace("__", "."): v for k, v in overrides.items()})
    return HybridController(load_circle(ov).robot(name).controller)


def zero_error_inputs(ctrl: HybridController, t: float):
    """Inputs with q = q_d, q_hat = q, lambda = lambda_d and q_o_dot = qd_dot (the observer has converged)."""
    ref = ctrl.task.robot_reference(ctrl.name, t)
    return (t, ref.q_d, ctrl.lambda_d_N, ref.q_d, ref.qd_dot, ref.qd_dot), ref


def perturbed_inputs(ctrl: HybridController, t: float, seed: int):
    rng = np.random.default_rng(seed)
    ref = ctrl.task.robot_reference(ctrl.name, t)
    q = ref.q_d + 0.01 * rng.normal(size=3)
    return (t, q, ctrl.lambda_d_N + 2.0 * rng.normal(), q + 1e-3 * rng.normal(size=3),
            ref.qd_dot + 0.05 * rng.normal(size=3), ref.qd_dot + 0.05 * rng.normal(size=3))


# --- projectors (§3.8) ---------------------------------------------------------------------------
def constraint_projection(jacobian: np.ndarray, normal: np.ndarray) -> SimpleNamespace:
    """The projectors the controller applies (:class:`ScalarConstraint`), as matrices: Q is the operator
    applied to the unit vectors, P = I - Q."""
    c = ScalarConstraint.of_jacobians(jacobian.ravel().tolist(), np.zeros(9).tolist(), normal.tolist())
    Q = np.column_stack([c.tangent(e) for e in np.eye(3).tolist()])
    return SimpleNamespace(a=np.array(c.a), J_phi_pinv=np.array(c.pinv), P=np.eye(3) - Q, Q=Q)


def projection_derivatives(a: np.ndarray, a_dot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(Pdot = -Qdot, J_phi^+dot) as the controller applies them, Qdot applied to the unit vectors."""
    c = ScalarConstraint(np.asarray(a, float).tolist(), np.asarray(a_dot, float).tolist())
    return -np.column_stack([c.tangent_rate(e) for e in np.eye(3).tolist()]), np.array(c.pinv_dot)


@pytest.mark.parametrize("name", ROBOTS)
def test_projector_properties_along_the_task(params, task, name):
    model = task.models[name]
    _, n = task.face(name)
    for t in np.linspace(0.0, params.run.stop_time_s, 41):
        q = task.robot_reference(name, t).q_d
        J = model.jacobian(q)
        proj = constraint_projection(J, n)
        np.testing.assert_allclose(proj.a, n @ J, atol=1e-15)
        assert np.linalg.matrix_rank(proj.Q) == 2
        np.testing.assert_allclose(proj.Q @ proj.J_phi_pinv, 0.0, atol=1e-13)
        np.testing.assert_allclose(proj.Q @ proj.a, 0.0, atol=1e-13)
        np.testing.assert_allclose(proj.Q @ proj.Q, proj.Q, atol=1e-13)
        np.testing.assert_allclose(proj.Q, proj.Q.T, atol=1e-15)
        assert proj.a @ proj.J_phi_pinv == pytest.approx(1.0)    # J_phi J_phi^+ = 1
        # qdot = Q qdot + J_phi^+ pdot for any qdot.
        v = np.array([0.3, -0.2, 0.5])
        np.testing.assert_allclose(proj.Q @ v + proj.J_phi_pinv * (proj.a @ v), v, atol=1e-14)


@pytest.mark.parametrize("name", ROBOTS)
def test_projector_derivatives_match_central_differences(params, name):
    model = params.robot(name).plant.rigid_body_model()
    n = params.circle_task().face(name)[1]
    rng = np.random.default_rng(21)
    eps = 1e-6
    for _ in range(10):
        q = np.array([rng.uniform(-0.5, 0.5), rng.uniform(1.0, 1.6), rng.uniform(-2.0, -1.4)])
        v = rng.normal(size=3)
        proj = constraint_projection(model.jacobian(q), n)
        P_dot, pinv_dot = projection_derivatives(proj.a, model.jacobian_dot(q, v).T @ n)
        plus = constraint_projection(model.jacobian(q + eps * v), n)
        minus = constraint_projection(model.jacobian(q - eps * v), n)
        np.testing.assert_allclose(P_dot, (plus.P - minus.P) / (2 * eps), atol=1e-7)
        np.testing.assert_allclose(-P_dot, (plus.Q - minus.Q) / (2 * eps), atol=1e-7)
        np.testing.assert_allclose(pinv_dot, (plus.J_phi_pinv - minus.J_phi_pinv) / (2 * eps), atol=1e-6)


# --- the control law -----------------------------------------------------------------------------
@pytest.mark.parametrize("variant", ["baseline", "proposed"])
@pytest.mark.parametrize("name", ROBOTS)
def test_zero_error_torque_is_reference_inverse_dynamics_minus_squeeze(params, variant, name):
    """With zero errors (5.1)/(5.5) give q_r_dot = qd_dot, q_r_ddot = qd_ddot (the path is tangent to the
    constraint, so J_phi qd_dot = 0 and P qd_ddot = Qdot qd_dot), s_o = 0, and (5.6)/(5.7) reduce to
    H qd_ddot + C qd_dot + D qd_dot + g - J_phi^T lambda_d (the tanh of dF = 0 vanishes)."""
    ctrl = controller(variant, name)
    arm = ClosedFormArm(params, name)
    viscous = np.array(params["robots"][name]["viscous_N_m_s_per_rad"])
    motor = params.robot(name).plant.motor
    for t in (0.0, 1.7, 4.2, 6.0, 10.6):
        inputs, ref = zero_error_inputs(ctrl, t)
        out = ctrl.outputs(*inputs)
        np.testing.assert_allclose(out.qr_dot_rad_s, ref.qd_dot, atol=1e-12)
        np.testing.assert_allclose(out.qrdd_rad_s2, ref.qd_ddot, atol=1e-10)
        np.testing.assert_allclose(out.s_o_rad_s, 0.0, atol=1e-12)
        assert out.delta_p_m == pytest.approx(0.0, abs=1e-15) and out.delta_lambda_N == 0.0
        q, v, a = ref.q_d, ref.qd_dot, ref.qd_ddot
        J_phi = ctrl.face_normal @ arm.jacobian(q)
        expected = (arm.mass_matrix(q) @ a + arm.coriolis_matrix(q, v) @ v + viscous * v + arm.gravity(q)
                    - J_phi * params["task"]["squeeze_force_N"])
        np.testing.assert_allclose(out.tau_cmd_N_m, expected, atol=TORQUE_TOL)
        np.testing.assert_allclose(out.u_V, expected / (motor.torque_per_amp_N_m_per_A * motor.amp_gain_A_per_V), atol=1e-9)
        assert not out.usat.any()


@pytest.mark.parametrize("name", ROBOTS)
def test_proposed_differs_from_baseline_by_the_tanh_force_term(name):
    base, prop = controller("baseline", name), controller("proposed", name)
    g = prop.gains
    for seed, dF in ((1, 0.3), (2, -0.8), (3, 2.5)):
        for c in (base, prop):
            c.set_state(np.array([dF]))
        inputs = perturbed_inputs(base, 5.0, seed)
        ob, op = base.outputs(*inputs), prop.outputs(*inputs)
        np.testing.assert_array_equal(op.qrdd_rad_s2, ob.qrdd_rad_s2)
        J_phi = base.face_normal @ base.model.jacobian(inputs[1])
        np.testing.assert_allclose(op.tau_cmd_N_m - ob.tau_cmd_N_m, J_phi * g.K_T_N * math.tanh(g.mu_T_per_N_s * dF),
                                   atol=TORQUE_TOL)


def test_replace_variant_swaps_the_integral_force_term():
    base, repl = controller("baseline"), controller("proposed", controller__tanh_variant="replace")
    g = base.gains
    dF = 0.6
    for c in (base, repl):
        c.set_state(np.array([dF]))
    inputs = perturbed_inputs(base, 3.0, 4)
    J_phi = base.face_normal @ base.model.jacobian(inputs[1])
    diff = repl.outputs(*inputs).tau_cmd_N_m - base.outputs(*inputs).tau_cmd_N_m
    np.testing.assert_allclose(diff, J_phi * (g.K_T_N * math.tanh(g.mu_T_per_N_s * dF) - g.k_F_per_s * dF), atol=TORQUE_TOL)


def test_reference_variant_saturates_the_force_integral_in_the_reference():
    """"reference": xi dF -> xi tanh(mu_T dF)/mu_T in (5.1)/(5.5). At lambda = lambda_d (F_dot = 0) this is the
    baseline reference evaluated at dF' = tanh(mu_T dF)/mu_T, while the torque keeps -J_phi^T(lambda_d - k_F dF)."""
    ref_ctrl, base = controller("proposed", controller__tanh_variant="reference"), controller("baseline")
    g = base.gains
    dF = 1.5
    dF_equiv = math.tanh(g.mu_T_per_N_s * dF) / g.mu_T_per_N_s
    ref_ctrl.set_state(np.array([dF]))
    base.set_state(np.array([dF_equiv]))
    t, q, _, qhat, qhat_dot, qo_dot = perturbed_inputs(base, 7.0, 5)
    inputs = (t, q, base.lambda_d_N, qhat, qhat_dot, qo_dot)
    o_ref, o_base = ref_ctrl.outputs(*inputs), base.outputs(*inputs)
    np.testing.assert_allclose(o_ref.qr_dot_rad_s, o_base.qr_dot_rad_s, atol=1e-13)
    np.testing.assert_allclose(o_ref.qrdd_rad_s2, o_base.qrdd_rad_s2, atol=1e-11)
    J_phi = base.face_normal @ base.model.jacobian(q)
    np.testing.assert_allclose(o_ref.tau_cmd_N_m - o_base.tau_cmd_N_m, J_phi * g.k_F_per_s * (dF - dF_equiv),
                               atol=TORQUE_TOL)


@pytest.mark.parametrize("variant", ["baseline", "proposed"])
def test_excess_squeeze_backs_the_tool_off(variant):
    """Spec §5.4 sign check: a positive force integral moves the reference outwards along n (J_phi q_r_dot = xi dF)
    and changes the torque so that the tool tip pushes less into the object."""
    ctrl = controller(variant)
    inputs, _ = zero_error_inputs(ctrl, 4.0)
    before = ctrl.outputs(*inputs)
    ctrl.set_state(np.array([0.5]))
    after = ctrl.outputs(*inputs)
    J = ctrl.model.jacobian(inputs[1])
    n = ctrl.face_normal
    assert n @ J @ (after.qr_dot_rad_s - before.qr_dot_rad_s) == pytest.approx(ctrl.gains.xi_m_per_N_s2 * 0.5)
    tip_force_change = np.linalg.solve(J.T, after.tau_cmd_N_m - before.tau_cmd_N_m)
    assert n @ tip_force_change > 0.0       # along the outward normal: less squeeze
    assert after.normal_force_cmd_N < before.normal_force_cmd_N


def test_model_scale_scales_the_dynamic_part_only():
    nominal, scaled = controller("proposed"), controller("proposed", controller__model_scale=1.3)
    for t in (0.5, 5.5):
        inputs, ref = zero_error_inputs(nominal, t)
        squeeze = (nominal.face_normal @ nominal.model.jacobian(ref.q_d)) * nominal.lambda_d_N
        np.testing.assert_allclose(scaled.outputs(*inputs).tau_cmd_N_m + squeeze,
                                   1.3 * (nominal.outputs(*inputs).tau_cmd_N_m + squeeze), atol=TORQUE_TOL)


def test_coriolis_argument(params):
    qr, qo = controller("baseline"), controller("baseline", controller__coriolis_arg="qo")
    arm = ClosedFormArm(params, "A465")
    inputs = perturbed_inputs(qr, 6.0, 6)
    out_r, out_o = qr.outputs(*inputs), qo.outputs(*inputs)
    q, v_r, v_o = inputs[1], out_r.qr_dot_rad_s, inputs[5]
    expected = (arm.coriolis_matrix(q, v_o) - arm.coriolis_matrix(q, v_r)) @ v_r
    np.testing.assert_allclose(out_o.tau_cmd_N_m - out_r.tau_cmd_N_m, expected, atol=TORQUE_TOL)


def test_mode_v_command_compensates_back_emf(params):
    ctrl = controller("proposed", simulation__amp_mode="V")
    inputs = perturbed_inputs(ctrl, 5.0, 7)
    out = ctrl.outputs(*inputs)
    qhat_dot = inputs[4]
    p = params.robot("A465").plant.motor
    # Plant side, steady current at the estimated speed: (K_v u - K_b r qdot) / R_a.
    current = (p.voltage_gain_V_per_V * out.u_V - p.back_emf_V_s_per_rad * p.gear_ratio * qhat_dot) / p.armature_resistance_ohm
    np.testing.assert_allclose(Motors(p, "V").joint_torque(current), out.tau_cmd_N_m, rtol=1e-12)


def test_command_saturation_flags(params):
    ctrl = controller("baseline")
    ctrl.set_state(np.array([-400.0]))        # an absurd force integral demands far too much torque
    inputs, _ = zero_error_inputs(ctrl, 2.0)
    out = ctrl.outputs(*inputs)
    p = params.robot("A465").plant.motor
    raw = out.tau_cmd_N_m / (p.torque_per_amp_N_m_per_A * p.amp_gain_A_per_V)
    np.testing.assert_array_equal(out.usat, np.abs(raw) > p.command_max_V)
    assert out.usat.any()
    np.testing.assert_allclose(out.u_V, np.clip(raw, -p.command_max_V, p.command_max_V))


def test_outputs_are_side_effect_free_and_state_round_trips():
    ctrl = controller("proposed")
    ctrl.set_state(np.array([0.42]))
    inputs = perturbed_inputs(ctrl, 3.3, 8)
    first, second = ctrl.outputs(*inputs), ctrl.outputs(*inputs)
    for field in first._fields:
        np.testing.assert_array_equal(getattr(first, field), getattr(second, field))
    np.testing.assert_array_equal(ctrl.get_state(), [0.42])
    h, lam = 0.009, 12.5
    ctrl.update(h, lam)
    assert ctrl.get_state()[0] == pytest.approx(0.42 + h * (lam - ctrl.lambda_d_N), abs=1e-15)
    other = controller("proposed")
    other.set_state(ctrl.get_state())
    np.testing.assert_array_equal(other.get_state(), ctrl.get_state())
    a, b = ctrl.outputs(*inputs), other.outputs(*inputs)
    np.testing.assert_array_equal(a.u_V, b.u_V)
    with pytest.raises(ValueError, match="shape"):
        ctrl.set_state(np.zeros(2))


def test_invalid_configuration_is_rejected(params):
    import dataclasses

    from controller.hybrid import HybridLaw
    from controller.trajectory import CircleTask
    from foundation.typed import FieldError
    with pytest.raises(KeyError, match="unknown robot"):
        HybridController(params.robot("A465").controller, CircleTask(params.task, {"A255": params.kinematic_models["A255"]}))
    with pytest.raises(FieldError, match=r"model_scale = 0.0 is out of range \(expected > 0\)"):
        dataclasses.replace(params.robot("A465").controller.law, model_scale=0.0)
    with pytest.raises(FieldError, match=r"variant = 'fast' is not one of"):
        HybridLaw(variant="fast")


# --- closed loop against a fixed compliant wall ----------------------------------------------------
def simulate_against_wall(variant: str, name: str, duration_s: float, start: str):
    """One arm (true model, mode-C motors, Coulomb friction) touching a fixed frictionless wall at its task face,
    lambda = k_n max(0, penetration); observer + controller at h, RK4 at WALL_SIM_STEP_S inside.

    start = "preload": tool tip at the reference (lambda = lambda_d); "touch": on the wall surface (lambda = 0).
    Motor currents start at gravity balance (spec §3.6). Returns (times, position errors, force errors, usat).
    """
    params = load_circle({"controller.variant": variant})
    ctrl = HybridController(params.robot(name).controller)
    plant = params.robot(name).plant.rigid_body_model()
    motors = Motors(params.robot(name).plant.motor, "C")
    k_n = params["object"]["normal_stiffness_N_per_m"]
    face_point, n = ctrl.task.face(ctrl.name)   # its own task names the robot as the block does
    h = params["cell"]["sample_time_s"]
    substeps = int(round(h / WALL_SIM_STEP_S))
    h_int = h / substeps

    x0 = ctrl.task.robot_reference(ctrl.name, 0.0).x_d
    if start == "touch":
        x0 = x0 + n * ctrl.task.penetration_desired_m
    q0 = plant.ik(x0)
    observer = VelocityObserver(dataclasses.replace(params.robot(name).observer, qhat_start_rad=tuple(q0)))

    def wall_force(q):
        return k_n * max(0.0, -float(n @ (plant.fk(q) - face_point)))

    def rhs(s, i_ref):
        q, v, i = s[:3], s[3:6], s[6:]
        tau = motors.joint_torque(i) + plant.jacobian(q).T @ (n * wall_force(q)) - plant.friction_torque(v)
        return np.concatenate([v, plant.aba(q, v, tau), motors.current_derivative(i, i_ref, v)])

    s = np.concatenate([q0, np.zeros(3), motors.equilibrium_current(plant.gravity(q0))])
    samples = int(round(duration_s / h))
    pos_err, force_err, usat = np.zeros((samples, 3)), np.zeros(samples), np.zeros((samples, 3), bool)
    for k in range(samples):
        q = s[:3]
        lam = wall_force(q)
        out = ctrl.outputs(k * h, q, lam, *observer.outputs(q))
        pos_err[k], force_err[k], usat[k] = plant.fk(q) - out.x_d_m, lam - out.lambda_d_N, out.usat
        observer.update(q, out.qrdd_rad_s2)
        ctrl.update(h, lam)
        i_ref = motors.held_input(out.u_V)
        for _ in range(substeps):
            k1 = rhs(s, i_ref)
            k2 = rhs(s + 0.5 * h_int * k1, i_ref)
            k3 = rhs(s + 0.5 * h_int * k2, i_ref)
            k4 = rhs(s + h_int * k3, i_ref)
            s = s + h_int / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return np.arange(samples) * h, pos_err, force_err, usat


@pytest.mark.parametrize("variant", ["baseline", "proposed"])
def test_closed_loop_force_converges_to_desired_from_first_touch(params, task, variant):
    duration = task.start_time_s   # the arm rests until the circle starts
    t, pos_err, force_err, usat = simulate_against_wall(variant, "A255", duration, start="touch")
    lambda_d = params["task"]["squeeze_force_N"]
    assert force_err[0] == pytest.approx(-lambda_d)            # starts without contact force
    settled = t >= duration - 0.1
    # Integral force action: at rest the force error must vanish (no steady-state offset).
    assert np.abs(force_err[settled]).max() < 0.01 * lambda_d
    assert np.linalg.norm(pos_err[settled], axis=1).max() < 1e-3
    assert not usat.any()


@pytest.mark.parametrize("name", ROBOTS)
def test_closed_loop_proposed_has_lower_force_index(params, task, name):
    duration = task.start_time_s + 2.0     # rest, then the first 2 s of the circle
    r_c = params["task"]["circle_radius_m"]
    results = {}
    for variant in ("baseline", "proposed"):
        t, pos_err, force_err, usat = simulate_against_wall(variant, name, duration, start="preload")
        assert not usat.any()
        assert np.linalg.norm(pos_err, axis=1).max() < 0.05 * r_c   # tracks the circle
        results[variant] = (l2_index(pos_err), l2_index(force_err))
    (pos_base, force_base), (pos_prop, force_prop) = results["baseline"], results["proposed"]
    # Spec §6/§9.2 ordering: a clearly lower force index at about the same position index.
    assert force_prop < 0.7 * force_base
    assert pos_prop == pytest.approx(pos_base, rel=0.05)
