"""The Erhart–Hirche scenario (spec §7) co-simulated from the packaged EH_Plant, EH_Object and EH_Ctrl FMUs
by the generic master (fmpy loads them), against the physics, the reduced model (a) and the in-process
reference of model (b).

Speed: the co-simulation runs about 10x faster than real time (a 60 s run at 9 ms, 6667 steps, takes
about 6 s), so the four 60 s runs (oracle and force sensing from 0.70 m and 0.20 m) are made once per
module and shared; the other runs are 9 s long.
"""
from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from controller.adaptive_length import simulate_reduced_model
from coopfmu.scenarios import get_scenario
from coopfmu.cli import main as cli_main
from coopfmu.cosim import run_cosim
from coopfmu.scenarios import get_scenario
from coopfmu.scenarios.uncertain_length import reference
from coopfmu.scenarios.uncertain_length import plots as ul_plots
from coopfmu.scenarios.uncertain_length.plots import FIGURES, plot_length_overlay
from coopfmu.scenarios.uncertain_length.system import export_uncertain_length_ssp
from foundation.signals import column
from foundation.signals.uncertain_length import CTRL, OBJECT, PLANT
from master.errors import MasterError
from master.run import run_system
from figure_layout import assert_laid_out

TOL_M = 0.002            # spec §9.2: within +-2 mm after 60 s
RUN_60_S = 60.003        # 6667 steps of 9 ms: the first grid point at or after 60 s
SHORT_S = 9.0            # 1000 steps
TIMES_S = (10.0, 20.0, 40.0, 60.0)
INITIAL_LENGTHS_M = (0.7, 0.2)
# Co-simulation vs the reduced kinematic model (a), max over the whole 60 s trajectory of d_hat. Model (a) is
# rigid and continuous in time; model (b) samples the laws every h = 9 ms (forward Euler, outputs held) and
# moves the object through 5 kN/m grasp springs. The sampled law lags the continuous one by about h/2, so
# d_hat differs by about (h/2) max|d d_hat/dt|: 4.5 ms * 0.062 m/s = 0.28 mm in the fast start from 0.70 m,
# 0.08 mm from 0.20 m (measured: 0.26 mm and 0.11 mm). 0.5 mm is about twice that bound and a quarter of
# the spec's +-2 mm budget; Gauss-Seidel (end-of-step values handed on) moves d_hat by 1.6-2.1 mm and fails
# it. (The object extrapolating with the previous step's velocity changes oracle runs by only 0.01 mm but
# force-sensed ones by 2.7 mm: the force tests and the in-process comparison below catch that.)
REDUCED_MODEL_TOL_M = 0.5e-3
# Co-simulation vs the in-process reference of the same model (b): the same pure models, the same exchange
# order and the same time grid t0 + n h, so the results agree to round-off. 1e-10 m is far below any
# modelling effect and far above round-off.
IN_PROCESS_TOL_M = 1e-10


def _params(**overrides):
    return get_scenario("uncertain-length").load_params({k.replace("__", "."): v for k, v in overrides.items()})


def _at(result, name: str, t_s: float) -> float:
    t = result.columns["time"]
    return float(result.columns[name][int(np.argmin(np.abs(t - t_s)))])


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory):
    """EH_Plant, EH_Object and EH_Ctrl built once per module in a subprocess (so this process never imports
    the vendored copies pythonfmu loads while building)."""
    out = tmp_path_factory.mktemp("eh_fmus")
    code = ("import sys; from pathlib import Path; from coopfmu.cosim import ensure_fmus; "
            "from coopfmu.scenarios import get_scenario; "
            "ensure_fmus(Path(sys.argv[1]), get_scenario('uncertain-length').fmu_models)")
    proc = subprocess.run([sys.executable, "-c", code, str(out)], capture_output=True, text=True, timeout=300,
                          encoding="utf-8")
    assert proc.returncode == 0, f"building the EH FMUs failed:\n{proc.stdout}\n{proc.stderr}"
    return out


@pytest.fixture(scope="module")
def runs(fmu_dir, tmp_path_factory):
    """The four 60 s co-simulations, {(mode, d_hat(0)): (RunResult, run dir, params)}; plots for one of them."""
    result = {}
    for mode in ("oracle", "force"):
        for d0 in INITIAL_LENGTHS_M:
            params = _params(sensing__mode=mode, task__initial_length_m=d0)
            out = tmp_path_factory.mktemp(f"eh_{mode}_{d0}")
            run = run_cosim(get_scenario("uncertain-length"), params, out, fmu_dir, RUN_60_S, progress=False,
                                             plots=(mode, d0) == ("oracle", 0.7), keep_columns=True)
            result[(mode, d0)] = (run, out, params)
    return result


def _short_cosim(fmu_dir, tmp_path, algorithm=None, **overrides):
    params = _params(**overrides)
    return run_cosim(get_scenario("uncertain-length"), params, tmp_path, fmu_dir, SHORT_S, algorithm, progress=False,
                     plots=False, keep_columns=True)


def _in_process(mode: str, d0: float, stop_s: float, **overrides):
    sets = {"sensing.mode": mode, "task.initial_length_m": d0, "simulation.stop_time_s": stop_s}
    sets.update({k.replace("__", "."): v for k, v in overrides.items()})
    return reference.run(overrides=sets)


def _assert_matches_in_process(cosim, ref):
    c, r = cosim.columns, ref.series
    assert np.array_equal(c["time"].shape, ref.time_s.shape)
    np.testing.assert_allclose(c["time"], ref.time_s, rtol=0, atol=1e-12)
    assert list(r) == list(c), "the reference records the co-simulation's columns"
    for name in (column(CTRL, "eh_dhat"), column(CTRL, "eh_eps1"), column(CTRL, "eh_eps2"), column(OBJECT, "eh_phio"),
                 column(OBJECT, "eh_dist"), column(PLANT, "eh_x1_x"), column(PLANT, "eh_x2_y")):
        np.testing.assert_allclose(c[name], r[name], rtol=0, atol=IN_PROCESS_TOL_M, err_msg=name)
    np.testing.assert_allclose(c[column(OBJECT, "eh_f1_x")], r[column(OBJECT, "eh_f1_x")], rtol=0, atol=1e-7)
    np.testing.assert_allclose(c[column(OBJECT, "eh_fint")], r[column(OBJECT, "eh_fint")], rtol=0, atol=1e-7)


# ---------------------------------------------------------------------------------------------
# Oracle sensing

@pytest.mark.parametrize("d0", INITIAL_LENGTHS_M)
def test_oracle_estimate_converges_to_the_true_length(runs, d0):
    run, _, params = runs[("oracle", d0)]
    s = run.summary
    d = params["object"]["true_length_m"]
    assert s["status"] == "completed" and s["algebraic_loops"] == []
    assert abs(s["length_estimate_at_s"]["60"] - d) <= TOL_M
    d_hat = run.columns[column(CTRL, "eh_dhat")]
    # it starts on the wrong side and ends on the right one (no bounded offset left)
    assert d_hat[0] == pytest.approx(d0)
    assert abs(d_hat[-1] - d) < 0.02 * abs(d0 - d)
    # spec §7.4: eps_i -> 0; the angular errors are small throughout and the internal force stays small
    # without a squeeze (the reference velocities are nearly compatible with the rigid object)
    late = run.columns["time"] >= 50.0
    for i in (1, 2):
        assert np.max(np.abs(run.columns[column(CTRL, f"eh_eps{i}")][late])) < 0.05 * math.radians(s["max_angle_error_deg"])
    assert s["max_angle_error_deg"] < 5.0
    assert s["max_internal_force_n"] < 0.5


@pytest.mark.parametrize("d0", INITIAL_LENGTHS_M)
def test_oracle_agrees_with_reduced_model_and_in_process_reference(runs, d0):
    run, _, params = runs[("oracle", d0)]
    t = run.columns["time"]
    reduced = simulate_reduced_model(params.controller, params["object"]["true_length_m"],
                                     RUN_60_S, time_s=t)
    d_hat = run.columns[column(CTRL, "eh_dhat")]
    assert np.max(np.abs(d_hat - reduced.length_estimate_m)) <= REDUCED_MODEL_TOL_M
    _assert_matches_in_process(run, _in_process("oracle", d0, RUN_60_S))


# ---------------------------------------------------------------------------------------------
# Force sensing

@pytest.mark.parametrize("d0", INITIAL_LENGTHS_M)
def test_force_sensing_converges_to_the_compressed_grasp_length(runs, d0):
    """With force sensing d_hat converges to the compressed grasp length d - 2 F_sq / k_g, not to d.

    Derivation: in the squeezed steady grasp each spring carries F_sq along the object axis c_o,
    f_1 = k_g (p_1 - x_1) = -F_sq c_o and f_2 = k_g (p_2 - x_2) = +F_sq c_o, so x_1 = p_1 + (F_sq/k_g) c_o,
    x_2 = p_2 - (F_sq/k_g) c_o and |x_2 - x_1| = d - 2 F_sq / k_g (0.48 - 2 * 5 / 5000 = 0.478 m).
    Why the estimate lands there: force sensing measures the direction of the line between the end
    effectors (the spring forces point along it), and psi is the relative end-effector speed across that
    line, so the sensed direction turns at psi / |x_2 - x_1|. The adaptation identifies that distance. The
    rigid object itself stays d long; the 2 mm are grasp compliance (spec §7.6, §10 item 5), not an error.
    """
    run, _, params = runs[("force", d0)]
    squeeze_N = params["sensing"]["force"]["squeeze_force_N"]
    k_g = params["object"]["grasp_stiffness_N_per_m"]
    d = params["object"]["true_length_m"]
    compressed_m = d - 2.0 * squeeze_N / k_g
    s = run.summary
    assert s["status"] == "completed" and s["sensing"] == "force"
    assert s["compressed_grasp_length_m"] == pytest.approx(compressed_m)
    assert abs(s["length_estimate_at_s"]["60"] - compressed_m) <= TOL_M
    late = run.columns["time"] >= 40.0
    # the end effectors really sit at the compressed distance and hold the squeeze
    np.testing.assert_allclose(run.columns[column(OBJECT, "eh_dist")][late], compressed_m, atol=5e-5)
    assert np.mean(run.columns[column(OBJECT, "eh_fint")][late]) == pytest.approx(squeeze_N, rel=1e-3)
    if d0 == 0.7:  # converged by 60 s: clearly the compressed length, not d
        assert abs(s["length_estimate_at_s"]["60"] - compressed_m) < 0.25 * (d - compressed_m)
    _assert_matches_in_process(run, _in_process("force", d0, RUN_60_S))


# ---------------------------------------------------------------------------------------------
# Persistent excitation

def test_without_excitation_the_estimate_does_not_move(runs, fmu_dir, tmp_path):
    """dphi_o^d/dt = 0: psi = 0, so d(delta_hat)/dt = -gamma (eps_1 + eps_2) psi = 0 even with angular errors.

    The errors still decay with their own gain, eps_i(t_n) = eps_i(0) (1 - k_eps h)^n (forward Euler at h).
    The excited run from the same d_hat(0) has moved by more than 0.2 m in the same 9 s.
    """
    eps0 = (0.05, -0.03)
    run = _short_cosim(fmu_dir, tmp_path / "oracle", task__excitation_amplitude_rad_per_s=0.0,
                       task__initial_angle_estimates_rad=list(eps0))
    d_hat = run.columns[column(CTRL, "eh_dhat")]
    assert run.summary["status"] == "completed"
    assert np.all(d_hat == 0.7)
    k_eps, h = _params()["controller"]["gains"]["k_eps_per_s"], _params()["simulation"]["sample_time_s"]
    n = np.arange(run.columns["time"].size)
    for i in (1, 2):
        np.testing.assert_allclose(run.columns[column(CTRL, f"eh_eps{i}")], eps0[i - 1] * (1 - k_eps[i - 1] * h) ** n,
                                   rtol=1e-9, atol=1e-15)
    # force sensing with the squeeze: the grasp stays in equilibrium and d_hat stays put as well
    run = _short_cosim(fmu_dir, tmp_path / "force", sensing__mode="force", task__excitation_amplitude_rad_per_s=0.0)
    assert np.all(run.columns[column(CTRL, "eh_dhat")] == 0.7)
    excited, _, _ = runs[("oracle", 0.7)]
    assert abs(_at(excited, column(CTRL, "eh_dhat"), SHORT_S) - 0.7) > 0.2


# ---------------------------------------------------------------------------------------------
# Exchange order, algorithm, interfaces

def test_jacobi_reproduces_the_in_process_order_and_gauss_seidel_does_not(runs, fmu_dir, tmp_path):
    """Per step the reference gives the object the positions at t_k, reads the forces, runs the controller,
    sets the plant's reference and gives the object the plant's feedthrough velocity before all step.
    The master resolves exactly that chain at each communication point (the graph is acyclic), and
    Jacobi steps every FMU from those values. Gauss-Seidel hands on end-of-step values computed with
    stale inputs, a one-step error that is visible in d_hat."""
    run, _, _ = runs[("oracle", 0.7)]
    assert run.summary["algorithm"] == "jacobi"
    delays = {d["connection"]: d["delay_steps"] for d in run.summary["delays"]}
    assert all(v == 1 for v in delays.values())  # every FMU steps from the values at t_k
    gs = _short_cosim(fmu_dir, tmp_path, "gauss-seidel")
    ref = _in_process("oracle", 0.7, SHORT_S)
    d_gs = np.max(np.abs(gs.columns[column(CTRL, "eh_dhat")] - ref.series[column(CTRL, "eh_dhat")]))
    d_hat_ref = ref.series[column(CTRL, "eh_dhat")]
    d_jacobi = np.max(np.abs(run.columns[column(CTRL, "eh_dhat")][:ref.time_s.size] - d_hat_ref))
    assert d_jacobi <= IN_PROCESS_TOL_M < 1e-5 < d_gs


def test_velocity_lag_runs_without_a_loop_and_matches_in_process(fmu_dir, tmp_path):
    """tau_v > 0: EH_Plant still declares eh_v <- eh_vr (FMI 2.0 has no parameter-dependent structure);
    it creates no algebraic loop, and the run matches the in-process reference with the same lag."""
    run = _short_cosim(fmu_dir, tmp_path, effectors__velocity_lag_s=0.05)
    assert run.summary["status"] == "completed" and run.summary["algebraic_loops"] == []
    _assert_matches_in_process(run, _in_process("oracle", 0.7, SHORT_S, effectors__velocity_lag_s=0.05))


def test_fmus_declare_their_true_direct_feedthrough(fmu_dir):
    from fmpy import read_model_description

    from fmus.build import check_fmu

    def deps(name):
        md = read_model_description(str(fmu_dir / f"{name}.fmu"))
        return {u.variable.name: sorted(d.name for d in (u.dependencies or [])) for u in md.outputs}

    plant, obj, ctrl = deps("EH_Plant"), deps("EH_Object"), deps("EH_Ctrl")
    assert plant["eh_x1_x"] == [] and plant["eh_v1_x"] == ["eh_vr1_x"] and plant["eh_v2_y"] == ["eh_vr2_y"]
    assert obj["eh_f1_x"] == ["eh_x1_x", "eh_x1_y"] and obj["eh_f2_y"] == ["eh_x2_x", "eh_x2_y"]
    assert obj["eh_phio"] == [] and not any(d.startswith("eh_v") for ds in obj.values() for d in ds)
    assert ctrl["eh_vr1_x"] == ["eh_f1_x", "eh_f1_y"] and ctrl["eh_vr2_y"] == ["eh_f2_x", "eh_f2_y"]
    sensing = sorted(["eh_phio", "eh_f1_x", "eh_f1_y", "eh_f2_x", "eh_f2_y"])
    assert ctrl["eh_eps1"] == sensing and ctrl["eh_psi"] == sensing
    assert ctrl["eh_dhat"] == [] and ctrl["eh_delta_hat"] == [] and ctrl["eh_phihat2"] == []
    for name in ("EH_Plant", "EH_Object", "EH_Ctrl"):
        assert check_fmu(fmu_dir / f"{name}.fmu") == []


def test_ssp_binds_every_parameter_from_the_toml(fmu_dir, tmp_path):
    from fmpy import read_model_description

    from master.ssp import read_ssp

    params = _params(sensing__mode="force", task__initial_length_m=0.2)
    spec = read_ssp(export_uncertain_length_ssp(params, tmp_path / "eh.ssp", fmu_dir))
    try:
        assert spec.step_size == pytest.approx(0.009)
        for comp in spec.components:
            assert comp.step_size is None  # each steps at the base step (no osp:StepSizeHint needed)
            md = read_model_description(str(comp.fmu_path))
            declared = {v.name for v in md.modelVariables if v.causality == "parameter"}
            bound = {p.name: p.value for p in comp.parameters}
            assert declared == set(bound), comp.name
        ctrl = {p.name: p.value for p in spec.component(CTRL).parameters}
        obj = {p.name: p.value for p in spec.component(OBJECT).parameters}
        plant = {p.name: p.value for p in spec.component(PLANT).parameters}
        # a choice travels as the Integer the FMU documents (sensing_mode: 1 = oracle, 2 = force)
        assert ctrl["sensing_mode"] == 2 and ctrl["initial_length_m"] == 0.2
        assert ctrl["squeeze_force_N"] == 5.0            # the chosen mode's squeeze (sensing.force.squeeze_force_N)
        assert ctrl["gamma_per_rad_m2"] == 200.0
        assert obj["internal_step_s"] == 0.0005 and obj["length_m"] == 0.48
        assert obj["inertia_kg_m2"] == pytest.approx(2.0 * 0.48 ** 2 / 12, rel=1e-15)   # the slender-rod rule
        # the end effectors start squeezed inwards by F_sq / k_g = 1 mm on each side
        assert plant["start1_m[1]"] == pytest.approx(-0.24 + 0.001) and plant["start2_m[1]"] == pytest.approx(0.239)
    finally:
        spec.cleanup()


def test_run_files_summary_and_plots(runs, tmp_path):
    run, out, _ = runs[("oracle", 0.7)]
    saved = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    for key in ("scenario", "true_length_m", "initial_length_m", "length_estimate_final_m", "length_estimate_at_s",
                "max_angle_error_deg", "max_internal_force_n", "wall_time_s", "sensing", "real_time_factor"):
        assert key in saved, key
    assert saved["scenario"] == "uncertain-length" and saved["status"] == "completed"
    assert set(saved["length_estimate_at_s"]) == {"10", "20", "40", "60"}
    assert saved["length_estimate_at_s"]["20"] == pytest.approx(_at(run, column(CTRL, "eh_dhat"), 20.0))
    assert saved["plots"] == list(FIGURES)
    for name in FIGURES:
        assert (out / name).stat().st_size > 10_000
    overlay = plot_length_overlay([r[1] for r in runs.values()], tmp_path / "overlay.png")
    assert overlay.stat().st_size > 10_000
    with pytest.raises(ValueError, match="summary.json"):
        plot_length_overlay([tmp_path], tmp_path / "none.png")


def test_the_figures_of_every_run_fit_their_fixed_margins(runs, tmp_path, monkeypatch):
    """The run figures are placed at fixed margins (plotting.place_panels), not measured by tight_layout: for both
    sensing modes from both initial lengths no text leaves a figure nor runs into its title."""
    drawn = []
    save = ul_plots._save
    monkeypatch.setattr(ul_plots, "_save", lambda fig, path: (drawn.append(fig), save(fig, path))[1])
    for (mode, d0), (run, _, params) in runs.items():
        drawn.clear()
        ul_plots.plot_uncertain_length_run(tmp_path / f"{mode}_{d0}", params, run.columns)
        assert len(drawn) == len(FIGURES)
        for name, fig in zip(FIGURES, drawn):
            assert_laid_out(fig, f"{mode}, d_hat(0) = {d0}: {name}")


# ---------------------------------------------------------------------------------------------
# Bad input: a clear error before time zero, naming the parameter, never a NaN run

@pytest.mark.parametrize("length", ["0", "-0.3"])
def test_cli_rejects_nonpositive_initial_length(fmu_dir, tmp_path, capsys, length):
    out = tmp_path / "run"
    rc = cli_main(["run", "uncertain-length", f"--initial-length={length}", "--out", str(out),
                   "--fmu-dir", str(fmu_dir)])
    err = capsys.readouterr().err
    assert rc != 0
    assert "task.initial_length_m" in err and "> 0" in err
    assert not (out / "results.csv").exists()


def test_cli_rejects_force_sensing_without_squeeze(fmu_dir, tmp_path, capsys):
    out = tmp_path / "run"
    rc = cli_main(["run", "uncertain-length", "--sensing", "force", "--set", "sensing.force.squeeze_force_N=0",
                   "--out", str(out), "--fmu-dir", str(fmu_dir)])
    err = capsys.readouterr().err
    assert rc != 0
    assert "sensing.force.squeeze_force_N" in err and "squeeze > 0" in err
    assert not (out / "results.csv").exists()
    rc = cli_main(["export-ssp", "uncertain-length", str(tmp_path / "bad.ssp"), "--sensing", "force",
                   "--set", "sensing.force.squeeze_force_N=0", "--fmu-dir", str(fmu_dir)])
    assert rc != 0 and "sensing.force.squeeze_force_N" in capsys.readouterr().err
    assert not (tmp_path / "bad.ssp").exists()


def test_fmu_rejects_force_sensing_without_squeeze_at_initialization(fmu_dir, tmp_path):
    """Without our pre-check (an SSP run with an overridden parameter) the EH_Ctrl FMU itself refuses to
    initialize, and the master's error carries the FMU's message."""
    ssp = export_uncertain_length_ssp(_params(sensing__mode="force"), tmp_path / "eh.ssp", fmu_dir, SHORT_S)
    with pytest.raises(MasterError, match="squeeze_force_N = 0.0 must be > 0"):
        run_system(ssp, tmp_path / "run", algorithm="jacobi", progress=False,
                   parameter_overrides={f"{CTRL}.squeeze_force_N": 0.0})
    rows = (tmp_path / "run" / "results.csv")
    assert not rows.exists() or len(rows.read_text(encoding="utf-8").splitlines()) <= 1
