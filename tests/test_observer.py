"""Discrete velocity observer (spec §5.2, §5.8 step 7, §9.1)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from conftest import load_circle
from foundation.typed import FieldError
from observer.velocity import ObserverParams, VelocityObserver, zoh_matrices

LAMBDA_Z, K_D, H = 20.0, 80.0, 0.009


def make_observer(Lambda_z: float, k_d: float, h: float, q0) -> VelocityObserver:
    return VelocityObserver(ObserverParams(Lambda_z_per_s=Lambda_z, k_d_per_s=k_d, sample_time_s=h,
                                           qhat_start_rad=tuple(np.asarray(q0, float))))


def continuous_matrices(Lambda_z: float, k_d: float) -> tuple[np.ndarray, np.ndarray]:
    """(A, B_o) of (5.3) with state (q_hat, w) and held input (z, qrdd)."""
    return np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[Lambda_z + k_d, 0.0], [k_d * Lambda_z, 1.0]])


def error_transition(observer: VelocityObserver) -> np.ndarray:
    """One-sample map of the error (z, qdot - w) of joint 1, measured by running the observer.

    The true joint rests (q = 0, qrdd = qddot = 0), so the error is minus the observer state.
    """
    columns = []
    for z0, eps0 in ((1.0, 0.0), (0.0, 1.0)):
        observer.set_state(np.array([-z0, 0, 0, -eps0, 0, 0], float))
        observer.update(np.zeros(3), np.zeros(3))
        q_hat, w = observer.get_state()[[0, 3]]
        columns.append([0.0 - q_hat, 0.0 - w])
    return np.array(columns).T


@pytest.mark.parametrize("Lambda_z, k_d, h", [(LAMBDA_Z, K_D, H), (5.0, 300.0, 0.002), (40.0, 40.0, 0.02)])
def test_zoh_matrices_equal_augmented_matrix_exponential(Lambda_z, k_d, h):
    A, B = continuous_matrices(Lambda_z, k_d)
    augmented = np.zeros((4, 4))
    augmented[:2, :2], augmented[:2, 2:] = A, B
    exact = expm(augmented * h)
    Phi, Gamma = zoh_matrices(Lambda_z, k_d, h)
    np.testing.assert_allclose(Phi, exact[:2, :2], rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(Gamma, exact[:2, 2:], rtol=1e-13, atol=1e-15)


def test_error_dynamics_eigenvalues():
    eig = np.sort(np.linalg.eigvals(error_transition(make_observer(LAMBDA_Z, K_D, H, np.zeros(3)))).real)[::-1]
    # Spec §5.8 step 7 quotes 0.8387 and 0.1965.
    np.testing.assert_allclose(eig, [0.8387, 0.1965], atol=5e-5)
    assert np.all(np.abs(eig) < 1.0)
    # Holding the innovation is not a pole-preserving discretization: the slow pole is close to exp(-Lambda_z h)
    # but the fast one is well inside exp(-k_d h) = 0.487 (spec: only the predictor-gain variant is exact).
    assert eig[0] == pytest.approx(np.exp(-LAMBDA_Z * H), rel=0.01)
    assert eig[1] < np.exp(-K_D * H)


def test_discrete_poles_tend_to_the_continuous_ones():
    # As h -> 0 the eigenvalues approach exp(-Lambda_z h), exp(-k_d h): ln(eig)/h -> -Lambda_z, -k_d, with a
    # first-order error (the held innovation is an O(h) approximation of the continuous one).
    for h, rel in ((1e-4, 0.01), (1e-5, 0.001)):
        eig = np.sort(np.linalg.eigvals(error_transition(make_observer(LAMBDA_Z, K_D, h, np.zeros(3)))).real)
        np.testing.assert_allclose(np.log(eig) / h, [-K_D, -LAMBDA_Z], rtol=rel)


def run_observer(observer: VelocityObserver, q_of_t, qdot_of_t, qddot_of_t, samples: int):
    errors = []
    for k in range(samples):
        t = k * observer.step_size_s
        q = q_of_t(t)
        q_hat, q_hat_dot, _ = observer.outputs(q)
        errors.append((q - q_hat, qdot_of_t(t) - q_hat_dot))
        observer.update(q, qddot_of_t(t))
    return np.array(errors)


def test_ramp_and_parabola_reproduced_to_round_off():
    q0, v0, a0 = np.array([0.1, 1.2, -1.5]), np.array([0.3, -0.7, 1.1]), np.array([2.0, -0.5, 0.25])
    q = lambda t: q0 + v0 * t + 0.5 * a0 * t * t
    qd = lambda t: v0 + a0 * t
    qdd = lambda _t: a0
    observer = make_observer(LAMBDA_Z, K_D, H, q0)
    observer.set_state(np.concatenate([q0, v0]))  # consistent start: exact from the first sample
    errors = run_observer(observer, q, qd, qdd, 1000)
    assert np.abs(errors).max() < 1e-11
    # From rest (w = 0) the error decays with the slowest pole 0.84^k and then stays at round-off.
    errors = run_observer(make_observer(LAMBDA_Z, K_D, H, q0), q, qd, qdd, 1000)
    assert np.abs(errors[0, 1] - v0).max() < 1e-15     # the first estimate knows nothing of the speed
    assert np.abs(errors[500:]).max() < 1e-10
    ramp = run_observer(make_observer(LAMBDA_Z, K_D, H, q0), lambda t: q0 + v0 * t, lambda _t: v0,
                        lambda _t: np.zeros(3), 1000)
    assert np.abs(ramp[500:]).max() < 1e-11


def test_sine_velocity_error_after_transient():
    ones = np.ones(3)
    observer = make_observer(LAMBDA_Z, K_D, H, np.zeros(3))
    errors = run_observer(observer, lambda t: np.sin(t) * ones, lambda t: np.cos(t) * ones,
                          lambda t: -np.sin(t) * ones, 3000)
    settled = errors[300:]   # 2.7 s: the initial error (w = 0, qdot = 1) has decayed by 0.84^300
    assert np.abs(settled[:, 1]).max() <= 1e-5
    # Holding qrdd over a sample misses about h/2 |d^3q/dt^3| of acceleration; the error dynamics
    # zddot + (Lambda_z + k_d) zdot + k_d Lambda_z z = (that) give a static position error of it / (k_d Lambda_z).
    assert np.abs(settled[:, 0]).max() <= 1.1 * (H / 2) * 1.0 / (K_D * LAMBDA_Z)


def test_outputs_definitions_and_purity():
    observer = make_observer(LAMBDA_Z, K_D, H, np.array([0.0, 1.0, -1.0]))
    observer.set_state(np.array([0.01, 1.02, -0.98, 0.3, -0.2, 0.1]))
    state = observer.get_state()
    q = np.array([0.02, 1.0, -1.0])
    first = observer.outputs(q)
    second = observer.outputs(q)
    for a, b in zip(first, second):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(observer.get_state(), state)
    q_hat, q_hat_dot, qo_dot = first
    z = q - q_hat
    np.testing.assert_allclose(q_hat_dot, state[3:] + (LAMBDA_Z + K_D) * z)
    np.testing.assert_allclose(qo_dot, q_hat_dot - LAMBDA_Z * z)


def test_state_round_trip_is_exact():
    a = make_observer(LAMBDA_Z, K_D, H, np.array([0.1, 0.2, 0.3]))
    for k in range(7):
        a.update(np.array([0.1, 0.2, 0.3]) + 0.01 * k, np.array([1.0, -2.0, 0.5]))
    b = make_observer(LAMBDA_Z, K_D, H, np.zeros(3))
    b.set_state(a.get_state())
    np.testing.assert_array_equal(b.get_state(), a.get_state())
    for obs in (a, b):
        obs.update(np.array([0.2, 0.25, 0.33]), np.array([0.1, 0.2, 0.3]))
    np.testing.assert_array_equal(b.get_state(), a.get_state())
    state = a.get_state()
    state[0] += 1.0                       # get_state returns a copy
    assert a.get_state()[0] != state[0]


def test_typed_parameters_and_bad_inputs():
    import dataclasses
    params = load_circle()
    obs = VelocityObserver(dataclasses.replace(params.robot("A255").observer, qhat_start_rad=(0.0, 1.5, -1.8)))
    assert (obs.Lambda_z_per_s, obs.k_d_per_s, obs.step_size_s) == (
        params["robots"]["A255"]["gains"]["Lambda_z_per_s"], params["robots"]["A255"]["gains"]["k_d_per_s"],
        params["cell"]["sample_time_s"])
    np.testing.assert_array_equal(obs.get_state(), [0.0, 1.5, -1.8, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="shape"):
        obs.outputs(np.zeros(2))
    with pytest.raises(ValueError, match="shape"):
        obs.set_state(np.zeros(5))
    with pytest.raises(FieldError, match=r"k_d_per_s = 0.0 is out of range \(expected > 0 1/s\)"):
        make_observer(20.0, 0.0, 0.009, np.zeros(3))
