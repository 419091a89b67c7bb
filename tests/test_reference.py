"""System tests of the monolithic reference (spec §9.2) and its error handling (reference, CLI).

The two full 13.005 s runs (baseline and proposed controller) are made once per module. Tolerances are
derived from the model: the force loop's decay rate, the grasp compliance and the no-slip bound on the stick
deflection, the object's measured acceleration, RK4's order, energy conservation.
"""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import coopfmu.cli as cli
from conftest import load_circle
from foundation.signals import circle as sig
from foundation.params import ParameterError
from coopfmu.scenarios.circle.reference import CircleReference, SimulationError, run_reference
from coopfmu.results import read_csv
from plant.arm import ArmDynamics
from plant.integrate import rk4_step
from plant.robot import InverseKinematicsError

REPO = Path(__file__).resolve().parents[1]
CONTROLLERS = ("baseline", "proposed")
ROBOTS = ("A465", "A255")


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """{controller: (params, ReferenceResult, out_dir)} of the full task, each run once."""
    out = {}
    for controller in CONTROLLERS:
        params = load_circle({"controller.variant": controller})
        folder = tmp_path_factory.mktemp(f"reference_{controller}")
        out[controller] = (params, run_reference(params, folder), folder)
    return out


def column(result, component: str, variable: str) -> np.ndarray:
    return result.series[sig.column(component, variable)]


def contact_series(result, index: int, name: str) -> np.ndarray:
    return column(result, sig.CONTACT_COMPONENT, sig.contact_port(index, name))


def vectors(result, component: str, names) -> np.ndarray:
    return np.column_stack([column(result, component, n) for n in names])


# --- §9.2: the S1 ordering, saturation, grasp --------------------------------------------------------
def test_full_runs_complete_and_record_what_they_return(runs):
    for controller, (params, result, folder) in runs.items():
        n = round(params["cell"]["stop_time_s"] / params["cell"]["sample_time_s"]) + 1
        assert result.data.shape == (n, 1 + len(result.columns))
        np.testing.assert_array_equal(result.series["time"], np.arange(n) * params["cell"]["sample_time_s"])
        recorded = read_csv(folder / "results.csv")
        assert list(recorded) == ["time", *result.columns]
        np.testing.assert_array_equal(np.column_stack(list(recorded.values())), result.data)  # repr round-trips
        summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
        assert summary["status"] == "completed" and summary["controller"] == controller
        assert summary["robots"] == json.loads(json.dumps(result.summary["robots"]))


def test_proposed_controller_lowers_the_force_index_by_30_percent(runs):
    base, prop = runs["baseline"][1].summary["robots"], runs["proposed"][1].summary["robots"]
    for robot in ROBOTS:
        assert prop[robot]["force_index_n"] <= 0.7 * base[robot]["force_index_n"], robot


def test_position_index_stays_within_5_percent_of_the_baseline(runs):
    base, prop = runs["baseline"][1].summary["robots"], runs["proposed"][1].summary["robots"]
    for robot in ROBOTS:
        ratio = prop[robot]["position_index_m"] / base[robot]["position_index_m"]
        assert abs(ratio - 1.0) <= 0.05, (robot, ratio)


def test_no_saturation_at_the_defaults(runs):
    for controller, (params, result, _) in runs.items():
        for robot in ROBOTS:
            c = sig.controller_component(robot)
            u_max = params["robots"][robot]["motor"]["command_max_V"]
            assert not np.any(vectors(result, c, sig.joints("usat"))), (controller, robot)
            assert np.max(np.abs(vectors(result, c, sig.joints("u")))) < u_max
            assert result.summary["robots"][robot]["saturated_samples"] == 0


def test_the_object_is_held_throughout(runs):
    for controller, (params, result, _) in runs.items():
        for index in (1, 2):
            assert np.all(contact_series(result, index, "lambda") > 0.0), (controller, index)
            assert np.all(contact_series(result, index, "pen") > 0.0)
            assert not np.any(contact_series(result, index, "slip")), (controller, index)


def test_force_integral_is_the_sum_of_the_measured_force_errors(runs):
    """The controller state dF logged at t_k is h * sum_{j<k} (lambda_j - lambda_d) (spec §5.8 step 8)."""
    for _, (params, result, _) in runs.items():
        h = params["cell"]["sample_time_s"]
        for robot in ROBOTS:
            index = params["robots"][robot]["index"]
            c = sig.controller_component(robot)
            dlam = contact_series(result, index, "lambda") - column(result, c, "lambda_d")
            expected = np.concatenate([[0.0], np.cumsum(h * dlam[:-1])])
            np.testing.assert_allclose(column(result, c, "dF"), expected, rtol=0, atol=1e-12)


def test_the_squeeze_is_held_at_lambda_d_after_the_motion(runs):
    """Mean normal force over the final hold [t_f + 1 s, T_end] equals lambda_d within what is left of the
    motion's force transient after 1 s: the force-integral loop dF'' + beta dF' + k_n xi dF = 0 (compliant
    contact, spec §3.8/§5.1) decays at rate beta / 2."""
    for controller, (params, result, _) in runs.items():
        t = result.series["time"]
        t_f = params["task"]["end_time_s"]
        t_i = params["task"]["start_time_s"]
        hold = t >= t_f + 1.0
        for robot in ROBOTS:
            index = params["robots"][robot]["index"]
            beta = params["robots"][robot]["gains"]["beta_per_s"]
            dlam = contact_series(result, index, "lambda") - params["task"]["squeeze_force_N"]
            transient = np.max(np.abs(dlam[(t >= t_i) & (t <= t_f)]))
            tol = transient * math.exp(-0.5 * beta * 1.0)
            assert abs(np.mean(dlam[hold])) <= tol, (controller, robot, np.mean(dlam[hold]), tol)
            assert np.max(np.abs(dlam[hold])) <= tol


def test_the_tool_tips_carry_the_weight_when_the_object_is_at_rest(runs):
    """F_c1 + F_c2 = m_o g - m_o xdd_o: with the object at rest (before t_i, and after the motion has
    settled) the tangential forces carry the weight to within m_o |xdd_o|, the acceleration estimated from
    the logged object velocity (twice its largest central difference, for the samples between)."""
    for controller, (params, result, _) in runs.items():
        t = result.series["time"]
        m_o, g0 = params["object"]["mass_kg"], params["cell"]["gravity_m_per_s2"]
        F_sum = sum(vectors(result, sig.CONTACT_COMPONENT, [sig.contact_port(i, f"Fc_{a}") for a in sig.AXES])
                    for i in (1, 2))
        v_o = vectors(result, sig.CONTACT_COMPONENT, [f"obj_v{a}" for a in sig.AXES])
        acc = np.gradient(v_o, t, axis=0)
        for window in ((t >= 0.3) & (t < params["task"]["start_time_s"]),
                       t >= params["task"]["end_time_s"] + 1.0):
            tol = 2.0 * m_o * np.max(np.abs(acc[window]), axis=0) + 1e-9
            residual = np.abs(F_sum[window] - np.array([0.0, 0.0, -m_o * g0]))
            assert np.all(residual <= tol), (controller, residual.max(axis=0), tol)
            assert np.all(tol < 0.01 * m_o * g0)            # i.e. the object really is at rest there


def test_the_object_follows_the_circle(runs):
    """x_o - x_o^d = (x_i - x_d,i) - g_i for either robot i, where g_i is the grasp's deviation from its
    nominal offset: the normal compliance delta_i - delta_d, the stick deflection (|k_t zeta| <= 0.95 mu lambda
    while no slip is flagged), the weight preload m_o g0 / (2 k_t) of the anchor, and the anchor's creep
    (eq. 3.3 has no pure stick: |a_dot| = k_t |v_t| |zeta| / (mu lambda + eps) <= 0.95 |v_t| while not slipping)."""
    for controller, (params, result, _) in runs.items():
        task = params.circle_task()
        t = result.series["time"]
        obj = params["object"]
        x_o = vectors(result, sig.CONTACT_COMPONENT, [f"obj_{a}" for a in sig.AXES])
        v_o = vectors(result, sig.CONTACT_COMPONENT, [f"obj_v{a}" for a in sig.AXES])
        x_od = np.array([task.object_reference(tk).x_o for tk in t])
        e_o = np.linalg.norm(x_o - x_od, axis=1)
        k_t, mu, ratio = obj["tangential_stiffness_N_per_m"], obj["friction_coefficient"], obj["slip_ratio"]
        delta_d = task.penetration_desired_m
        preload = obj["mass_kg"] * params["cell"]["gravity_m_per_s2"] / (2.0 * k_t)
        for robot in ROBOTS:
            index = params["robots"][robot]["index"]
            p, c = sig.plant_component(robot), sig.controller_component(robot)
            e_tip = np.linalg.norm(vectors(result, p, sig.axes("ee")) - vectors(result, c, sig.axes("xd")), axis=1)
            v_t = np.linalg.norm((vectors(result, p, [f"ee_v{a}" for a in sig.AXES]) - v_o)[:, 1:], axis=1)
            # creep bound from the sampled slip speed, doubled for what the 9 ms samples of v_t miss
            creep = ratio * np.concatenate([[0.0], np.cumsum(0.5 * (v_t[1:] + v_t[:-1]) * np.diff(t))])
            lam = contact_series(result, index, "lambda")
            grasp = (np.abs(contact_series(result, index, "pen") - delta_d) + ratio * mu * lam / k_t
                     + preload + 2.0 * creep)
            assert np.all(e_o <= e_tip + grasp), (controller, robot, np.max(e_o - e_tip - grasp))
            assert np.max(grasp - 2.0 * creep) < 0.5e-3   # the grasp compliance itself is sub-millimetre
        assert np.max(e_o) < 5e-3                         # "a few mm": the tool tips' tracking error


# --- the per-sample law the reference runs ------------------------------------------------------------
def matrix_form_law(ctrl, t, q, lam, qhat, qhat_dot, qo_dot):
    """(5.1), (5.5), (5.6)/(5.7) written with the projector matrices of §3.8 and H, C, g from the mass matrix,
    the Christoffel Coriolis matrix and the gravity vector (not RNEA); the mode-C drive inversion of §2.1."""
    from constraint_matrices import constraint_projection, projection_derivatives
    g, model, n = ctrl.gains, ctrl.model, ctrl.face_normal
    ref = ctrl.task.robot_reference(ctrl.name, t)
    proj = constraint_projection(model.jacobian(q), n)
    P_dot, pinv_dot = projection_derivatives(proj.a, model.jacobian_dot(q, qo_dot).T @ n)
    dp = n @ (model.fk(q) - ctrl.face_point_m) - ctrl.p_d_m
    dlam, dF = lam - ctrl.lambda_d_N, ctrl.dF_N_s
    mu, K_T, k_F = g.mu_T_per_N_s, g.K_T_N, g.k_F_per_s
    reference_variant = ctrl.variant == "proposed" and ctrl.tanh_variant == "reference"
    F, F_dot = (math.tanh(mu * dF) / mu, (1 - math.tanh(mu * dF) ** 2) * dlam) if reference_variant else (dF, dlam)
    a_t = ref.qd_dot - g.Lambda_per_s * (qhat - ref.q_d)
    a_f = -g.beta_per_s * dp + g.xi_m_per_N_s2 * F
    qr_dot = proj.Q @ a_t + proj.J_phi_pinv * a_f
    qr_ddot = (-P_dot @ a_t + proj.Q @ (ref.qd_ddot - g.Lambda_per_s * (qhat_dot - ref.qd_dot)) + pinv_dot * a_f
               + proj.J_phi_pinv * (-g.beta_per_s * (proj.a @ qo_dot) + g.xi_m_per_N_s2 * F_dot))
    v_c = qr_dot if ctrl.coriolis_arg == "qr" else qo_dot
    dynamics = model.mass_matrix(q) @ qr_ddot + model.coriolis_matrix(q, v_c) @ qr_dot + model.gravity(q)
    f_n = {"baseline": ctrl.lambda_d_N - k_F * dF, "add": ctrl.lambda_d_N - k_F * dF - K_T * math.tanh(mu * dF),
           "replace": ctrl.lambda_d_N - K_T * math.tanh(mu * dF), "reference": ctrl.lambda_d_N - k_F * dF}[
        "baseline" if ctrl.variant == "baseline" else ctrl.tanh_variant]
    tau = dynamics + model.params.viscous_N_m_s_per_rad * qr_dot - g.K_R_N_m_s_per_rad * (qo_dot - qr_dot) - proj.a * f_n
    mp = ctrl.motors.p
    u = np.clip(tau / (mp.torque_per_amp_N_m_per_A * mp.amp_gain_A_per_V), -mp.command_max_V, mp.command_max_V)
    return qr_dot, qr_ddot, tau, u


@pytest.mark.parametrize("overrides", [{"controller.variant": "baseline"}, {}, {"controller.tanh_variant": "replace"},
                                       {"controller.tanh_variant": "reference"}, {"controller.coriolis_arg": "qo"},
                                       {"controller.model_scale": 1.3}])
def test_controllers_compute_the_matrix_form_of_the_law(overrides):
    """The reference's controllers (HybridController.outputs, written on floats for speed) agree with the
    matrix form of the law to round-off, at perturbed states along the whole task."""
    from controller.hybrid import HybridController
    params = load_circle(overrides)
    rng = np.random.default_rng(11)
    for robot in ROBOTS:
        ctrl = HybridController(params.robot(robot).controller)
        for t in rng.uniform(0.0, params["cell"]["stop_time_s"], 25):
            ref = ctrl.task.robot_reference(ctrl.name, t)
            q = ref.q_d + 0.01 * rng.normal(size=3)
            args = (q, 10.0 + 2.0 * rng.normal(), q + 1e-3 * rng.normal(size=3),
                    ref.qd_dot + 0.05 * rng.normal(size=3), ref.qd_dot + 0.05 * rng.normal(size=3))
            ctrl.dF_N_s = rng.normal()
            out = ctrl.outputs(t, *args)
            qr_dot, qr_ddot, tau, u = matrix_form_law(ctrl, t, *args)
            np.testing.assert_allclose(out.qr_dot_rad_s, qr_dot, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(out.qrdd_rad_s2, qr_ddot, rtol=1e-10, atol=1e-10)
            np.testing.assert_allclose(out.tau_cmd_N_m, tau, rtol=1e-10, atol=1e-10)
            np.testing.assert_allclose(out.u_V, u, rtol=1e-10, atol=1e-11)
            np.testing.assert_array_equal(out.usat, np.abs(tau / (ctrl.motors.p.torque_per_amp_N_m_per_A
                                                                  * ctrl.motors.p.amp_gain_A_per_V))
                                          > ctrl.motors.p.command_max_V)


# --- numerics ---------------------------------------------------------------------------------------
def test_rk4_step_convergence():
    """1 ms (the product's step) against 0.5 and 0.25 ms over 2 s: the differences shrink at least as
    h^2.5 (RK4 is 4th order away from the smoothed Coulomb kink), so |x_1ms - x_0.25ms| / (1 - 4^-p) bounds
    the 1 ms error; it must stay below 1e-3 N and 1e-6 m."""
    stop = 2.007
    results = {h: run_reference(load_circle({"simulation.internal_step_s": h}), stop_time_s=stop)
               for h in (1e-3, 0.5e-3, 0.25e-3)}
    cols = results[1e-3].columns
    force = [k for k, c in enumerate(cols) if c.endswith("_lambda") or "_Fc_" in c]
    position = [k for k, c in enumerate(cols) if ".ee_" in c and ".ee_v" not in c or ".obj_" in c and "obj_v" not in c]
    assert len(force) == 8 and len(position) == 9

    def diff(a, b, idx):
        return np.max(np.abs(results[a].data[:, 1:][:, idx] - results[b].data[:, 1:][:, idx]))

    for idx, limit in ((force, 1e-3), (position, 1e-6)):
        d_coarse, d_fine = diff(1e-3, 0.5e-3, idx), diff(0.5e-3, 0.25e-3, idx)
        order = math.log2(d_coarse / d_fine)
        assert order >= 2.5, order
        assert diff(1e-3, 0.25e-3, idx) / (1.0 - 4.0 ** -order) < limit


def energy_balance_mismatch(internal_step_s: float, duration_s: float) -> tuple[float, float, float]:
    """Arms + object: d/dt (T + V) = sum over arms of qdot^T (tau_m - friction) + sum_i F_c,i . (v_i - v_o)
    (the power the contacts hand over; F_c,i acts on tool tip i, -F_c,i on the object). The power is
    integrated alongside the reference's own RHS, sample by sample with its controllers and the same RK4
    step; while the contacts stay closed the RHS is smooth and the balance closes to the integrator's error.
    (Across a contact loss F_t jumps to zero and RK4 loses its order there.)

    Returns (energy change - work, energy change, integral of |power|) [J]."""
    params = load_circle({"simulation.internal_step_s": internal_step_s})
    sim = CircleReference(params)
    arms, contact, so = sim.arms, sim.contact, sim._obj_slice
    m_o, g0 = params["object"]["mass_kg"], params["cell"]["gravity_m_per_s2"]

    def power(x):
        tips = [arm.tip(x[k * 9:(k + 1) * 9]) for k, arm in enumerate(arms)]
        _, F_c, lam, _, _ = contact.evaluate(x[so], np.array([tp[0] for tp in tips]),
                                             np.array([tp[1] for tp in tips]))
        p = 0.0
        for k, arm in enumerate(arms):
            qd, i = x[k * 9 + 3:k * 9 + 6], x[k * 9 + 6:k * 9 + 9]
            p += qd @ (arm.motors.joint_torque(i) - arm.robot.friction_torque(qd)) + F_c[k] @ (tips[k][1] - x[so][3:6])
        return p, lam

    def energy(x):
        e = 0.5 * m_o * x[so][3:6] @ x[so][3:6] + m_o * g0 * x[so][2]
        for k, arm in enumerate(arms):
            q, qd = x[k * 9:k * 9 + 3], x[k * 9 + 3:k * 9 + 6]
            e += arm.robot.kinetic_energy(q, qd) + arm.robot.potential_energy(q)
        return e

    h = sim.h
    n_sub = round(h / params["simulation"]["internal_step_s"])
    dt = h / n_sub
    y = np.concatenate([sim.state, [0.0, 0.0]])
    e0 = energy(sim.state)
    for n in range(round(duration_s / h)):
        t = n * h
        sim.state = y[:-2]
        _, commands, _ = sim._sample(t)
        for k, (q_meas, qrdd, lam_meas) in enumerate(sim._pending_updates):
            sim.observers[k].update(q_meas, qrdd)
            sim.controllers[k].update(h, lam_meas)
        # each robot's (first, later) command of the sample: the same one when feedthrough is resolved
        f = sim._rhs([arm.motors.held_input(commands[k][0]) for k, arm in enumerate(arms)])

        def augmented(tt, yy):
            p, _ = power(yy[:-2])
            return np.concatenate([f(tt, yy[:-2].tolist()), [p, abs(p)]])

        for m in range(n_sub):
            y = rk4_step(augmented, t + m * dt, y, dt)
        assert np.all(power(y[:-2])[1] > 0)          # contacts closed: a smooth RHS
    work, flow = y[-2], y[-1]
    change = energy(y[:-2]) - e0
    return change - work, change, flow


def test_mechanical_energy_balance_of_the_coupled_model():
    """The energy balance of energy_balance_mismatch closes to RK4's error: the mismatch is small against
    the energy exchanged and shrinks at 4th order (>= 8x when the step is halved), so it is integration
    error, not a missing or inconsistent term (the first 1.2 s: the squeeze and the start of the motion)."""
    coarse, change, flow = energy_balance_mismatch(1e-3, 1.2)
    fine, _, _ = energy_balance_mismatch(0.5e-3, 1.2)
    assert flow > 0.03 and abs(change) > 1e-3          # a real exchange of energy [J]
    assert abs(coarse) < 1e-4 * flow
    assert abs(fine) < abs(coarse) / 8.0, (coarse, fine)


# --- bad input and failures: clear errors, no or valid files -----------------------------------------
@pytest.mark.parametrize("override, key, fragment", [
    ("object.no_such_key=1", "object.no_such_key", "unknown parameter"),
    ("object.mass_kg=-0.4", "object.mass_kg", "> 0 kg"),
    ("robots.A465.gains.k_d_per_s=0", "robots.A465.gains.k_d_per_s", "> 0"),
    ("robots.A255.gains.K_R_N_m_s_per_rad=[12, 0, 10.5]", "robots.A255.gains.K_R_N_m_s_per_rad", "> 0"),
])
def test_bad_parameters_fail_before_any_file(tmp_path, capsys, override, key, fragment):
    out = tmp_path / "run"
    with pytest.raises(ParameterError, match=key.replace(".", r"\.")):
        load_circle([override])
    assert cli.main(["reference", "circle", "--out", str(out), "--set", override]) == 2
    err = capsys.readouterr().err
    assert err.startswith("coopfmu: parameter error:") and key in err and fragment in err
    assert not (out / "results.csv").exists() and not (out / "summary.json").exists()


def test_cli_exit_code_and_message_in_a_subprocess(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "coopfmu.cli", "reference", "circle", "--out", str(out),
                           "--set", "object.mass_kg=-0.4"], cwd=REPO, capture_output=True, text=True, timeout=120,
                          encoding="utf-8")
    assert proc.returncode == 2
    assert "parameter error" in proc.stderr and "object.mass_kg" in proc.stderr and "> 0 kg" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not out.exists() or not any(out.iterdir())


def test_unreachable_trajectory_names_robot_and_time_and_writes_nothing(tmp_path, capsys):
    params = load_circle({"task.circle_radius_m": 1.0})
    out = tmp_path / "run"
    with pytest.raises(InverseKinematicsError, match=r"robot A465: reference at t = \d+\.\d+ s is unreachable"):
        run_reference(params, out)
    assert not out.exists() or not any(out.iterdir())
    assert cli.main(["reference", "circle", "--out", str(out), "--set", "task.circle_radius_m=1.0"]) == 1
    err = capsys.readouterr().err
    assert "unreachable trajectory" in err and "robot A465" in err and "t = " in err and "out of reach" in err
    assert not out.exists() or not any(out.iterdir())


def test_stop_time_off_the_sample_grid_fails_before_any_file(tmp_path, capsys):
    out = tmp_path / "run"
    with pytest.raises(ValueError, match="not a whole number"):
        run_reference(load_circle(), out, stop_time_s=1.0001)
    assert not out.exists() or not any(out.iterdir())
    assert cli.main(["reference", "circle", "--out", str(out), "--stop-time", "1.0001"]) == 1
    assert "not a whole number" in capsys.readouterr().err


@pytest.fixture
def nan_from_the_arm_dynamics_at(monkeypatch):
    """Make the plant's arm dynamics return NaN accelerations from the sample at or after ``t_bad``."""
    def install(t_bad: float):
        clock = [0.0]
        sample = CircleReference._sample
        derivative = ArmDynamics.derivative_floats

        def timed_sample(self, t):
            clock[0] = t
            return sample(self, t)

        def poisoned(self, *args):
            d = derivative(self, *args)
            return d[:3] + [math.nan] * 3 + d[6:] if clock[0] >= t_bad else d

        monkeypatch.setattr(CircleReference, "_sample", timed_sample)
        monkeypatch.setattr(ArmDynamics, "derivative_floats", poisoned)
    return install


def check_partial_results(out: Path, params, t_last: float) -> None:
    """results.csv holds every completed sample (whole rows, finite, on the grid) and nothing after."""
    text = (out / "results.csv").read_text(encoding="utf-8")
    assert text.endswith("\n")
    lines = text.splitlines()
    assert len({line.count(",") for line in lines}) == 1            # whole rows only
    data = read_csv(out / "results.csv")
    h = params["cell"]["sample_time_s"]
    n = round(t_last / h) + 1
    np.testing.assert_allclose(data["time"], np.arange(n) * h, rtol=0, atol=1e-12)
    assert all(np.all(np.isfinite(v)) for v in data.values())
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert summary["status"] == "failed" and summary["samples_written"] == n
    assert "SimulationError" in summary["error"] and f"t = {t_last:.6f} s" in summary["error"]


def test_nan_mid_run_raises_simulation_error_and_keeps_valid_results(tmp_path, nan_from_the_arm_dynamics_at):
    params = load_circle()
    nan_from_the_arm_dynamics_at(1.0)
    out = tmp_path / "run"
    t_last = 112 * params["cell"]["sample_time_s"]        # the first sample at or after 1 s: 1.008 s
    with pytest.raises(SimulationError, match=rf"between t = {t_last:.6f} s and"):
        run_reference(params, out, stop_time_s=2.007)
    check_partial_results(out, params, t_last)


def test_nan_mid_run_through_the_cli(tmp_path, capsys, nan_from_the_arm_dynamics_at):
    params = load_circle()
    nan_from_the_arm_dynamics_at(0.5)
    out = tmp_path / "run"
    t_last = 56 * params["cell"]["sample_time_s"]
    assert cli.main(["reference", "circle", "--out", str(out), "--stop-time", "1.008"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("coopfmu: SimulationError:") and f"t = {t_last:.6f} s" in err
    check_partial_results(out, params, t_last)


def test_non_finite_controller_output_is_caught_at_its_sample(tmp_path, monkeypatch):
    """A NaN in a logged signal is reported with the sample time and the signal's name, and that sample
    is not written."""
    import controller.hybrid as hybrid
    outputs = hybrid.HybridController.outputs

    def poisoned(self, t_s, *args):
        out = outputs(self, t_s, *args)
        if t_s >= 0.5 and self.name == "A255":
            out.u_V[1] = math.nan
        return out

    monkeypatch.setattr(hybrid.HybridController, "outputs", poisoned)
    params = load_circle()
    out = tmp_path / "run"
    t_bad = 56 * params["cell"]["sample_time_s"]
    with pytest.raises(SimulationError, match=rf"non-finite signal at t = {t_bad:.6f} s: controller_A255\.u\[2\]"):
        run_reference(params, out, stop_time_s=1.008)
    data = read_csv(out / "results.csv")
    assert data["time"][-1] == pytest.approx(t_bad - params["cell"]["sample_time_s"], abs=1e-12)
    assert json.loads((out / "summary.json").read_text(encoding="utf-8"))["status"] == "failed"


def test_cli_success_prints_the_summary(tmp_path, capsys):
    out = tmp_path / "run"
    assert cli.main(["reference", "circle", "--controller", "baseline", "--out", str(out), "--stop-time", "0.09"]) == 0
    head = json.loads(capsys.readouterr().out.splitlines()[0])
    assert head["status"] == "completed" and head["controller"] == "baseline"
    assert head["simulated_time_s"] == pytest.approx(0.09)
    assert len(read_csv(out / "results.csv")["time"]) == 11
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert set(summary["robots"]) == set(load_circle().robot_names)


def _replay_sampled_blocks(params, series, previous_inputs: bool) -> dict[str, float]:
    """Fresh observers and controllers driven by the reference's own recorded inputs (encoder angles and
    measured forces), each block's outputs computed from the inputs of the previous sample
    (``previous_inputs``: a master that reads outputs only after doStep) or of this one; the largest
    relative difference of the replayed outputs from the recorded ones, per block."""
    import dataclasses

    from controller.hybrid import HybridController
    from observer.velocity import VelocityObserver

    t, h = series["time"], params.run.sample_time_s
    task, worst = params.circle_task(), {"observer": 0.0, "controller": 0.0}

    def col(component, names):
        return np.column_stack([series[sig.column(component, n)] for n in names])

    for robot in params.robots:
        r = robot.name
        p, o, c = sig.plant_component(r), sig.observer_component(r), sig.controller_component(r)
        q = col(p, sig.joints("q"))
        lam = series[sig.column(sig.CONTACT_COMPONENT, sig.contact_port(robot.index, "lambda"))]
        recorded_obs = [col(o, sig.joints(n)) for n in ("qhat", "qhatdot", "qodot")]
        observer = VelocityObserver(dataclasses.replace(robot.observer, qhat_start_rad=tuple(q[0].tolist())))
        controller = HybridController(robot.controller, task, r)
        inputs = []
        for n in range(len(t)):
            held = n - 1 if previous_inputs and n > 0 else n
            for name, got, want in zip(("qhat", "qhatdot", "qodot"), observer.outputs(q[held]), recorded_obs):
                worst["observer"] = max(worst["observer"], float(np.max(np.abs(got - want[n]) / (1e-12 + np.abs(want[n])))))
            inputs.append((q[n], lam[n], *(x[n] for x in recorded_obs)))
            out = controller.outputs(t[n], *inputs[held])
            u = col(c, sig.joints("u"))[n]
            worst["controller"] = max(worst["controller"], float(np.max(np.abs(out.u_V - u) / (1e-12 + np.abs(u)))))
            observer.update(q[n], out.qrdd_rad_s2)
            controller.update(h, lam[n])
    return worst


@pytest.mark.parametrize("feedthrough", ["delay", "resolve"])
def test_the_references_feedthrough_mode_is_the_blocks_applied_to_the_right_sample(feedthrough):
    """Issue 17: a reference whose delay mode computed resolved values was caught only by test_libcosim.py.
    With cosimulation.feedthrough = delay every sampled block's outputs at t_k are its law applied to the
    inputs of t_k-1 (t_0 at k = 0); with resolve, to those of t_k. Replayed from the recorded inputs, the
    blocks must give the recorded outputs to round-off -- and not under the other mode's rule. (The multi-rate
    system's rule: in the single-rate one, ``--rate uniform``, a read-after-step master delays by one base step,
    which the samples recorded every 9 ms do not show.)"""
    params = load_circle([f"cosimulation.feedthrough={feedthrough}", "cosimulation.rate=multi"])
    series = run_reference(params, None, 0.504).series
    right = _replay_sampled_blocks(params, series, previous_inputs=feedthrough == "delay")
    wrong = _replay_sampled_blocks(params, series, previous_inputs=feedthrough != "delay")
    assert right["observer"] < 1e-12 and right["controller"] < 1e-12, right
    assert wrong["controller"] > 1e-6, wrong
