"""Erhart–Hirche adaptive object-length estimation (spec §7, §8.4, §9.2).

Physics checks of the reduced kinematic model (a), the compliant model (b) run in-process at the
9 ms communication step, the object and end-effector blocks, and the input validation.
"""
from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import pytest
from scipy.optimize import brentq

from controller.adaptive_length import (
    AdaptiveLengthController,
    AdaptiveLengthError,
    AdaptiveLengthParameters,
    interaction_force_and_rotation_speed,
    simulate_reduced_model,
)
from coopfmu.scenarios import get_scenario
from coopfmu.scenarios.uncertain_length import reference as scenario
from foundation.params import ParameterError
from foundation.signals import column
from foundation.signals.uncertain_length import CTRL, OBJECT
from plant.planar_object import (PlanarGraspedObject, PlanarObjectParameters, initial_effector_positions_m,
                                 squeeze_equilibrium_forces_N)
from plant.velocity_effector import VelocityEffectors

TOL_M = 0.002          # spec §9.2: within +-2 mm after 60 s
RUN_60_S = 60.003      # 6667 steps of 9 ms, the first grid point at or after 60 s
# spec §7.6 prototype table, d_hat at 10 / 20 / 40 / 60 s with oracle sensing
SPEC_TABLE_M = {0.7: (0.482, 0.480, 0.480, 0.480), 0.2: (0.240, 0.300, 0.453, 0.480)}
TABLE_TIMES_S = (10.0, 20.0, 40.0, 60.0)


def _params(**overrides):
    return get_scenario("uncertain-length").load_params({k.replace("__", "."): v for k, v in overrides.items()})


def _ctrl_params(start_length_m: float, **changes) -> AdaptiveLengthParameters:
    par = _params(task__initial_length_m=start_length_m).controller
    return dataclasses.replace(par, **changes)


@functools.lru_cache(maxsize=None)
def _compliant_run(mode: str, initial_length_m: float) -> scenario.UncertainLengthResult:
    return scenario.run(overrides={"sensing.mode": mode, "task.initial_length_m": initial_length_m,
                                   "simulation.stop_time_s": RUN_60_S})


def _at(time_s: np.ndarray, values: np.ndarray, t_s: float) -> float:
    return float(values[int(np.argmin(np.abs(time_s - t_s)))])


# ---------------------------------------------------------------------------------------------
# Reduced kinematic model (a)

@pytest.mark.parametrize("initial_length_m", [0.7, 0.2])
def test_reduced_model_estimate_converges_to_true_length(initial_length_m):
    true_length_m = _params()["object"]["true_length_m"]
    sol = simulate_reduced_model(_ctrl_params(initial_length_m), true_length_m, 60.0,
                                 time_s=np.array((0.0,) + TABLE_TIMES_S))
    d_hat = sol.length_estimate_m
    assert d_hat[0] == pytest.approx(initial_length_m)
    assert abs(d_hat[-1] - true_length_m) <= TOL_M
    # spec §7.6 figures (the prototype of model (b); the rigid model must land on them too)
    np.testing.assert_allclose(d_hat[1:], SPEC_TABLE_M[initial_length_m], atol=TOL_M)


@pytest.mark.parametrize("initial_length_m", [0.7, 0.2])
def test_reduced_model_lyapunov_function_decreases_as_derived(initial_length_m):
    par = _ctrl_params(initial_length_m)
    true_length_m = _params()["object"]["true_length_m"]
    t = np.linspace(0.0, 60.0, 6001)
    sol = simulate_reduced_model(par, true_length_m, 60.0, time_s=t)
    v = sol.lyapunov
    # non-increasing up to the integration tolerance
    assert np.max(np.diff(v)) <= 1e-10 * v[0]
    assert v[-1] < 1e-3 * v[0]
    # dV/dt = -k_eps1 eps1^2 - k_eps2 eps2^2 (spec §7.4), against finite differences
    v_dot_fd = np.gradient(v, t, edge_order=2)
    eps1, eps2 = sol.angle_errors_rad
    v_dot = -par.k_eps_per_s[0] * eps1**2 - par.k_eps_per_s[1] * eps2**2
    np.testing.assert_allclose(v_dot_fd, v_dot, atol=1e-4 * np.max(np.abs(v_dot)))


def _rigid_constraint_solution(phi_o, eps1, eps2, d_hat, rate, speed, k1, k2, f_d):
    """f and psi from the general vector expressions of §7.2 and c_o^T (v2^r - v1^r) = 0."""
    def unit(a):
        return np.array([math.cos(a), math.sin(a)])

    def n(c):
        return np.array([-c[1], c[0]])

    c_o, c1, c2 = unit(phi_o), unit(phi_o + eps1), unit(phi_o + eps2)

    def relative_velocity(f):
        f1, f2 = -f * c_o, f * c_o                      # internal-force assumption, f > 0 compresses
        v1 = n(c1) * speed - n(c1) * d_hat / 2 * rate + c1 * k1 * (c1 @ f1 - f_d)
        v2 = n(c2) * speed + n(c2) * d_hat / 2 * rate + c2 * k2 * (c2 @ f2 + f_d)
        return v2 - v1

    f = brentq(lambda f: c_o @ relative_velocity(f), -1e6, 1e6, xtol=1e-14, rtol=1e-14)
    return f, n(c_o) @ relative_velocity(f)


def test_closed_form_force_and_psi_match_rigidity_constraint():
    rng = np.random.default_rng(7)
    for _ in range(200):
        phi_o = rng.uniform(-math.pi, math.pi)
        eps1, eps2 = rng.uniform(-1.2, 1.2, size=2)
        d_hat, rate, speed = rng.uniform(0.1, 1.0), rng.uniform(-0.2, 0.2), rng.uniform(-0.1, 0.1)
        k1, k2 = rng.uniform(0.0005, 0.005, size=2)
        f_d = rng.choice([0.0, -5.0, rng.uniform(-10.0, 0.0)])
        f_ref, psi_ref = _rigid_constraint_solution(phi_o, eps1, eps2, d_hat, rate, speed, k1, k2, f_d)
        f, psi = interaction_force_and_rotation_speed(eps1, eps2, d_hat, rate, speed, k1, k2, f_d)
        assert f == pytest.approx(f_ref, rel=1e-9, abs=1e-9)
        assert psi == pytest.approx(psi_ref, rel=1e-9, abs=1e-12)
        if f_d == 0.0:
            # S2's own vector formula for f (f^d = 0)
            c_o = np.array([math.cos(phi_o), math.sin(phi_o)])
            c1 = np.array([math.cos(phi_o + eps1), math.sin(phi_o + eps1)])
            c2 = np.array([math.cos(phi_o + eps2), math.sin(phi_o + eps2)])
            n1, n2 = np.array([-c1[1], c1[0]]), np.array([-c2[1], c2[0]])
            f_s2 = -(c_o @ (n2 + n1) * d_hat / 2 * rate + c_o @ (n2 - n1) * speed) / (
                c_o @ (k2 * (c2 @ c_o) * c2 + k1 * (c1 @ c_o) * c1))
            assert f == pytest.approx(f_s2, rel=1e-9, abs=1e-12)
    # aligned estimates: the squeeze is the internal force and psi is the feed-forward d_hat * rate
    f, psi = interaction_force_and_rotation_speed(0.0, 0.0, 0.5, 0.1, 0.0, 0.002, 0.002, -5.0)
    assert (f, psi) == pytest.approx((5.0, 0.05))


def test_no_excitation_leaves_estimate_unchanged():
    """Without desired rotation psi = 0: no information on the length (persistent excitation)."""
    par = _ctrl_params(0.7, excitation_amplitude_rad_per_s=0.0, initial_angle_estimates_rad=(0.05, -0.03))
    t = np.linspace(0.0, 60.0, 601)
    sol = simulate_reduced_model(par, 0.48, 60.0, time_s=t)
    assert np.all(sol.delta_hat_per_m == 1.0 / 0.7)
    # the angular errors still decay with their own gain: eps_i = eps_i(0) exp(-k_eps,i t)
    np.testing.assert_allclose(sol.angle_errors_rad[0], 0.05 * np.exp(-par.k_eps_per_s[0] * t), atol=1e-9)
    np.testing.assert_allclose(sol.angle_errors_rad[1], -0.03 * np.exp(-par.k_eps_per_s[1] * t), atol=1e-9)
    for mode in ("oracle", "force"):
        result = scenario.run(overrides={"sensing.mode": mode, "task.excitation_amplitude_rad_per_s": 0.0,
                                         "simulation.stop_time_s": 9.0})
        assert np.all(result.series[column(CTRL, "eh_dhat")] == result.series[column(CTRL, "eh_dhat")][0])


# ---------------------------------------------------------------------------------------------
# Compliant model (b), in-process at the 9 ms communication step

def test_run_uses_integer_time_grid_and_whole_steps():
    result = scenario.run(overrides={"simulation.stop_time_s": 0.9})
    assert result.time_s.size == 101
    assert np.array_equal(result.time_s, 0.009 * np.arange(101))
    with pytest.raises(ValueError, match="stop_time_s"):
        scenario.run(overrides={"simulation.stop_time_s": 0.9005})


@pytest.mark.parametrize("initial_length_m", [0.7, 0.2])
def test_compliant_oracle_converges_and_agrees_with_reduced_model(initial_length_m):
    result = _compliant_run("oracle", initial_length_m)
    summary = result.summary
    true_length_m = summary["true_length_m"]
    assert summary["scenario"] == "uncertain-length" and summary["sensing"] == "oracle"
    assert summary["initial_length_m"] == initial_length_m
    assert abs(summary["length_estimate_at_s"]["60"] - true_length_m) <= TOL_M
    reduced = simulate_reduced_model(_ctrl_params(initial_length_m), true_length_m, 60.0,
                                     time_s=np.array(TABLE_TIMES_S))
    compliant = [summary["length_estimate_at_s"][f"{t:g}"] for t in TABLE_TIMES_S]
    # grasp compliance and 9 ms sampling are small perturbations of the rigid kinematics
    np.testing.assert_allclose(compliant, reduced.length_estimate_m, atol=1e-3)
    np.testing.assert_allclose(compliant, SPEC_TABLE_M[initial_length_m], atol=TOL_M)
    # the internal force stays small without a squeeze (velocities are nearly compatible)
    assert summary["max_internal_force_n"] < 0.5
    assert summary["max_angle_error_deg"] < 5.0


@pytest.mark.parametrize("initial_length_m", [0.7, 0.2])
def test_compliant_force_sensing_converges_to_compressed_grasp_length(initial_length_m):
    """With force sensing the estimate converges to the compressed grasp length, not to d.

    The estimate identifies the distance between the end effectors, because that is the line
    whose rotation follows from psi and whose direction the force measures. A squeeze F_sq
    compresses each grasp spring by F_sq / k_g, so in equilibrium the end effectors are
    d - 2 F_sq / k_g apart (0.48 - 2 * 5 / 5000 = 0.478 m); the rigid object itself stays d long.
    """
    p = _params(sensing__mode="force")
    squeeze_N = p["sensing"]["force"]["squeeze_force_N"]
    k_g = p["object"]["grasp_stiffness_N_per_m"]
    true_length_m = p["object"]["true_length_m"]
    compressed_length_m = true_length_m - 2.0 * squeeze_N / k_g

    result = _compliant_run("force", initial_length_m)
    d_hat_60 = result.summary["length_estimate_at_s"]["60"]
    assert abs(d_hat_60 - compressed_length_m) <= TOL_M
    late = result.time_s >= 40.0
    # the end effectors really sit at the compressed distance, holding the squeeze
    np.testing.assert_allclose(result.series[column(OBJECT, "eh_dist")][late], compressed_length_m, atol=5e-5)
    assert np.mean(result.series[column(OBJECT, "eh_fint")][late]) == pytest.approx(squeeze_N, rel=1e-3)
    if initial_length_m == 0.7:  # converged by 60 s: clearly the compressed length, not d
        assert abs(d_hat_60 - compressed_length_m) < 0.25 * (true_length_m - compressed_length_m)


# ---------------------------------------------------------------------------------------------
# Object and end-effector blocks

def _object(phi_rad: float = 0.3, damping: float = 100.0) -> PlanarGraspedObject:
    par = _params().object
    par = dataclasses.replace(par, grasp_damping_N_s_per_m=damping)
    return PlanarGraspedObject(par, centre_m=(0.1, -0.2), angle_rad=phi_rad)


def test_object_at_rest_on_still_effectors_feels_no_force():
    obj = _object()
    p1, p2 = obj.grasp_points_m()
    obj.set_effectors(p1, (0.0, 0.0), p2, (0.0, 0.0))
    out = obj.outputs()
    assert out.force1_N == (0.0, 0.0) and out.force2_N == (0.0, 0.0)
    assert out.grasp_distance_m == pytest.approx(obj.parameters.length_m)
    state0 = obj.get_state()
    for k in range(20):
        obj.step(k * 0.009, 0.009)
    np.testing.assert_allclose(obj.get_state(), state0, atol=1e-15)


@pytest.mark.parametrize("stretch_m", [0.002, -0.001])
def test_object_stretch_gives_equal_opposite_axial_forces(stretch_m):
    phi = 0.7
    obj = _object(phi)
    k_g = obj.parameters.grasp_stiffness_N_per_m
    axis = np.array([math.cos(phi), math.sin(phi)])
    p1, p2 = (np.array(p) for p in obj.grasp_points_m())
    obj.set_effectors(p1 - stretch_m * axis, (0.0, 0.0), p2 + stretch_m * axis, (0.0, 0.0))
    out = obj.outputs()
    f1, f2 = np.array(out.force1_N), np.array(out.force2_N)
    np.testing.assert_allclose(f1 + f2, 0.0, atol=1e-12)                       # no net force
    assert abs(f1[0] * axis[1] - f1[1] * axis[0]) < 1e-12                       # along the grasp axis
    np.testing.assert_allclose(f1, k_g * stretch_m * axis, rtol=1e-9)           # pulled inwards when stretched
    assert out.internal_force_N == pytest.approx(-k_g * stretch_m)              # tension < 0, compression > 0
    # released from this state, the object does not translate or turn (symmetric load)
    obj.step(0.0, 0.009)
    x, y, angle, vx, vy, omega = obj.get_state()
    assert (x, y, angle) == pytest.approx((0.1, -0.2, phi), abs=1e-12)
    assert abs(vx) + abs(vy) + abs(omega) < 1e-10


def test_object_momentum_and_energy_balance():
    """EEs held still off the grasp points: d(m v)/dt = -(f1 + f2); undamped energy is conserved."""
    obj = _object(0.2, damping=0.0)
    par = obj.parameters
    p1, p2 = (np.array(p) for p in obj.grasp_points_m())
    x1, x2 = p1 + [0.003, -0.002], p2 + [0.001, 0.004]
    obj.set_effectors(x1, (0.0, 0.0), x2, (0.0, 0.0))

    def energy():
        x, y, phi, vx, vy, w = obj.get_state()
        q1, q2 = (np.array(q) for q in obj.grasp_points_m())
        spring = 0.5 * par.grasp_stiffness_N_per_m * (np.sum((q1 - x1) ** 2) + np.sum((q2 - x2) ** 2))
        return 0.5 * par.mass_kg * (vx * vx + vy * vy) + 0.5 * par.inertia_kg_m2 * w * w + spring

    dt = 1e-4
    e0 = energy()
    out0 = obj.outputs()
    obj.step(0.0, dt)
    out1 = obj.outputs()
    impulse = -0.5 * dt * (np.add(out0.force1_N, out0.force2_N) + np.add(out1.force1_N, out1.force2_N))
    np.testing.assert_allclose(par.mass_kg * obj.get_state()[3:5], impulse, rtol=1e-4)
    for k in range(1, 200):
        obj.step(k * 0.009, 0.009)
    # RK4 at 0.5 ms dissipates about (omega h)^6 / 144 per sub-step at the 122 rad/s rotational mode
    assert energy() == pytest.approx(e0, rel=1e-5)


def test_object_state_restore_continues_bit_identically():
    obj = _object()
    p1, p2 = obj.grasp_points_m()
    inputs = [((p1[0] + 1e-3 * k, p1[1]), (0.01, -0.02), (p2[0], p2[1] - 1e-3 * k), (-0.01, 0.03)) for k in range(30)]

    def advance(steps):
        outs = []
        for k in steps:
            obj.set_effectors(*inputs[k])
            outs.append(obj.outputs())
            obj.step(k * 0.009, 0.009)
        return np.array([[*o.force1_N, *o.force2_N, o.angle_rad] for o in outs]), obj.get_state()

    advance(range(10))
    saved = obj.get_state()
    first, end1 = advance(range(10, 30))
    obj.set_state(saved)
    second, end2 = advance(range(10, 30))
    assert np.array_equal(first, second) and np.array_equal(end1, end2)


def test_controller_and_effector_state_restore_continue_bit_identically():
    ctrl = AdaptiveLengthController(_ctrl_params(0.7, sensing_mode="force", squeeze_force_N=5.0))
    eff = VelocityEffectors([(-0.24, 0.0), (0.24, 0.0)], velocity_lag_s=0.05)
    forces = [((-5.0, 0.01 * k), (5.0, -0.02 * k)) for k in range(30)]

    def advance(steps):
        rows = []
        for k in steps:
            ctrl.set_inputs(*forces[k])
            out = ctrl.outputs(k * 0.009)
            eff.set_reference_velocities([out.reference_velocity1_m_s, out.reference_velocity2_m_s])
            rows.append([*out.reference_velocity1_m_s, out.psi_m_s, *eff.get_state()])
            ctrl.step(k * 0.009, 0.009)
            eff.step(0.009)
        return np.array(rows)

    advance(range(10))
    saved = ctrl.get_state(), eff.get_state()
    first = advance(range(10, 30))
    ctrl.set_state(saved[0])
    eff.set_state(saved[1])
    assert np.array_equal(first, advance(range(10, 30)))


def test_velocity_effectors_follow_reference_exactly():
    v_ref = (0.02, -0.01)
    held = VelocityEffectors([(0.0, 0.0)])
    held.set_reference_velocity(0, v_ref)
    assert held.velocity_m_s(0) == v_ref             # feedthrough: the velocity held over the coming step
    held.step(0.009)
    assert held.position_m(0) == pytest.approx((0.009 * v_ref[0], 0.009 * v_ref[1]), rel=1e-15)

    tau = 0.05
    one, two = VelocityEffectors([(0.0, 0.0)], tau), VelocityEffectors([(0.0, 0.0)], tau)
    one.set_reference_velocity(0, v_ref)
    two.set_reference_velocity(0, v_ref)
    one.step(0.2)
    for _ in range(4):
        two.step(0.05)
    np.testing.assert_allclose(one.get_state(), two.get_state(), rtol=1e-12, atol=1e-17)
    # from rest: x = v^r (t - tau (1 - exp(-t/tau))), v = v^r (1 - exp(-t/tau))
    t = 0.2
    np.testing.assert_allclose(one.positions_m[0], np.array(v_ref) * (t - tau * (1 - math.exp(-t / tau))), rtol=1e-12)
    np.testing.assert_allclose(one.velocities_m_s[0], np.array(v_ref) * (1 - math.exp(-t / tau)), rtol=1e-12)


def test_controller_at_squeeze_equilibrium_commands_only_feedforward():
    """Aligned estimates and the measured force equal to the squeeze: no force-feedback motion."""
    ctrl = AdaptiveLengthController(_ctrl_params(0.5, sensing_mode="force", squeeze_force_N=5.0))
    ctrl.set_inputs((-5.0, 0.0), (5.0, 0.0))        # compressed along +x, phi_o = 0
    out = ctrl.outputs(5.0)                           # rate = A sin(pi/2) = A
    rate = _ctrl_params(0.5).excitation_amplitude_rad_per_s
    assert out.angle_errors_rad == (0.0, 0.0)
    assert out.reference_velocity1_m_s == pytest.approx((0.0, -0.25 * rate), abs=1e-15)
    assert out.reference_velocity2_m_s == pytest.approx((0.0, 0.25 * rate), abs=1e-15)
    assert out.interaction_force_N == pytest.approx(5.0)


# ---------------------------------------------------------------------------------------------
# Bad input

@pytest.mark.parametrize("length_m", [0.0, -0.3])
def test_nonpositive_initial_length_is_rejected(length_m):
    with pytest.raises(ValueError, match="initial_length_m"):
        _ctrl_params(0.7, initial_length_m=length_m)
    with pytest.raises(ValueError, match="initial_length_m"):
        scenario.run(overrides={"task.initial_length_m": length_m})


def test_force_sensing_without_squeeze_is_rejected():
    with pytest.raises(ValueError, match="squeeze_force_N"):
        _ctrl_params(0.7, sensing_mode="force", squeeze_force_N=0.0)
    with pytest.raises(ValueError, match="squeeze_force_N"):
        scenario.run(overrides={"sensing.mode": "force", "sensing.force.squeeze_force_N": 0.0})


def test_runtime_failures_raise_naming_the_time():
    ctrl = AdaptiveLengthController(_ctrl_params(0.7, sensing_mode="force", squeeze_force_N=5.0))
    ctrl.set_inputs((0.0, 0.0), (5.0, 0.0))
    with pytest.raises(AdaptiveLengthError, match=r"end effector 1 .* t = 1\.234000 s"):
        ctrl.outputs(1.234)
    # an object sub-step far too long for its stiffness
    par = PlanarObjectParameters(0.48, 2.0, 0.0384, 5e7, 0.0, internal_step_s=0.009)
    obj = PlanarGraspedObject(par)
    obj.set_effectors((-0.25, 0.01), (0.0, 0.0), (0.25, 0.0), (0.0, 0.0))
    with pytest.raises(FloatingPointError, match=r"t = \d+\.\d+ s"):
        for k in range(200):
            obj.step(k * 0.009, 0.009)


def _projection_bounds_m(params) -> tuple[float, float]:
    """(d_min, d_max) of the projection as the scenario's file sets them (controller.projection)."""
    return params.controller.projection_min_length_m, params.controller.projection_max_length_m


def test_projection_keeps_a_diverging_estimate_in_its_physical_interval():
    """An adaptation gain far too large for the 9 ms sample drives delta_hat across zero within a second without
    the projection (the sampled law overshoots); with it the estimate stays in [d_min, d_max], sits on a bound
    while the law pushes outwards, and every value stays finite."""
    params = _params(controller__gains__gamma_per_rad_m2=1e6, simulation__stop_time_s=9.0)
    lo, hi = _projection_bounds_m(params)
    d_hat = scenario.run(params).series[column(CTRL, "eh_dhat")]
    assert np.all(np.isfinite(d_hat))
    assert d_hat.min() >= lo and d_hat.max() <= hi
    assert np.isclose(d_hat, lo, rtol=1e-12).any() or np.isclose(d_hat, hi, rtol=1e-12).any()


def test_projection_acts_only_on_the_bound_and_holds_it():
    """One sample of the law from delta_hat on the lower bound 1/d_max with eps and psi pushing it further down:
    the update is projected (delta_hat stays 1/d_max, ``projected``); pushing it up, the plain Euler update of
    §7.4 follows (not projected); the angle estimates are updated either way."""
    par = _ctrl_params(0.7)
    lo, hi = par.projection_min_length_m, par.projection_max_length_m
    h = 0.009
    for sign in (1.0, -1.0):  # eps_1 + eps_2 > 0 with psi > 0: delta_hat decreases
        ctrl = AdaptiveLengthController(par)
        ctrl.set_state([0.0, 0.0, 1.0 / hi])
        ctrl.set_inputs((0.0, 0.0), (0.0, 0.0), -sign * 0.01)  # oracle: eps_i = phi_hat_i - phi_o = sign * 0.01
        out = ctrl.outputs(5.0)
        eps1, eps2 = out.angle_errors_rad
        ctrl.step(5.0, h)
        unprojected = 1.0 / hi - h * par.gamma_per_rad_m2 * (eps1 + eps2) * out.psi_m_s
        assert out.psi_m_s > 0.0 and (unprojected < 1.0 / hi) == (sign > 0)
        assert ctrl.projected == (sign > 0)
        assert ctrl.get_state()[2] == (1.0 / hi if sign > 0 else unprojected)
        assert ctrl.get_state()[0] == h * ((1.0 / hi) * out.psi_m_s - par.k_eps_per_s[0] * eps1)


def test_projection_interval_must_hold_the_initial_estimate():
    with pytest.raises(ValueError, match=r"initial_length_m = 0\.7 lies outside the projection interval"):
        _ctrl_params(0.7, projection_max_length_m=0.5)
    with pytest.raises(ValueError, match=r"projection_min_length_m = 0\.8 must be < projection_max_length_m"):
        _ctrl_params(0.7, projection_min_length_m=0.8, projection_max_length_m=0.2)
    # as the scenario's file names them
    with pytest.raises(ParameterError, match=r"task\.initial_length_m = 0\.7 lies outside the projection interval "
                                             r"controller\.projection\.min_length_m = 0\.1 "
                                             r"controller\.projection\.max_length_m = 0\.5"):
        _params(controller__projection__max_length_m=0.5)


def test_seed_runs_never_reach_the_projection_bounds():
    """The seed-002 runs (both initial guesses, both sensing modes) stay strictly inside the interval: the
    projection leaves their results unchanged."""
    for mode in ("oracle", "force"):
        for d0 in (0.7, 0.2):
            lo, hi = _projection_bounds_m(_params())
            d_hat = _compliant_run(mode, d0).series[column(CTRL, "eh_dhat")]
            assert lo < d_hat.min() and d_hat.max() < hi, (mode, d0, d_hat.min(), d_hat.max())


def test_initial_effector_positions_hold_the_squeeze_equilibrium():
    """The EH blocks start in the static squeeze equilibrium: the object's grasp springs, with the effectors at
    initial_effector_positions_m and everything at rest, exert exactly the forces EH_Ctrl takes as its
    inputs' start values (squeeze_equilibrium_forces_N), at an oblique object angle."""
    squeeze_N, phi = 5.0, 0.3
    params = _params(object__angle_initial_rad=phi)
    p1, p2 = initial_effector_positions_m(params.object, squeeze_N)
    obj = PlanarGraspedObject(params.object, centre_m=params["object"]["centre_initial_m"], angle_rad=phi)
    obj.set_effectors(p1, (0.0, 0.0), p2, (0.0, 0.0))
    out = obj.outputs()
    (f1, f2) = squeeze_equilibrium_forces_N(squeeze_N, phi)
    # each force is k_g times a difference of coordinates of size |p|: a few roundings of k_g |p| eps
    k_g = params["object"]["grasp_stiffness_N_per_m"]
    tol = 8 * np.finfo(float).eps * k_g * max(abs(v) for v in (*p1, *p2, 1.0))
    np.testing.assert_allclose(out.force1_N, f1, rtol=0, atol=tol)
    np.testing.assert_allclose(out.force2_N, f2, rtol=0, atol=tol)
    assert out.internal_force_N == pytest.approx(squeeze_N, abs=tol)  # compressed by F_sq, no net force
