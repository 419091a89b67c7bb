"""Other masters run our systems (issue 10): libcosim against our master, the delay-safe gains, the mechanics as
one container FMU.

Cross-checks between engines and against the monolithic reference, never values copied from a run:

* libcosim reads outputs only after doStep; our master with ``--feedthrough delay`` must compute the same
  system to round-off (1e-9 on every recorded output; measured 5e-12), on the seven-component export and on
  the container export.
* The reference with ``cosimulation.feedthrough = delay`` is that system's ground truth (plant-contact
  coupling exact): libcosim with the G-robust gains stays within the co-simulation tolerance of it (0.05 N
  force RMS, 0.1 mm tool-tip RMS; measured 0.048 N / 0.06 mm, the hundredths being the 1 ms plant-contact
  exchange amplified by the lightly damped ~10 Hz force mode a one-sample delay leaves, docs/libcosim.md),
  and with the G-nominal gains both lose the contact within 0.1 s of each other (spec §5.7: a one-sample
  actuation delay destabilizes G-nominal).
* The container export (every component at 9 ms, 1 ms inside the container) is as accurate as the
  seven-component one for our master, and keeps the §9.2 ordering.

libcosim runs its FMUs in its own process (pythonfmu FMUs share one interpreter); the long libcosim runs are
started in the background at the start of the module and collected by the tests that need them.
"""
from __future__ import annotations

import json
import subprocess
import sys
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from coopfmu.libcosim_run import libcosim_missing_reason, run_libcosim
from coopfmu.results import read_csv
from coopfmu.scenarios import get_scenario
from coopfmu.scenarios.circle.mechanics import MECHANICS_COMPONENT, member_columns
from foundation.signals import circle as sig
from master import run_system, write_ssp
from coopfmu.container import fmucontainer_missing_reason


def test_libcosim_and_fmucontainer_are_installed():
    """Both are installed with the project (fmu-manipulation-toolbox) and its test extra (libcosimpy): where
    one is missing these tests fail, naming it -- they used to be skipped, and with them the only check that
    caught a master ignoring --feedthrough delay."""
    assert libcosim_missing_reason() is None, libcosim_missing_reason()
    assert fmucontainer_missing_reason() is None, fmucontainer_missing_reason()


CROSS_ENGINE_TOL = 1e-9          # libcosim against our master with delayed feedthrough, every output
FORCE_RMS_TOL_N = 0.05           # co-simulation against the reference (tests/test_circle_cosim.py)
POSITION_RMS_TOL_M = 1e-4
LOSS_TIME_TOL_S = 0.1
SHORT_STOP_S = 0.504             # 56 samples of 9 ms
LOSS_STOP_S = 6.003              # past the loss of contact of the G-nominal gains under delay (~4.9 s)
FULL_STOP_S = 13.005
ROBOTS = ("A465", "A255")


def _export(fmu_dir: Path, out: Path, scenario: str, overrides: list[str]) -> Path:
    sc = get_scenario(scenario)
    return write_ssp(out, sc.system(sc.load_params(overrides), fmu_dir))


@pytest.fixture(scope="module")
def fmu_dir(built_fmus) -> Path:
    return next(iter(built_fmus.values())).parent


@pytest.fixture(scope="module")
def exports(fmu_dir, tmp_path_factory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("exports")
    return {
        "default": _export(fmu_dir, out / "circle.ssp", "circle", []),
        "container": _export(fmu_dir, out / "circle_container.ssp", "circle", ["mechanics=container"]),
        "robust": _export(fmu_dir, out / "circle_robust.ssp", "circle", ["gains=robust"]),
        "container_robust": _export(fmu_dir, out / "circle_container_robust.ssp", "circle",
                                    ["mechanics=container", "gains=robust"]),
        "uncertain_length": _export(fmu_dir, out / "uncertain_length.ssp", "uncertain-length",
                                    ["initial-length=0.7"]),
    }


@pytest.fixture(scope="module")
def libcosim_runs(exports, tmp_path_factory) -> dict[str, Future]:
    """The long libcosim runs, one after the other in a background thread (one child process at a time)."""
    pool = ThreadPoolExecutor(max_workers=1)
    out = tmp_path_factory.mktemp("libcosim")
    jobs = {"robust": (exports["robust"], FULL_STOP_S),
            "container_robust": (exports["container_robust"], FULL_STOP_S),
            "uncertain_length": (exports["uncertain_length"], 60.003)}
    futures = {name: pool.submit(run_libcosim, ssp, out / name, stop, 900) for name, (ssp, stop) in jobs.items()}
    yield futures
    pool.shutdown(wait=True)


def _rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(a))))


def _lambda(i: int) -> str:
    return sig.column(sig.CONTACT_COMPONENT, sig.contact_port(i, "lambda"))


def _tracking_errors(run: dict, reference: dict, robot: str, i: int) -> tuple[float, float]:
    """(normal-force RMS difference [N], tool-tip position RMS difference [m]) of ``run`` from ``reference``."""
    force = _rms(run[_lambda(i)] - reference[_lambda(i)])
    tip = [sig.column(sig.plant_component(robot), v) for v in sig.axes("ee")]
    position = _rms(np.linalg.norm(np.column_stack([run[n] - reference[n] for n in tip]), axis=1))
    return force, position


def _contact_loss_time_s(columns: dict) -> float | None:
    """First time either normal force is zero (the contact opened), None if it never is."""
    lost = (columns[_lambda(1)] <= 0.0) | (columns[_lambda(2)] <= 0.0)
    return float(columns["time"][np.argmax(lost)]) if lost.any() else None


def _assert_contact_kept(columns: dict, what: str) -> None:
    for i in (1, 2):
        assert columns[_lambda(i)].min() > 0.0, f"{what}: contact {i} opened"
        slip = sig.column(sig.CONTACT_COMPONENT, sig.contact_port(i, "slip"))
        assert columns[slip].max() == 0.0, f"{what}: contact {i} slipped"


# ---------------------------------------------------------------------------------------------------------------
# libcosim = our master with delayed feedthrough
# ---------------------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("export", ["default", "container"])
def test_libcosim_is_our_master_with_delayed_feedthrough(exports, export, tmp_path):
    ssp = exports[export]
    theirs = run_libcosim(ssp, tmp_path / "libcosim", SHORT_STOP_S, 300).columns
    ours = run_system(ssp, tmp_path / "delay", stop_time=SHORT_STOP_S, algorithm="jacobi", feedthrough="delay",
                      progress=False)
    assert list(ours.columns) == list(theirs)
    assert ours.columns["time"].size == round(SHORT_STOP_S / 0.009) + 1
    worst = max((float(np.max(np.abs(ours.columns[k] - theirs[k]))), k) for k in theirs)
    assert worst[0] <= CROSS_ENGINE_TOL, worst
    # the summary and the delay table say what the master did
    assert ours.summary["feedthrough"] == "delay"
    delayed = {row["connection"] for row in ours.summary["delays"] if row["feedthrough_delayed"]}
    component = MECHANICS_COMPONENT if export == "container" else "plant_A465"
    port = "plant_A465__u[1]" if export == "container" else "u[1]"
    assert f"controller_A465.u[1] -> {component}.{port}" in delayed
    # and the check has teeth: resolving the feedthrough is a different system
    resolved = run_system(ssp, None, stop_time=SHORT_STOP_S, algorithm="jacobi", feedthrough="resolve",
                          progress=False)
    assert max(float(np.max(np.abs(resolved.columns[k] - theirs[k]))) for k in theirs) > 1e-3


def test_the_container_holds_the_mechanics_at_9_ms(exports, tmp_path):
    """Five components at 9 ms; the container steps its three members at 1 ms inside and shows the same
    physics as the seven-component system (libcosim on both, the same semantics)."""
    ours = run_system(exports["container"], None, stop_time=0.018, progress=False)
    steps = {name: c["step_size"] for name, c in ours.summary["components"].items()}
    assert sorted(steps) == sorted([MECHANICS_COMPONENT] + [f"{kind}_{r}" for kind in ("observer", "controller")
                                                            for r in ROBOTS])
    assert all(abs(h - 0.009) < 1e-12 for h in steps.values())
    seven = run_libcosim(exports["default"], tmp_path / "seven", SHORT_STOP_S, 300).columns
    five = member_columns(run_libcosim(exports["container"], tmp_path / "five", SHORT_STOP_S, 300).columns)
    assert max(float(np.max(np.abs(five[k] - seven[k]))) for k in seven) <= CROSS_ENGINE_TOL


# ---------------------------------------------------------------------------------------------------------------
# the delayed-semantics reference
# ---------------------------------------------------------------------------------------------------------------

def test_libcosim_with_robust_gains_follows_the_delayed_reference(libcosim_runs, circle_reference):
    run = libcosim_runs["robust"].result().columns
    reference = circle_reference(["controller.gains=robust", "cosimulation.feedthrough=delay"]).series
    assert run["time"][-1] == pytest.approx(FULL_STOP_S, abs=1e-9)
    _assert_contact_kept(run, "libcosim, G-robust")
    for i, robot in enumerate(ROBOTS, start=1):
        force, position = _tracking_errors(run, reference, robot, i)
        assert force <= FORCE_RMS_TOL_N, (robot, force)
        assert position <= POSITION_RMS_TOL_M, (robot, position)


def test_nominal_gains_lose_the_contact_under_delay_in_master_and_reference(exports, circle_reference):
    ours = run_system(exports["default"], None, stop_time=LOSS_STOP_S, algorithm="jacobi", feedthrough="delay",
                      progress=False).columns
    reference = circle_reference(["cosimulation.feedthrough=delay"], LOSS_STOP_S).series
    lost_ours, lost_reference = _contact_loss_time_s(ours), _contact_loss_time_s(reference)
    assert lost_ours is not None and lost_reference is not None, (lost_ours, lost_reference)
    assert abs(lost_ours - lost_reference) <= LOSS_TIME_TOL_S, (lost_ours, lost_reference)
    # the same gains without the delay keep it (the reference the other tests compare with)
    assert _contact_loss_time_s(circle_reference([], LOSS_STOP_S).series) is None


def test_delayed_reference_acts_one_sample_late(circle_reference):
    """The delayed command at t_1 is the law evaluated on the inputs of t_0: before t_i = 1 s the desired
    path is at rest and the force integral is zero at the preload equilibrium, so it equals the resolved
    command at t_0; at t_0 both are the resolved one (initialization resolves the feedthrough)."""
    delayed = circle_reference(["cosimulation.feedthrough=delay"], LOSS_STOP_S).series
    resolved = circle_reference([], LOSS_STOP_S).series
    for robot in ROBOTS:
        u = sig.column(sig.controller_component(robot), "u[2]")
        assert delayed[u][0] == resolved[u][0]
        assert delayed[u][1] == pytest.approx(resolved[u][0], abs=1e-9)
        assert abs(delayed[u][1] - resolved[u][1]) > 1e-4  # resolved u_1 already sees q_1


# ---------------------------------------------------------------------------------------------------------------
# the container export
# ---------------------------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def container_runs(exports, fmu_dir, tmp_path_factory) -> dict[str, dict]:
    """Our master on the container export with the default gains, both controllers, full length."""
    runs = {}
    for controller in ("baseline", "proposed"):
        out = tmp_path_factory.mktemp(f"container_{controller}")
        ssp = _export(fmu_dir, out / "circle.ssp", "circle", ["mechanics=container", f"controller={controller}"])
        result = run_system(ssp, out / "run", progress=False)  # a run's folder holds that run's files only
        sc = get_scenario("circle")
        runs[controller] = {"columns": member_columns(result.columns),
                            "summary": sc.summarize(sc.load_params([f"controller={controller}"]), result.columns)}
    return runs


@pytest.mark.parametrize("controller", ["baseline", "proposed"])
def test_master_on_the_container_export_matches_the_reference(container_runs, circle_reference, controller):
    run = container_runs[controller]["columns"]
    reference = circle_reference([f"controller.variant={controller}"]).series
    assert run["time"].shape == reference["time"].shape
    for i, robot in enumerate(ROBOTS, start=1):
        force, position = _tracking_errors(run, reference, robot, i)
        assert force <= FORCE_RMS_TOL_N, (robot, force)
        assert position <= POSITION_RMS_TOL_M, (robot, position)


def test_container_export_keeps_the_ordering_of_section_9_2(container_runs):
    base, prop = (container_runs[c]["summary"]["robots"] for c in ("baseline", "proposed"))
    for robot in ROBOTS:
        assert prop[robot]["force_index_n"] <= 0.7 * base[robot]["force_index_n"]
        assert 0.95 <= prop[robot]["position_index_m"] / base[robot]["position_index_m"] <= 1.05
        assert prop[robot]["slip_samples"] == 0 and base[robot]["slip_samples"] == 0


def test_libcosim_on_the_container_with_robust_gains_is_stable(libcosim_runs):
    run = member_columns(libcosim_runs["container_robust"].result().columns)
    assert run["time"][-1] == pytest.approx(FULL_STOP_S, abs=1e-9)
    _assert_contact_kept(run, "libcosim, container export, G-robust")


# ---------------------------------------------------------------------------------------------------------------
# the second scenario
# ---------------------------------------------------------------------------------------------------------------

def test_libcosim_runs_the_uncertain_length_export(libcosim_runs):
    """Spec §7.6 / §9.2: from d_hat(0) = 0.7 m the estimate reaches the true 0.48 m within 2 mm by 60 s."""
    params = get_scenario("uncertain-length").load_params()
    run = libcosim_runs["uncertain_length"].result().columns
    d_hat = run["eh_ctrl.eh_dhat"]
    assert d_hat[0] == pytest.approx(0.7, abs=1e-12)
    assert run["time"][-1] == pytest.approx(60.003, abs=1e-9)
    assert abs(d_hat[-1] - params["object"]["true_length_m"]) <= 2e-3


# ---------------------------------------------------------------------------------------------------------------
# bad input: a clear error before time zero, nothing written
# ---------------------------------------------------------------------------------------------------------------

def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "coopfmu", *args], capture_output=True, text=True,
                          encoding="utf-8", timeout=120)


@pytest.mark.parametrize("args, message", [
    (["reference", "circle", "--feedthrough", "later"], "invalid choice: 'later'"),
    (["reference", "circle", "--gains", "fast"], "controller.gains = 'fast' is not one of ['nominal', 'robust']"),
    (["run", "circle", "--gains", "fast"], "controller.gains = 'fast' is not one of ['nominal', 'robust']"),
])
def test_unknown_feedthrough_or_gains_is_refused(tmp_path, args, message):
    out = tmp_path / "out"
    proc = _cli(*args, "--out", str(out), "--stop-time", "0.009")
    assert proc.returncode == 2 and message in proc.stderr, proc.stderr
    assert not out.exists()


def test_container_without_fmucontainer_is_refused_before_anything_is_written(tmp_path, monkeypatch, capsys):
    from coopfmu import cli
    monkeypatch.setitem(sys.modules, "fmu_manipulation_toolbox.container", None)  # import fails as if missing
    target = tmp_path / "circle.ssp"
    code = cli.main(["export-ssp", "circle", str(target), "--mechanics", "container", "--fmu-dir",
                     str(tmp_path / "fmus")])
    err = capsys.readouterr().err
    assert code == 2 and "cosimulation.mechanics = 'container' needs fmucontainer" in err, err
    assert "pip install fmu-manipulation-toolbox" in err
    assert not target.exists() and not (tmp_path / "fmus").exists()


def test_libcosim_summary_names_the_engine(exports, tmp_path):
    run = run_libcosim(exports["default"], tmp_path, 0.018, 300)
    summary = json.loads((tmp_path / "summary.json").read_text(encoding="utf-8"))
    assert summary["engine"] == "libcosim" and summary["status"] == "completed" and summary["steps"] == 2
    assert list(read_csv(tmp_path / "results.csv")) == summary["columns"] == list(run.columns)
