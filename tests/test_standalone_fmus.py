"""Each FMU works on its own in an importing tool, and ships only what it runs (issue 16, items 5 and 6).

An importing tool (FMI Compliance Checker, OMSimulator, ``fmpy.simulate_fmu``) runs an FMU alone over its
``DefaultExperiment`` with every input at its start value and a step of its own choosing: fmpy's default
arguments coarsen the step to 16-144 ms here (more than one 9 ms sample per step for the sampled blocks),
OMSimulator takes the ``DefaultExperiment`` step. Every FMU must complete, with finite values, and the
physics must say what it is: the observer fed a constant encoder reading stays on it; EH_Ctrl, fed no
rotation, is driven out of its physical interval and held on the bound by its projection, which it reports.
"""
from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

from controller.adaptive_length import AdaptiveLengthParameters
from plant.motor import MotorParams

MODELS = ("CoopfmuPlant", "CoopfmuObjectContact", "CoopfmuVelocityObserver", "CoopfmuHybridController",
          "EH_Plant", "EH_Object", "EH_Ctrl")
SAMPLED = {"CoopfmuVelocityObserver": 0.009, "CoopfmuHybridController": 0.009, "EH_Ctrl": 0.009}

_FMPY = """
import json, sys
import numpy as np
from fmpy import simulate_fmu
r = simulate_fmu(sys.argv[1])
print(json.dumps({name: r[name].tolist() for name in r.dtype.names}))
"""


def _default_experiment(path: Path):
    return read_model_description(str(path)).defaultExperiment


@pytest.fixture(scope="module")
def fmpy_runs(built_fmus) -> dict[str, dict[str, np.ndarray]]:
    """``fmpy.simulate_fmu(fmu)`` with default arguments, each FMU in a process of its own (two at a time)."""
    def run(model: str) -> dict[str, np.ndarray]:
        proc = subprocess.run([sys.executable, "-c", _FMPY, str(built_fmus[model])], capture_output=True, text=True,
                              encoding="utf-8", timeout=600)
        assert proc.returncode == 0, f"{model}: fmpy.simulate_fmu failed:\n{proc.stderr[-3000:]}"
        return {k: np.array(v, float) for k, v in json.loads(proc.stdout.strip().splitlines()[-1]).items()}

    with ThreadPoolExecutor(max_workers=2) as pool:
        return dict(zip(MODELS, pool.map(run, MODELS)))


@pytest.fixture(scope="module")
def omsimulator_runs(built_fmus, omsimulator, tmp_path_factory) -> dict[str, tuple[dict[str, np.ndarray], str]]:
    """``OMSimulator FMU --mode=cs --stopTime=<DefaultExperiment stop>``: (its columns by variable, its log)."""
    out_dir = tmp_path_factory.mktemp("omsimulator_alone")

    def run(model: str) -> tuple[dict[str, np.ndarray], str]:
        stop = _default_experiment(built_fmus[model]).stopTime
        result, work = out_dir / f"{model}.csv", out_dir / model
        work.mkdir()
        proc = subprocess.run([str(omsimulator), str(built_fmus[model]), "--mode=cs", f"--stopTime={stop}",
                               f"--resultFile={result}", f"--tempDir={work}"], capture_output=True, text=True,
                              encoding="utf-8", errors="replace", timeout=600, cwd=str(work))
        log = proc.stdout + proc.stderr
        assert proc.returncode == 0 and result.is_file(), f"{model}: OMSimulator failed ({proc.returncode}):\n{log[-3000:]}"
        with open(result, newline="", encoding="utf-8") as f:
            rows = [[v.strip() for v in row] for row in csv.reader(f) if row]
        header = rows[0]  # one FMU: its inputs and outputs by their names
        data = np.array([[float(v) for v in row] for row in rows[1:]])
        return {name: data[:, k] for k, name in enumerate(header)}, log

    with ThreadPoolExecutor(max_workers=2) as pool:
        return dict(zip(MODELS, pool.map(run, MODELS)))


@pytest.mark.parametrize("model", MODELS)
def test_every_fmu_completes_its_default_experiment_in_fmpy(built_fmus, fmpy_runs, model):
    run = fmpy_runs[model]
    experiment = _default_experiment(built_fmus[model])
    assert run["time"][-1] == pytest.approx(float(experiment.stopTime), abs=1e-9)
    assert all(np.isfinite(v).all() for v in run.values()), model
    if model in SAMPLED:  # fmpy's step covers several samples: the sampled block samples at each
        assert run["time"][1] - run["time"][0] > SAMPLED[model]


@pytest.mark.parametrize("model", MODELS)
def test_every_fmu_completes_its_default_experiment_in_omsimulator(built_fmus, omsimulator_runs, model):
    columns, log = omsimulator_runs[model]
    assert columns["time"][-1] == pytest.approx(float(_default_experiment(built_fmus[model]).stopTime), abs=1e-9)
    assert all(np.isfinite(v).all() for v in columns.values()), model
    assert "error:" not in log, log[-3000:]


def test_the_observer_alone_stays_on_a_constant_reading(fmpy_runs, omsimulator_runs):
    """Inputs at their start values: q = q(0), the estimate's start; the estimate stays there, at rest."""
    for columns in (fmpy_runs["CoopfmuVelocityObserver"], omsimulator_runs["CoopfmuVelocityObserver"][0]):
        for j in (1, 2, 3):
            assert np.ptp(columns[f"qhat[{j}]"]) <= 1e-12 and np.abs(columns[f"qhatdot[{j}]"]).max() <= 1e-12


def test_eh_ctrl_alone_is_held_in_its_interval_and_says_so(fmpy_runs, omsimulator_runs):
    """No object rotates (phi_o stays 0) while the law expects the excitation: the estimate is driven to ever
    longer objects; the projection holds it on projection_max_length_m and EH_Ctrl logs a warning each time it
    starts to (OMSimulator shows the log; fmpy's default arguments switch logging off)."""
    own = AdaptiveLengthParameters()  # the FMU alone runs its block's own parameters
    lo, hi = own.projection_min_length_m, own.projection_max_length_m
    columns, log = omsimulator_runs["EH_Ctrl"]
    for run in (fmpy_runs["EH_Ctrl"], columns):
        d_hat = run["eh_dhat"]
        assert d_hat.min() >= lo and d_hat.max() <= hi
        assert np.isclose(d_hat, hi, rtol=1e-12).any(), "the projection never acted"
    warnings = [line for line in log.splitlines() if "projection_max_length_m" in line]
    assert warnings and all(line.startswith("warning:") and "logStatusWarning" in line for line in warnings), log
    assert all(f"d_hat = {hi:g} m" in line for line in warnings), warnings


# ---------------------------------------------------------------------------------------------------------------
# what an FMU ships and declares
# ---------------------------------------------------------------------------------------------------------------

def _shipped(fmu: Path) -> set[str]:
    """Our files in the FMU, relative to the vendored package (``plant/arm.py``)."""
    with zipfile.ZipFile(fmu) as zf:
        names = [n for n in zf.namelist() if n.startswith("resources/coopfmu_") and n.count("/") >= 2]
    return {n.split("/", 2)[2] for n in names if n.split("/", 2)[2]}


@pytest.mark.parametrize("model", MODELS)
def test_an_fmu_ships_only_what_its_block_runs(built_fmus, model):
    from fmus.build import BLOCKS, block_files
    from fmus.native_build import has_loader
    import importlib

    block = next(b for b in BLOCKS if b.model_name == model)
    adapter = getattr(importlib.import_module(block.adapter_module), block.adapter_class)
    root = Path(__file__).resolve().parent.parent
    assert has_loader(built_fmus[model]), "the test session builds the FMUs with our binary (fmus/native/)"
    expected = {str(p.relative_to(root)) for p in block_files(adapter, binary_is_ours=True)} | {"__init__.py"}
    shipped = _shipped(built_fmus[model])
    assert shipped == expected, (sorted(shipped - expected), sorted(expected - shipped))
    # what our binary runs: the bridge it drives the slave through and the data-only state format
    assert {"fmus/bridge.py", "fmus/state_codec.py"} <= shipped
    for tooling in ("fmus/build.py", "fmus/native_build.py", "fmus/c_build.py", "fmus/shipping.py",
                    "fmus/model_description.py"):
        assert tooling not in shipped, tooling
    assert not any(n.startswith(("fmus/native/", "fmus/c_observer/")) for n in shipped)
    assert not any(n.endswith(".toml") for n in shipped), "a block reads no parameter file"
    assert f"{block.adapter_module.replace('.', '/')}.py" in shipped


def test_model_descriptions_declare_the_physical_bounds_and_their_origin(built_fmus):
    """Outputs bounded by the physics at the block's own parameters (the amplifier command's range, flags, the
    projection's interval) and parameters by their typed ranges (a choice: its documented values)."""
    u_max = MotorParams().command_max_V
    ctrl = AdaptiveLengthParameters()
    lo, hi = ctrl.projection_min_length_m, ctrl.projection_max_length_m
    expected = {"CoopfmuHybridController": {"u[1]": (-u_max, u_max), "usat[2]": (0.0, 1.0), "law.variant": (1, 2),
                                            "motor.gear_efficiency": (0.0, 1.0)},
                "CoopfmuObjectContact": {"r1_slip": (0.0, 1.0)},
                "CoopfmuPlant": {"amp_mode": (1, 2), "robot.index": (1, None)},
                "EH_Ctrl": {"eh_dhat": (lo, hi), "eh_delta_hat": (1.0 / hi, 1.0 / lo), "sensing_mode": (1, 2)}}
    for model in MODELS:
        md = read_model_description(str(built_fmus[model]))
        assert md.license == "MIT" and md.copyright, model
        variables = {v.name: v for v in md.modelVariables}
        for name, (low, high) in expected.get(model, {}).items():
            v = variables[name]
            assert math.isclose(float(v.min), low, rel_tol=1e-15), (model, name, v.min)
            assert v.max is None if high is None else math.isclose(float(v.max), high, rel_tol=1e-15), (model, name)
