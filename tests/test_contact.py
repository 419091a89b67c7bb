"""Object and contact model (spec §3, §9.1): normal law, Coulomb-limited stick, grasp equilibrium,
wrench balance, the position-driven stick form, contact loss, state save/restore and input extrapolation.

Tolerances come from the model: round-off of the positions the forces are computed from (k ulp(x)),
analytic solutions of the stick ODE under a constant slip velocity, and the order of RK4.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import load_circle
from plant.contact import STATE_SIZE, ContactModel, ContactParams, ObjectContact
from plant.integrate import rk4_step
from plant.sensors import ForceSensor

E_X = np.array([1.0, 0.0, 0.0])
SIGMA = (-1.0, 1.0)


@pytest.fixture(scope="module")
def cp(params) -> ContactParams:
    return params.contact.object


@pytest.fixture(scope="module")
def model(cp) -> ContactModel:
    return ContactModel(cp)


def force_round_off(cp: ContactParams, x_scale_m: float = 1.0) -> float:
    """Force error [N] caused by a few ulp of round-off in positions of size ``x_scale_m`` (the penetration
    is a difference of positions, multiplied by the stiffness)."""
    return 8.0 * max(cp.normal_stiffness_N_per_m, cp.tangential_stiffness_N_per_m) * np.spacing(x_scale_m)


def spec_contact(cp: ContactParams, state, tips_x, tips_v):
    """Independent vector-form implementation of eqs. (3.1)-(3.4) (position-driven stick form, release on
    contact loss), written from the spec rather than from plant.contact, with the model's two bounds:
    anchor rate at most max_bristle_rate_per_s, tangential force at most mu lambda."""
    x_o, v_o = np.asarray(state[0:3]), np.asarray(state[3:6])
    anchors = np.asarray(state[6:12]).reshape(2, 3)
    g = np.array([0.0, 0.0, -cp.gravity_m_per_s2])
    F = np.zeros((2, 3))
    lam, delta, stick = np.zeros(2), np.zeros(2), np.zeros(2)
    adot = np.zeros((2, 3))
    for i, sigma in enumerate(SIGMA):
        n = sigma * E_X
        P = np.eye(3) - np.outer(n, n)
        c = x_o + sigma * 0.5 * cp.grasp_length_m * E_X
        d = n @ (c - tips_x[i])
        dd = n @ (v_o - tips_v[i])
        li = max(0.0, cp.normal_stiffness_N_per_m * d + cp.normal_damping_N_s_per_m * dd) if d > 0 else 0.0
        v_t = P @ (tips_v[i] - v_o)
        zeta = P @ (tips_x[i] - x_o) - anchors[i]
        if li > 0:
            rate = min(cp.tangential_stiffness_N_per_m * np.linalg.norm(v_t) / (
                cp.friction_coefficient * li + cp.friction_epsilon_N), cp.max_bristle_rate_per_s)
            adot[i] = rate * zeta
            zeta_dot = v_t - adot[i]
            F_t = -cp.tangential_stiffness_N_per_m * zeta - cp.tangential_damping_N_s_per_m * (P @ zeta_dot)
            if np.linalg.norm(F_t) > cp.friction_coefficient * li:
                F_t *= cp.friction_coefficient * li / np.linalg.norm(F_t)
        else:
            adot[i] = zeta / cp.release_time_s
            F_t = np.zeros(3)
        F[i] = li * n + F_t
        lam[i], delta[i], stick[i] = li, d, cp.tangential_stiffness_N_per_m * np.linalg.norm(zeta)
    acc = g - (F[0] + F[1]) / cp.mass_kg
    dstate = np.concatenate([v_o, acc, adot.ravel()])
    return dstate, F, lam, delta, stick


def held_object_state(cp: ContactParams) -> np.ndarray:
    """Object at x_o0 at rest, anchors at zero (no tangential preload)."""
    state = np.zeros(STATE_SIZE)
    state[0:3] = cp.centre_initial_m
    return state


def tips_at_penetration(model: ContactModel, x_o: np.ndarray, delta_m: float) -> np.ndarray:
    """Tool-tip positions pressing each face in by ``delta_m`` along -n_i."""
    return model.contact_points(x_o) - delta_m * model.p.normals


# --- normal force (3.2) ----------------------------------------------------------------------------
@pytest.mark.parametrize("delta_m", [1e-5, 2.5e-4, 5e-4, 2e-3])
def test_static_preload_gives_k_n_delta(cp, model, delta_m):
    state = held_object_state(cp)
    tips = tips_at_penetration(model, state[0:3], delta_m)
    _, F, lam, delta, stick = model.evaluate(state, tips, np.zeros((2, 3)))
    tol = force_round_off(cp)
    np.testing.assert_allclose(delta, delta_m, rtol=0, atol=tol / cp.normal_stiffness_N_per_m)
    np.testing.assert_allclose(lam, cp.normal_stiffness_N_per_m * delta_m, rtol=0, atol=tol)
    # the force on tool tip i is lambda_i n_i (pushes it out of the face); no tangential force at zeta = 0
    np.testing.assert_allclose(F, lam[:, None] * cp.normals, rtol=0, atol=tol)
    np.testing.assert_array_equal(stick, 0.0)


def test_damper_never_pulls(cp, model):
    """Separating fast: k_n delta + b_n deltadot < 0 clips to zero force, not a pull (and no friction)."""
    state = held_object_state(cp)
    delta_m = 1e-4
    tips = tips_at_penetration(model, state[0:3], delta_m)
    # tool tips leave their faces along +n_i at a speed whose damper force exceeds the spring force
    speed = 3.0 * cp.normal_stiffness_N_per_m * delta_m / cp.normal_damping_N_s_per_m
    tips_v = speed * cp.normals
    state[6:9] = [0.0, 1e-4, -1e-4]    # a loaded tangential spring that must not act without normal force
    _, F, lam, delta, _ = model.evaluate(state, tips, tips_v)
    assert np.all(delta > 0)
    assert cp.normal_stiffness_N_per_m * delta_m + cp.normal_damping_N_s_per_m * (-speed) < 0
    np.testing.assert_array_equal(lam, 0.0)
    np.testing.assert_array_equal(F, 0.0)
    # and approaching, the damper adds to the spring
    _, _, lam_in, _, _ = model.evaluate(state, tips, -0.01 * cp.normals)
    expected = cp.normal_stiffness_N_per_m * delta_m + cp.normal_damping_N_s_per_m * 0.01
    np.testing.assert_allclose(lam_in, expected, rtol=0, atol=force_round_off(cp))


@pytest.mark.parametrize("delta_m", [0.0, -1e-6, -1e-3])
def test_contact_lost_gives_no_force_and_releases_the_tangential_spring(cp, model, delta_m):
    state = held_object_state(cp)
    zeta0 = np.array([[0.0, 2e-4, -1e-4], [0.0, -3e-4, 5e-5]])
    state[6:12] = -zeta0.ravel()          # zeta = P_t (x_i - x_o) - a_i = zeta0 with the tips at y = z = 0
    tips = tips_at_penetration(model, state[0:3], delta_m)
    tips[:, 0] += np.array([-1.0, 1.0]) * 1e-12 if delta_m == 0.0 else 0.0   # delta <= 0 (not round-off > 0)
    dstate, F, lam, _, stick = model.evaluate(state, tips, np.zeros((2, 3)))
    np.testing.assert_array_equal(lam, 0.0)
    np.testing.assert_array_equal(F, 0.0)
    np.testing.assert_array_equal(model.slip_flags(lam, stick), 1.0)   # no grip is flagged
    # the free object just falls
    np.testing.assert_allclose(dstate[3:6], [0.0, 0.0, -cp.gravity_m_per_s2], rtol=0, atol=1e-15)
    # the anchor follows the tool tip with the release time constant: zeta(t) = zeta0 exp(-t / T_r)
    T_r = cp.release_time_s
    h, n = T_r / 50.0, 500
    x = state.copy()

    def f(_t, s):
        d = model.evaluate(s, tips, np.zeros((2, 3)))[0]
        d[0:6] = 0.0                     # object held, only the anchors evolve
        return d

    for k in range(n):
        x = rk4_step(f, k * h, x, h)
    zeta = -x[6:12].reshape(2, 3)
    # RK4 applied to the linear decay multiplies by R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24 per step, z = -h/T_r
    z = -h / T_r
    rk4_decay = (1 + z + z * z / 2 + z ** 3 / 6 + z ** 4 / 24) ** n
    np.testing.assert_allclose(zeta, zeta0 * rk4_decay, rtol=1e-12, atol=1e-24)
    # which is exp(-t / T_r) to the method's truncation error n |z|^5 / 120
    np.testing.assert_allclose(rk4_decay, math.exp(-n * h / T_r), rtol=1.1 * n * abs(z) ** 5 / 120)
    assert np.max(np.abs(zeta)) < 1e-4 * np.max(np.abs(zeta0))
    # pressing again after the release, the spring starts from (almost) zero: no stored tangential force
    tips_in = tips_at_penetration(model, x[0:3], 5e-4)
    _, F_in, _, _, _ = model.evaluate(x, tips_in, np.zeros((2, 3)))
    assert np.max(np.abs(F_in[:, 1:])) < 1e-4 * cp.tangential_stiffness_N_per_m * np.max(np.abs(zeta0))


# --- tangential force: Coulomb limit (3.3) ----------------------------------------------------------
def test_slip_starts_at_mu_lambda(cp, model):
    """Tool tip 1 driven along y at a constant speed against a held object.

    With zeta(0) = 0 and a constant slip velocity v the stick ODE zetadot = v - k_t v zeta / (mu lambda + eps)
    has the exact solution zeta = zeta_ss (1 - exp(-t / tau)), zeta_ss = (mu lambda + eps) / k_t,
    tau = zeta_ss / v: the stick force k_t zeta rises with slope k_t v (a spring) and saturates at
    mu lambda + eps_F; the slip flag turns on when it crosses slip_ratio mu lambda.
    """
    kt, mu, eps = cp.tangential_stiffness_N_per_m, cp.friction_coefficient, cp.friction_epsilon_N
    state = held_object_state(cp)
    lam_target = cp.squeeze_force_N
    tips0 = tips_at_penetration(model, state[0:3], lam_target / cp.normal_stiffness_N_per_m)
    v = 0.01
    tips_v = np.zeros((2, 3))
    tips_v[0, 1] = v
    limit = mu * lam_target + eps
    tau = limit / kt / v
    t_on = -tau * math.log(1.0 - cp.slip_ratio * mu * lam_target / limit)

    def tips_at(t):
        tips = tips0.copy()
        tips[0, 1] += v * t
        return tips

    def f(t, s):
        d = model.evaluate(s, tips_at(t), tips_v)[0]
        d[0:6] = 0.0                      # the object is held
        return d

    h, n = tau / 200.0, 1600              # 8 tau
    x, t = state, 0.0
    first_on = None
    for k in range(n + 1):
        t = k * h
        _, F, lam, _, stick = model.evaluate(x, tips_at(t), tips_v)
        assert lam[0] == pytest.approx(lam_target, abs=force_round_off(cp))
        exact = limit * (1.0 - math.exp(-t / tau))
        assert stick[0] == pytest.approx(exact, rel=1e-9, abs=1e-12)
        assert stick[0] <= limit * (1.0 + 1e-12)
        assert F[0, 1] < 0.0 or t == 0.0            # friction on the tool tip opposes its motion
        flag = model.slip_flags(lam, stick)[0]
        if flag and first_on is None:
            first_on = t
        if k < n:
            x = rk4_step(f, t, x, h)
    assert first_on is not None and t_on <= first_on <= t_on + h
    # saturated: the total tangential force on the tip (spring + damper) is the Coulomb limit
    assert -F[0, 1] == pytest.approx(limit, rel=2 * math.exp(-n * h / tau))
    assert limit == pytest.approx(mu * lam_target, rel=1e-3)


# --- grasp equilibrium (3.6) and wrench balance (3.1) -----------------------------------------------
def test_grasp_equilibrium_is_an_equilibrium(cp, model):
    state, tips = model.initial_state()
    dstate, F, lam, delta, _ = model.evaluate(state, tips, np.zeros((2, 3)))
    tol = force_round_off(cp)
    np.testing.assert_allclose(lam, cp.squeeze_force_N, rtol=0, atol=tol)
    np.testing.assert_allclose(delta, cp.squeeze_force_N / cp.normal_stiffness_N_per_m, rtol=0,
                               atol=tol / cp.normal_stiffness_N_per_m)
    weight = np.array([0.0, 0.0, -cp.mass_kg * cp.gravity_m_per_s2])
    # each tangential spring carries half the weight: F_t,i = -m g0 / 2 e_z on each tool tip
    np.testing.assert_allclose(F[:, 2], weight[2] / 2.0, rtol=0, atol=tol)
    np.testing.assert_allclose(F[0] + F[1], weight, rtol=0, atol=tol)          # forces balance m_o g
    np.testing.assert_allclose(dstate[3:6], 0.0, rtol=0, atol=tol / cp.mass_kg)  # zero object acceleration
    np.testing.assert_array_equal(dstate[6:], 0.0)                              # no anchor motion at rest
    # and it stays there: one second of the block with the tool tips held still
    block = ObjectContact(cp, internal_step_s=0.25e-3)
    for _ in range(111):
        block.step(0.009)
    np.testing.assert_allclose(block.state[0:3], cp.centre_initial_m, rtol=0, atol=1e-12)
    np.testing.assert_allclose(block.state[3:6], 0.0, rtol=0, atol=1e-10)


def random_states(cp: ContactParams, model: ContactModel, n: int, seed: int):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        state = np.zeros(STATE_SIZE)
        state[0:3] = cp.centre_initial_m + 1e-3 * rng.normal(size=3)
        state[3:6] = 0.05 * rng.normal(size=3)
        anchors = 2e-4 * rng.normal(size=(2, 3))
        anchors[:, 0] = 0.0
        state[6:12] = anchors.ravel()
        # penetrations from -0.5 mm (lost) to 1.5 mm, the tips anywhere near their faces
        tips = tips_at_penetration(model, cp.centre_initial_m, 0.0)
        tips[:, 0] -= cp.normals[:, 0] * rng.uniform(-5e-4, 1.5e-3, size=2)
        tips[:, 1:] += 1e-3 * rng.normal(size=(2, 2))
        yield state, tips, 0.05 * rng.normal(size=(2, 3))


def test_wrench_balance_and_spec_forces_at_random_states(cp, model):
    """m_o xdd_o = m_o g - F_c1 - F_c2 at random states, and every force equals an independent
    implementation of (3.2)-(3.4)."""
    tol = force_round_off(cp)
    lost = slipping = 0
    for state, tips, tips_v in random_states(cp, model, 300, seed=7):
        dstate, F, lam, delta, stick = model.evaluate(state, tips, tips_v)
        weight = cp.mass_kg * np.array([0.0, 0.0, -cp.gravity_m_per_s2])
        np.testing.assert_allclose(cp.mass_kg * dstate[3:6], weight - F[0] - F[1], rtol=0, atol=tol)
        np.testing.assert_array_equal(dstate[0:3], state[3:6])
        d_ref, F_ref, lam_ref, delta_ref, stick_ref = spec_contact(cp, state, tips, tips_v)
        np.testing.assert_allclose(F, F_ref, rtol=0, atol=tol)
        np.testing.assert_allclose(lam, lam_ref, rtol=0, atol=tol)
        np.testing.assert_allclose(delta, delta_ref, rtol=0, atol=tol / cp.normal_stiffness_N_per_m)
        np.testing.assert_allclose(stick, stick_ref, rtol=1e-12, atol=tol)
        np.testing.assert_allclose(dstate, d_ref, rtol=1e-12, atol=tol / cp.mass_kg)
        assert np.all(lam >= 0.0)
        flags = model.slip_flags(lam, stick)
        np.testing.assert_array_equal(flags, ((stick > cp.slip_ratio * cp.friction_coefficient * lam_ref)
                                              | (lam_ref <= 0)).astype(float))
        assert [model.slip_flag(float(lam[i]), float(stick[i])) for i in range(2)] == flags.tolist()
        lost += int(np.sum(lam == 0.0))
        slipping += int(np.sum(model.slip_flags(lam, stick)))
    assert lost > 10 and slipping > lost           # the sample covers lost and slipping contacts


# --- the position-driven stick form (§3.4) ----------------------------------------------------------
def test_position_form_matches_the_literal_velocity_form_while_sticking(cp, model):
    """Integrating the anchor a_i (zeta = P_t (x_i - x_o) - a_i) and integrating (3.3) for zeta directly are
    the same ODE (zetadot = P_t (x_i' - x_o') - adot). RK4 on the two differs only by RK4's quadrature of the
    known velocities, O(h^5 w^5 A) per step, far below round-off for this smooth motion: the two solutions
    must agree to round-off of the deflection."""
    kt, bt = cp.tangential_stiffness_N_per_m, cp.tangential_damping_N_s_per_m
    mu, eps = cp.friction_coefficient, cp.friction_epsilon_N
    P = np.diag([0.0, 1.0, 1.0])
    x_o0 = cp.centre_initial_m
    tip0 = tips_at_penetration(model, x_o0, cp.squeeze_force_N / cp.normal_stiffness_N_per_m)
    w, A = 2 * math.pi * 3.0, 1e-4

    def motion(t):
        """Object and tool tip 1 on smooth paths: (x_o, v_o, x_1, v_1)."""
        x_o = x_o0 + np.array([0.0, 2 * A * math.sin(0.5 * w * t), 0.0])
        v_o = np.array([0.0, A * w * math.cos(0.5 * w * t), 0.0])
        x1 = tip0[0] + A * np.array([0.2 * math.sin(w * t), math.sin(w * t), 1.0 - math.cos(w * t)]) \
            + (x_o - x_o0)
        v1 = A * w * np.array([0.2 * math.cos(w * t), math.cos(w * t), math.sin(w * t)]) + v_o
        return x_o, v_o, x1, v1

    def position_form(t, a):
        x_o, v_o, x1, v1 = motion(t)
        s = np.zeros(STATE_SIZE)
        s[0:3], s[3:6], s[6:9] = x_o, v_o, a
        tips, tips_v = tip0.copy(), np.zeros((2, 3))
        tips[1] = model.contact_points(x_o)[1] - 5e-4 * cp.normals[1]
        tips_v[1] = v_o
        tips[0], tips_v[0] = x1, v1
        dstate, F, lam, _, stick = model.evaluate(s, tips, tips_v)
        return dstate[6:9], F[0], lam[0], model.slip_flags(lam, stick)[0]

    def literal(t, zeta):
        x_o, v_o, x1, v1 = motion(t)
        lam = position_form(t, P @ (x1 - x_o) - zeta)[2]
        v_t = P @ (v1 - v_o)
        return P @ (v_t - kt * np.linalg.norm(v_t) * zeta / (mu * lam + eps))

    def run(h, n):
        a = np.zeros(3)
        zeta = np.zeros(3)
        for k in range(n):
            a = rk4_step(lambda t, y: position_form(t, y)[0], k * h, a, h)
            zeta = rk4_step(literal, k * h, zeta, h)
            assert position_form((k + 1) * h, a)[3] == 0.0      # sticking throughout
        t = n * h
        x_o, v_o, x1, _ = motion(t)
        zeta_pos = P @ (x1 - x_o) - a
        F_pos = position_form(t, a)[1]
        F_lit = -kt * zeta - bt * literal(t, zeta)
        return zeta_pos, zeta, F_pos, F_lit

    T = 0.5
    zeta_pos, zeta_lit, F_pos, F_lit = run(T / 1000, 1000)
    scale = np.max(np.abs(zeta_lit))
    assert scale > 0.5 * A                                     # the spring is really loaded
    np.testing.assert_allclose(zeta_pos, zeta_lit, rtol=0, atol=1e-10 * scale)
    np.testing.assert_allclose(F_pos[1:], F_lit[1:], rtol=0, atol=1e-10 * kt * scale)


# --- the block: state save/restore, input extrapolation -------------------------------------------
def test_object_contact_save_restore_continues_bit_identically():
    params = load_circle({"simulation.force_noise": True})
    cp = params.contact.object
    sensors = (params.contact.sensor1, params.contact.sensor2)
    block = ObjectContact(cp, 0.25e-3, extrapolate=True, force_sensors=[ForceSensor.of(s) for s in sensors])
    _, tips0 = block.model.initial_state()

    def drive(block, k0, n):
        out = []
        for k in range(k0, k0 + n):
            t = 0.009 * k
            x = tips0 + 1e-4 * np.array([[math.sin(3 * t), math.sin(5 * t), math.cos(4 * t)]] * 2)
            v = 1e-4 * np.array([[3 * math.cos(3 * t), 5 * math.cos(5 * t), -4 * math.sin(4 * t)]] * 2)
            block.set_tips(x, v)
            F, lam, delta, slip, x_o, v_o = block.outputs()
            out.append(np.concatenate([F.ravel(), lam, delta, slip, x_o, v_o, block.state]))
            block.step(0.009)
        return np.array(out)

    drive(block, 0, 40)
    saved = block.get_state()
    first = drive(block, 40, 40)
    fresh = ObjectContact(cp, 0.25e-3, extrapolate=True, force_sensors=[ForceSensor.of(s) for s in sensors])
    fresh.set_state(saved)
    again = drive(fresh, 40, 40)
    np.testing.assert_array_equal(first, again)
    block.set_state(saved)                       # restoring into the used block works the same
    np.testing.assert_array_equal(drive(block, 40, 40), first)
    assert np.std(first[:, 6:8]) > 0             # the noise draws were really part of the state


def test_extrapolated_inputs_are_exact_for_a_tip_at_constant_velocity(cp, model):
    """Tool tips moving at constant velocity: the block with extrapolated inputs reproduces the object driven
    by the continuously moving tips (same RK4 stages) to round-off; holding the inputs over each 9 ms step
    does not."""
    h_int, H, n_macro = 0.25e-3, 0.009, 60
    n_sub = round(H / h_int)
    state0, tips0 = model.initial_state()
    v = np.array([[0.0, 0.03, -0.02], [0.0, 0.03, -0.02]])

    def continuous():
        x = state0.copy()
        f = lambda t, s: model.evaluate(s, tips0 + v * t, v)[0]   # noqa: E731
        for k in range(n_macro * n_sub):
            x = rk4_step(f, k * h_int, x, h_int)
        return x

    def block_run(extrapolate):
        block = ObjectContact(cp, h_int, extrapolate=extrapolate)
        for k in range(n_macro):
            block.set_tips(tips0 + v * (k * H), v)
            block.step(H)
        return block.state

    ref = continuous()
    err_extrapolate = np.max(np.abs(block_run(True)[0:3] - ref[0:3]))
    err_hold = np.max(np.abs(block_run(False)[0:3] - ref[0:3]))
    assert np.max(np.abs(ref[0:3] - state0[0:3])) > 0.01            # the object was carried along
    assert err_extrapolate < 1e-12
    # holding lags the tips by |v| H / 2 on average over a step, and that lag drives the object's grasp
    # modes: the error is at least of the order of the mean lag
    assert err_hold > 0.5 * np.linalg.norm(v[0]) * H / 2


def test_tangential_force_never_exceeds_the_coulomb_limit(cp, model):
    """|F_t,i| <= mu lambda_i at any state, including damper transients (Coulomb's law)."""
    rng = np.random.default_rng(7)
    state0, tips0 = model.initial_state()
    for _ in range(200):
        state = state0 + np.concatenate([rng.normal(0, 2e-4, 3), rng.normal(0, 0.2, 3), rng.normal(0, 2e-4, 6)])
        tips = tips0 + rng.normal(0, 2e-4, (2, 3))
        _, F, lam, _, _ = model.evaluate(state, tips, rng.normal(0, 0.2, (2, 3)))
        tangential = np.linalg.norm(F[:, 1:], axis=1)
        assert np.all(tangential <= cp.friction_coefficient * lam * (1 + 1e-12) + 1e-12)


def test_sliding_contact_that_opens_stays_finite(cp):
    """A tool tip sliding along the face while it backs out: lambda -> 0 while sliding, where the stick
    equation's rate k_t |v_t| / (mu lambda + eps_F) grows without bound; the bounded model stays finite
    and the contact ends with no force."""
    block = ObjectContact(cp, internal_step_s=1e-3)
    tips = block.tips_x.copy()
    v = np.zeros((2, 3))
    v[0] = [-0.002, 0.05, 0.0]  # A465 tip backs out at 2 mm/s while sliding at 5 cm/s; lambda = 0 after ~0.5 s
    # (with the rate bound lifted, object.max_bristle_rate_per_s = 1e12, this run diverges at about 0.47 s)
    for _ in range(600):
        block.set_tips(tips, v)
        block.step(1e-3)
        tips = tips + v * 1e-3
    F, lam, *_ = block.outputs()
    assert np.all(np.isfinite(block.get_state()["state"]))
    assert lam[0] == 0.0 and np.allclose(F[0], 0.0)


def test_output_row_is_laid_out_as_the_contact_table():
    """plant.contact.output_row (the contact FMU's outputs and the reference's columns) against the signal table,
    keyed: every value lands in its own column."""
    from foundation.signals import circle as sig, row
    from plant.contact import output_row
    F, sensed, delta, slip, obj = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0], [7.0, 8.0], [9.0, 10.0], [11.0, 12.0], \
        [13.0, 14.0, 15.0, 16.0, 17.0, 18.0]
    keyed = {"obj": obj[0:3], "obj_v": obj[3:6]}
    for i in (1, 2):
        keyed.update({f"Fc{i}": F[3 * i - 3:3 * i], sig.contact_port(i, "lambda"): sensed[i - 1],
                      sig.contact_port(i, "pen"): delta[i - 1], sig.contact_port(i, "slip"): slip[i - 1]})
    assert output_row(F, sensed, delta, slip, obj) == row(sig.CONTACT_OUTPUTS, keyed)
