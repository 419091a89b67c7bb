"""DC motor, amplifier and gear (spec §2): static maps, saturation, current loop, back-EMF damping, inversion."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from conftest import load_circle
from plant.motor import MotorParams, Motors

ROBOTS = ["A465", "A255"]


@pytest.fixture(scope="module")
def params():
    return load_circle()


@pytest.fixture(params=ROBOTS)
def motor_params(request, params) -> MotorParams:
    return params.robot(request.param).plant.motor


def steady_current(motors: Motors, u_V: np.ndarray, qdot: np.ndarray, settle_s: float) -> np.ndarray:
    """Integrate di/dt with the command held until the current has settled."""
    held = motors.held_input(u_V)
    sol = solve_ivp(lambda _t, i: motors.current_derivative(i, held, qdot), (0.0, settle_s), np.zeros(3),
                    method="LSODA", rtol=1e-12, atol=1e-12)
    assert sol.success
    return sol.y[:, -1]


def electrical_settle_time_s(p: MotorParams, mode: str) -> float:
    time_constant = p.current_loop_time_constant_s if mode == "C" else p.armature_inductance_H / p.armature_resistance_ohm
    return 40.0 * time_constant   # e^-40: settled to round-off


def test_mode_c_steady_state_torque_below_saturation(motor_params):
    p = motor_params
    motors = Motors(p, "C")
    u_lin = min(p.command_max_V, p.current_max_A / p.amp_gain_A_per_V)   # largest command that is still linear
    u = np.array([0.9, -0.5, 0.1]) * u_lin
    i = steady_current(motors, u, np.zeros(3), electrical_settle_time_s(p, "C"))
    expected = p.gear_efficiency * p.gear_ratio * p.torque_constant_N_m_per_A * p.amp_gain_A_per_V * u
    np.testing.assert_allclose(motors.joint_torque(i), expected, rtol=1e-9)
    # In mode C the current loop absorbs the back-EMF: the steady torque does not depend on the speed.
    i_moving = steady_current(motors, u, np.array([2.0, -1.0, 3.0]), electrical_settle_time_s(p, "C"))
    np.testing.assert_allclose(i_moving, i, rtol=1e-12)


def test_mode_c_saturation(motor_params):
    p = motor_params
    motors = Motors(p, "C")
    u = np.linspace(-30.0, 30.0, 241)
    tau = np.array([motors.joint_torque(motors.current_reference(np.full(3, x)))[0] for x in u])
    tau_max = p.torque_per_amp_N_m_per_A * min(p.current_max_A, p.amp_gain_A_per_V * p.command_max_V)
    assert np.all(np.abs(tau) <= tau_max * (1 + 1e-12))
    np.testing.assert_allclose(tau[[0, -1]], [-tau_max, tau_max])
    assert np.all(np.diff(tau) >= 0.0)                      # monotone
    np.testing.assert_allclose(tau, -tau[::-1], atol=1e-12)  # odd
    np.testing.assert_allclose(motors.clip_command(np.array([-12.0, 3.0, 12.0])),
                               [-p.command_max_V, 3.0, p.command_max_V])


def test_mode_c_exact_current_step_matches_integration(motor_params):
    p = motor_params
    motors = Motors(p, "C")
    rng = np.random.default_rng(11)
    for dt in (0.25e-3, 1e-3, 9e-3):
        i0, i_ref = rng.normal(size=3), rng.normal(size=3)
        sol = solve_ivp(lambda _t, i: motors.current_derivative(i, i_ref, np.zeros(3)), (0.0, dt), i0,
                        method="DOP853", rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(motors.current_after(i0, i_ref, dt), sol.y[:, -1], rtol=1e-9, atol=1e-12)


def test_mode_v_back_emf_damping(motor_params):
    p = motor_params
    motors = Motors(p, "V")
    u = np.array([1.0, -0.5, 0.2])
    settle = electrical_settle_time_s(p, "V")
    slow, fast = np.zeros(3), np.array([0.1, -0.2, 0.3])
    tau_slow = motors.joint_torque(steady_current(motors, u, slow, settle))
    tau_fast = motors.joint_torque(steady_current(motors, u, fast, settle))
    damping = -(tau_fast - tau_slow) / (fast - slow)
    expected = p.gear_efficiency * p.gear_ratio ** 2 * p.torque_constant_N_m_per_A * p.back_emf_V_s_per_rad / p.armature_resistance_ohm
    np.testing.assert_allclose(damping, np.full(3, expected), rtol=1e-8)
    np.testing.assert_allclose(tau_slow, p.torque_per_amp_N_m_per_A * p.voltage_gain_V_per_V * u / p.armature_resistance_ohm,
                               rtol=1e-9)


def test_mode_v_damping_of_a465_is_about_50(params):
    # Spec §2.1: "about 50 N m s/rad for the A465 values", far above the controller's K_R.
    p = params.robot("A465").plant.motor
    damping = p.gear_efficiency * p.gear_ratio ** 2 * p.torque_constant_N_m_per_A * p.back_emf_V_s_per_rad / p.armature_resistance_ohm
    assert damping == pytest.approx(50.0, rel=0.01)


@pytest.mark.parametrize("mode", ["C", "V"])
def test_controller_side_inversion_round_trip(motor_params, mode):
    p = motor_params
    motors = Motors(p, mode)
    tau = np.array([3.0, -1.5, 0.7])
    qdot_hat = np.array([0.3, -0.2, 0.1])
    u = motors.command_for_torque(tau, qdot_hat)
    assert np.all(np.abs(u) < p.command_max_V)
    # The plant runs at the speed the controller estimated: the steady torque is the commanded one.
    i = steady_current(motors, u, qdot_hat, electrical_settle_time_s(p, mode))
    np.testing.assert_allclose(motors.joint_torque(i), tau, rtol=1e-9)


def test_equilibrium_current_gives_the_torque(motor_params):
    motors = Motors(motor_params, "C")
    tau = np.array([0.0, 12.3, -4.5])
    np.testing.assert_allclose(motors.joint_torque(motors.equilibrium_current(tau)), tau)


def test_unknown_mode_is_rejected(motor_params):
    with pytest.raises(ValueError, match="amplifier mode"):
        Motors(motor_params, "X")
