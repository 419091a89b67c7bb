"""One system file, every engine (issue 16): OMSimulator, ecos, libcosim and our master run our SSP exports
unchanged and agree with each other and with the monolithic references.

What each engine computes, and the reference it is held against (full 13.005 s circle, both gain sets where
they are stable; measured figures in docs/importing.md):

* engines that resolve direct feedthrough at communication points -- our master (``resolve``) and OMSimulator --
  compute, on the single-rate export, the system of the resolved reference; on the container export too;
* engines that read outputs only after ``doStep`` -- libcosim, ecos, our master ``--feedthrough delay`` -- act
  one base step (1 ms) late on the single-rate export: the reference with ``--feedthrough delay --rate
  uniform`` computes exactly that; on the container export (every component at 9 ms) they act one sample
  late (the reference with ``--feedthrough delay``), which only the G-robust gains survive;
* between engines of one semantics the recorded values agree to round-off (OMSimulator's CSV has 12 digits):
  OMSimulator = our master resolving, libcosim = our master delaying; ecos hands on what libcosim does but
  records a direct-feedthrough output after re-setting the inputs, so its outputs without direct feedthrough
  (the plants', the object's) equal our delaying master's;
* uncertain-length: d_hat(60 s) within 2 mm of the true 0.48 m in each engine (libcosim: tests/test_libcosim.py).

Tolerances are a few times the measured agreement (the 1 ms plant-contact exchange against the reference's
exact coupling), tight enough that each run is farther than them from the other semantics' reference (the
1 ms delay moves the tool tips by 0.2-0.3 mm RMS). The long runs start together in the background (two at a
time, each engine in its own process) and are collected by the tests that need them.
"""
from __future__ import annotations

import re
import subprocess
import sys
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Callable

import numpy as np
import pytest
from fmpy import read_model_description

from coopfmu.ecos_run import run_ecos
from coopfmu.libcosim_run import run_libcosim
from coopfmu.omsimulator_run import run_omsimulator
from coopfmu.results import read_csv
from coopfmu.scenarios import get_scenario
from coopfmu.scenarios.circle.mechanics import member_columns
from foundation.params import load
from foundation.signals import circle as sig
from master import write_ssp

FULL_STOP_S = 13.005
LOSS_STOP_S = 6.003           # past the loss of contact of the G-nominal gains under a one-sample delay (~4.9 s)
UL_STOP_S = 60.003
ROBOTS = ("A465", "A255")
#: (force RMS [N], tool-tip RMS [m]) from the reference; measured: uniform resolved 5.5e-4 N / 0.015 mm,
#: uniform one base step late 1.8e-3 N / 0.015 mm, container resolved 1.7e-3 N / 0.015 mm, container one sample
#: late (G-robust) 0.048 N / 0.060 mm (the lightly damped ~10 Hz force mode, docs/libcosim.md)
UNIFORM_RESOLVED_TOL = (1.5e-3, 3e-5)
UNIFORM_DELAYED_TOL = (3e-3, 3e-5)
CONTAINER_RESOLVED_TOL = (3e-3, 3e-5)
CONTAINER_DELAYED_TOL = (0.05, 1e-4)
OTHER_SEMANTICS_M = 1e-4      # tool-tip RMS of a run from the reference of the other semantics is above this
ENGINE_RTOL = 1e-9            # |a - b| <= ENGINE_RTOL (1 + |b|) between engines of one semantics (measured 1e-11)
LOSS_TIME_TOL_S = 0.1
UL_TOL_M = 2e-3

EXPORTS = {
    "uniform": ("circle", ["rate=uniform"]),
    "uniform_robust": ("circle", ["rate=uniform", "gains=robust"]),
    "container": ("circle", ["mechanics=container"]),
    "container_robust": ("circle", ["mechanics=container", "gains=robust"]),
    "multi": ("circle", []),
    "uncertain_length": ("uncertain-length", ["rate=uniform", "initial-length=0.7"]),
}
#: the references, as overrides of circle_reference (conftest.py)
RESOLVED = {"": [], "_robust": ["controller.gains=robust"]}
BASE_STEP_LATE = {g: o + ["cosimulation.feedthrough=delay", "cosimulation.rate=uniform"] for g, o in RESOLVED.items()}
SAMPLE_LATE = {g: o + ["cosimulation.feedthrough=delay"] for g, o in RESOLVED.items()}


@pytest.fixture(scope="module")
def exports(own_fmu_dir, tmp_path_factory) -> dict[str, Path]:
    fmu_dir = own_fmu_dir
    out = tmp_path_factory.mktemp("engine_exports")
    paths = {}
    for name, (scenario, options) in EXPORTS.items():
        sc = get_scenario(scenario)
        paths[name] = write_ssp(out / f"{name}.ssp", sc.system(sc.load_params(options), fmu_dir))
    return paths


def _our_master(ssp: Path, out: Path, stop: float, feedthrough: str) -> dict[str, np.ndarray]:
    """``coopfmu run SSP`` in a process of its own (pythonfmu FMUs share one interpreter per process)."""
    proc = subprocess.run([sys.executable, "-m", "coopfmu", "run", str(ssp), "--out", str(out), "--stop-time",
                           repr(stop), "--feedthrough", feedthrough], capture_output=True, text=True,
                          encoding="utf-8", timeout=1800)
    assert proc.returncode == 0, f"coopfmu run {ssp} failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-3000:]}"
    return read_csv(out / "results.csv")


@pytest.fixture(scope="module")
def runs(exports, omsimulator, tmp_path_factory) -> dict[tuple[str, str], Future]:
    """``{(engine, export): future of the recorded columns}`` (container ports under the member names)."""
    out = tmp_path_factory.mktemp("engine_runs")
    engines: dict[str, Callable[[Path, Path, float], dict]] = {
        "omsimulator": lambda ssp, d, stop: run_omsimulator(ssp, d, stop, 1800, omsimulator).columns,
        "ecos": lambda ssp, d, stop: run_ecos(ssp, d, stop, 1800).columns,
        "libcosim": lambda ssp, d, stop: run_libcosim(ssp, d, stop, 1800).columns,
        "master": lambda ssp, d, stop: _our_master(ssp, d, stop, "resolve"),
        "master_delay": lambda ssp, d, stop: _our_master(ssp, d, stop, "delay"),
    }
    plan = [(engine, export, FULL_STOP_S) for export in ("uniform", "uniform_robust")
            for engine in ("omsimulator", "libcosim", "ecos", "master", "master_delay")]
    plan += [("omsimulator", "container", FULL_STOP_S), ("omsimulator", "container_robust", FULL_STOP_S),
             ("ecos", "container_robust", FULL_STOP_S), ("ecos", "container", LOSS_STOP_S)]
    plan += [(engine, "uncertain_length", UL_STOP_S) for engine in ("omsimulator", "ecos", "master")]
    pool = ThreadPoolExecutor(max_workers=2)

    def run(engine: str, export: str, stop: float) -> dict[str, np.ndarray]:
        return member_columns(engines[engine](exports[export], out / f"{engine}_{export}", stop))

    futures = {(engine, export): pool.submit(run, engine, export, stop) for engine, export, stop in plan}
    yield futures
    pool.shutdown(wait=True, cancel_futures=True)


def _rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(a))))


def _lambda(i: int) -> str:
    return sig.column(sig.CONTACT_COMPONENT, sig.contact_port(i, "lambda"))


def _at_samples(run: dict[str, np.ndarray], reference: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The rows of ``run`` (every 1 ms on the single-rate export) at the reference's 9 ms samples."""
    index = np.searchsorted(run["time"], reference["time"] - 1e-9)
    assert index[-1] < run["time"].size, "the run ends before the reference"
    picked = {k: v[index] for k, v in run.items()}
    assert np.allclose(picked["time"], reference["time"], rtol=0, atol=1e-9)
    return picked


def _deviation(run: dict[str, np.ndarray], reference: dict[str, np.ndarray]) -> list[tuple[float, float]]:
    """Per robot (normal-force RMS difference [N], tool-tip position RMS difference [m]) from ``reference``."""
    run = _at_samples(run, reference)
    out = []
    for i, robot in enumerate(ROBOTS, start=1):
        tip = [sig.column(sig.plant_component(robot), v) for v in sig.axes("ee")]
        out.append((_rms(run[_lambda(i)] - reference[_lambda(i)]),
                    _rms(np.linalg.norm(np.column_stack([run[n] - reference[n] for n in tip]), axis=1))))
    return out


def _assert_agrees(run, reference, tolerance, what: str) -> None:
    force_tol, tip_tol = tolerance
    for robot, (force, tip) in zip(ROBOTS, _deviation(run, reference)):
        assert force <= force_tol and tip <= tip_tol, f"{what}, {robot}: {force:.3g} N, {tip * 1e3:.3g} mm"


def _assert_grasp_kept(columns, what: str) -> None:
    for i in (1, 2):
        assert columns[_lambda(i)].min() > 0.0, f"{what}: contact {i} opened"
        assert columns[sig.column(sig.CONTACT_COMPONENT, sig.contact_port(i, "slip"))].max() == 0.0, \
            f"{what}: contact {i} slipped"


def _assert_same(a: dict[str, np.ndarray], b: dict[str, np.ndarray], names, what: str, first_row: int = 0) -> None:
    names = list(names)
    assert names and a["time"].shape == b["time"].shape, what
    worst = max((float(np.max(np.abs(a[k][first_row:] - b[k][first_row:]) / (1.0 + np.abs(b[k][first_row:])))), k)
                for k in names)
    assert worst[0] <= ENGINE_RTOL, f"{what}: {worst}"


def _gains(export: str) -> str:
    return "_robust" if export.endswith("_robust") else ""


# ---------------------------------------------------------------------------------------------------------------
# the single-rate export
# ---------------------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("export", ["uniform", "uniform_robust"])
@pytest.mark.parametrize("engine", ["master", "omsimulator"])
def test_resolving_engines_compute_the_reference_on_the_single_rate_export(runs, circle_reference, engine, export):
    run = runs[(engine, export)].result()
    _assert_grasp_kept(run, f"{engine} on {export}")
    _assert_agrees(run, circle_reference(RESOLVED[_gains(export)]).series, UNIFORM_RESOLVED_TOL, f"{engine}, {export}")
    late = _deviation(run, circle_reference(BASE_STEP_LATE[_gains(export)]).series)
    assert min(tip for _, tip in late) > OTHER_SEMANTICS_M, late  # the test tells the semantics apart


@pytest.mark.parametrize("export", ["uniform", "uniform_robust"])
@pytest.mark.parametrize("engine", ["master_delay", "libcosim", "ecos"])
def test_read_after_step_engines_act_one_base_step_late_on_the_single_rate_export(runs, circle_reference, engine,
                                                                                   export):
    """Both gain sets keep the grasp with the command 1 ms late (G-nominal too, unlike with a 9 ms delay)."""
    run = runs[(engine, export)].result()
    _assert_grasp_kept(run, f"{engine} on {export}")
    _assert_agrees(run, circle_reference(BASE_STEP_LATE[_gains(export)]).series, UNIFORM_DELAYED_TOL,
                   f"{engine}, {export}")
    resolved = _deviation(run, circle_reference(RESOLVED[_gains(export)]).series)
    assert min(tip for _, tip in resolved) > OTHER_SEMANTICS_M, resolved


@pytest.mark.parametrize("export", ["uniform", "uniform_robust"])
def test_engines_of_one_semantics_compute_the_same_numbers(runs, export):
    master, omsimulator = runs[("master", export)].result(), runs[("omsimulator", export)].result()
    outputs = [k for k in master if k != "time"]
    # OMSimulator's start row shows feedthrough outputs before its initial exchange: compared from the next row
    _assert_same(omsimulator, master, outputs, f"OMSimulator vs our master (resolve), {export}", first_row=1)
    delayed = runs[("master_delay", export)].result()
    _assert_same(runs[("libcosim", export)].result(), delayed, outputs, f"libcosim vs our master (delay), {export}")
    state_only = [k for k in outputs if k.startswith("plant_") or ".obj_" in k]
    _assert_same(runs[("ecos", export)].result(), delayed, state_only, f"ecos vs our master (delay), {export}")


def test_the_single_rate_export_is_the_multi_rate_system_for_a_resolving_master(exports, tmp_path):
    """The sampled blocks keep their 9 ms clock at 1 ms steps: the same numbers at every 9 ms sample."""
    stop = 0.504
    multi = _our_master(exports["multi"], tmp_path / "multi", stop, "resolve")
    recorded = _our_master(exports["uniform"], tmp_path / "uniform", stop, "resolve")
    _assert_same(_at_samples(recorded, multi), multi, [k for k in multi if k != "time"], "uniform vs multi-rate export")
    # the figures of spec §6 count the controllers' samples, also from a run recorded every 1 ms
    sc = get_scenario("circle")
    params = sc.load_params([])
    by_rate = [sc.figures(sc.summarize(params, run)) for run in (recorded, multi)]
    assert by_rate[0].keys() == by_rate[1].keys() and by_rate[0]
    assert all(abs(by_rate[0][k] - by_rate[1][k]) <= 1e-9 * (1 + abs(by_rate[1][k])) for k in by_rate[1]), by_rate


# ---------------------------------------------------------------------------------------------------------------
# the container export (every component at 9 ms)
# ---------------------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("export", ["container", "container_robust"])
def test_omsimulator_computes_the_reference_on_the_container_export(runs, circle_reference, export):
    run = runs[("omsimulator", export)].result()
    _assert_grasp_kept(run, f"OMSimulator on {export}")
    _assert_agrees(run, circle_reference(RESOLVED[_gains(export)]).series, CONTAINER_RESOLVED_TOL, export)


def test_ecos_on_the_container_export_acts_one_sample_late(runs, circle_reference):
    """G-robust keeps the grasp and follows the one-sample-late reference; G-nominal loses the contact within
    0.1 s of that reference (spec §5.7)."""
    robust = runs[("ecos", "container_robust")].result()
    _assert_grasp_kept(robust, "ecos on the container export, G-robust")
    _assert_agrees(robust, circle_reference(SAMPLE_LATE["_robust"]).series, CONTAINER_DELAYED_TOL, "ecos, G-robust")
    nominal = runs[("ecos", "container")].result()
    reference = circle_reference(SAMPLE_LATE[""], LOSS_STOP_S).series

    def loss_time(columns) -> float:
        lost = (columns[_lambda(1)] <= 0.0) | (columns[_lambda(2)] <= 0.0)
        assert lost.any(), "the contact never opened"
        return float(columns["time"][np.argmax(lost)])

    assert abs(loss_time(nominal) - loss_time(reference)) <= LOSS_TIME_TOL_S


# ---------------------------------------------------------------------------------------------------------------
# the second scenario
# ---------------------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("engine", ["master", "omsimulator", "ecos"])
def test_uncertain_length_estimate_converges_in_every_engine(runs, engine):
    """Spec §7.6 / §9.2: from d_hat(0) = 0.7 m the estimate reaches the true 0.48 m within 2 mm by 60 s."""
    run = runs[(engine, "uncertain_length")].result()
    d_hat = run["eh_ctrl.eh_dhat"]
    assert d_hat[0] == pytest.approx(0.7, abs=1e-9)
    assert run["time"][-1] == pytest.approx(UL_STOP_S, abs=1e-9)
    assert abs(d_hat[-1] - load("uncertain_length")["object"]["true_length_m"]) <= UL_TOL_M


# ---------------------------------------------------------------------------------------------------------------
# a missing engine is a clear error
# ---------------------------------------------------------------------------------------------------------------

def test_a_missing_omsimulator_is_a_clear_error(tmp_path, monkeypatch):
    from coopfmu.omsimulator_run import OMSIMULATOR_ENV, OmsimulatorError, unpack_omsimulator

    monkeypatch.delenv(OMSIMULATOR_ENV, raising=False)
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(OmsimulatorError, match="no OMSimulator executable.*tools/omsimulator"):
        run_omsimulator(tmp_path / "system.ssp", tmp_path / "out", executable=tmp_path / "OMSimulator")
    with pytest.raises(OmsimulatorError, match="missing.tar.xz is missing"):
        unpack_omsimulator(tmp_path / "missing.tar.xz", tmp_path / "cache")


def test_omsimulator_refuses_the_multi_rate_export_naming_why(exports, omsimulator, tmp_path):
    """OMSimulator gives every component one step and rejects the component annotations that carry the
    multi-rate steps: the runner fails with OMSimulator's reason (use --rate uniform or --mechanics container)."""
    from coopfmu.omsimulator_run import OmsimulatorError

    with pytest.raises(OmsimulatorError, match='Unexpected tag "ssd:Annotations"'):
        run_omsimulator(exports["multi"], tmp_path / "oms", 0.018, 300, omsimulator)


# ---------------------------------------------------------------------------------------------------------------
# every runner owns its output folder (issue 17's rules, as coopfmu run)
# ---------------------------------------------------------------------------------------------------------------

RUNNER_MODULES = {"omsimulator": "coopfmu.omsimulator_run", "ecos": "coopfmu.ecos_run",
                  "libcosim": "coopfmu.libcosim_run"}


def _runner(engine: str, ssp: Path, omsimulator: Path) -> Callable[..., object]:
    return {"omsimulator": lambda out, overwrite=False: run_omsimulator(ssp, out, 0.018, 300, omsimulator,
                                                                         overwrite=overwrite),
            "ecos": lambda out, overwrite=False: run_ecos(ssp, out, 0.018, 300, overwrite=overwrite),
            "libcosim": lambda out, overwrite=False: run_libcosim(ssp, out, 0.018, 300, overwrite=overwrite)}[engine]


@pytest.mark.parametrize("engine", list(RUNNER_MODULES))
def test_each_engine_runner_owns_its_run_folder(exports, omsimulator, tmp_path, engine):
    """``--out`` is new or empty, or a previous run's with ``--overwrite``, which removes that run's files (all
    recorded in the folder's run record, the engine's own ones too) and nothing else; a refused folder is left
    as it was, and never read back as this run's results; a folder holding a file no run wrote is refused."""
    from coopfmu.engines import EngineError
    from master.run_folder import MANIFEST, OutputFolderError

    run, out = _runner(engine, exports["uniform"], omsimulator), tmp_path / "run"
    first = run(out)
    assert first.summary["status"] == "completed" and len(first.columns["time"]) == 19   # t0 and 18 steps of 1 ms
    recorded = (out / MANIFEST).read_text(encoding="utf-8").splitlines()[2:]
    assert sorted(recorded) == sorted(set(p.name for p in out.iterdir()) - {MANIFEST}), recorded
    written = (out / "results.csv").read_bytes()
    with pytest.raises((OutputFolderError, EngineError), match=r"holds a previous .* run .*--overwrite"):
        run(out)
    assert (out / "results.csv").read_bytes() == written
    (out / "results.csv").write_text("a damaged file of the previous run\n", encoding="utf-8")
    assert run(out, overwrite=True).summary["status"] == "completed"
    assert (out / "results.csv").read_bytes() == written          # rewritten: the engine is deterministic
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine\n", encoding="utf-8")
    with pytest.raises((OutputFolderError, EngineError), match=r"\(notes.txt\) and no coopfmu run wrote it"):
        run(foreign, overwrite=True)
    assert [p.name for p in foreign.iterdir()] == ["notes.txt"]


@pytest.mark.parametrize("module", list(RUNNER_MODULES.values()))
@pytest.mark.parametrize("argv, message", [(["--out", ""], "--out: expected a folder, got an empty path"),
                                           (["--out", "x", "--stop-time", "-1"],
                                            "--stop-time: must be a finite number > 0, got '-1'")])
def test_each_engine_runner_checks_its_options_naming_them(exports, tmp_path, module, argv, message):
    proc = subprocess.run([sys.executable, "-m", module, str(exports["uniform"]), *argv], capture_output=True,
                          text=True, encoding="utf-8", timeout=120, cwd=tmp_path)
    assert proc.returncode == 2 and message in proc.stderr, proc.stderr
    assert list(tmp_path.iterdir()) == []

# ---------------------------------------------------------------------------------------------------------------
# a block that raises
# ---------------------------------------------------------------------------------------------------------------

#: a contact stiffness the plants' fixed 1 ms RK4 step cannot integrate: the object's contact mode,
#: sqrt(k / m) = sqrt(1e9 / 0.4) = 5e4 rad/s, times the step is 50, far beyond RK4's stability limit of ~2.8, so
#: the tool-tip force grows without bound and a plant's state becomes non-finite within a few steps
UNSTABLE_STIFFNESS = "object.normal_stiffness_N_per_m=1e9"
RAISE_STOP_S = 0.05
_BLOCK_ERROR = re.compile(r"\[fmi2Error\] (plant_A465|plant_A255)/(\w+): fmi2DoStep at t = ([0-9.e+-]+) s: "
                          r"FloatingPointError: plant robot [12]: state became non-finite")


def test_a_block_that_raises_in_omsimulator_is_reported_with_its_message_and_category(own_fmu_dir, omsimulator,
                                                                                    tmp_path):
    """A Python exception in a block's step is fmi2Error from our binary, logged in a category the FMU declares
    (pythonfmu's binary logged it with a NULL category, on which OMSimulator aborts the whole process):
    OMSimulator shows the block's message, ends the run at that step and exits normally; our runner fails with
    that message and keeps the rows up to the failure."""
    from coopfmu.omsimulator_run import OmsimulatorError

    sc = get_scenario("circle")
    system = sc.system(sc.load_params(["rate=uniform", UNSTABLE_STIFFNESS]), own_fmu_dir)
    ssp = write_ssp(tmp_path / "unstable.ssp", system)
    work = tmp_path / "oms"
    work.mkdir()
    proc = subprocess.run([str(omsimulator), str(ssp), "--mode=cs", f"--stopTime={RAISE_STOP_S!r}",
                           f"--resultFile={work / 'out.csv'}", f"--tempDir={work}", f"--workingDir={work}"],
                          capture_output=True, text=True, encoding="utf-8", errors="replace", timeout=600, cwd=work)
    log = proc.stdout + proc.stderr
    assert proc.returncode == 0, f"OMSimulator did not end normally ({proc.returncode}):\n{log[-3000:]}"
    found = _BLOCK_ERROR.search(log)
    assert found, f"OMSimulator did not report the block's exception:\n{log[-3000:]}"
    category, failed_at_s = found.group(2), float(found.group(3))
    declared = [c.name for c in read_model_description(str(own_fmu_dir / "CoopfmuPlant.fmu")).logCategories]
    assert category == "logStatusError" and category in declared, (category, declared)
    assert 0.0 < failed_at_s < RAISE_STOP_S, "the run should fail in its first steps"
    times = read_csv(work / "out.csv")["time"]
    # it ends the run at the failing step (and writes one row more at the stop time: the failed step's values)
    assert times[-2] == pytest.approx(failed_at_s, abs=1e-9) and times[-1] == pytest.approx(RAISE_STOP_S), times

    with pytest.raises(OmsimulatorError, match=r"FloatingPointError: plant robot [12]: state became non-finite"):
        run_omsimulator(ssp, tmp_path / "run", RAISE_STOP_S, 600, omsimulator)
    recorded = read_csv(tmp_path / "run" / "results.csv")["time"]
    base_step_s = system.step_size
    # every 1 ms row before the failing step, none from it (OMSimulator's rows there hold the failed step's values)
    assert np.allclose(recorded, np.arange(len(recorded)) * base_step_s, rtol=0, atol=1e-12), recorded
    assert recorded[-1] == pytest.approx(failed_at_s - base_step_s, abs=1e-9), (recorded, failed_at_s)
