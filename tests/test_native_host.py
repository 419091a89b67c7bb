"""Our FMUs in a host without Python: a C program (tests/c_host/fmi_host.c) compiled here with the machine's
compiler and run with an empty environment (``env -i``), the way tools written in C/C++ use an FMU.

Each run is a fresh process that must exit with status 0, and its outputs must equal those of fmpy (a Python
host, where the binary uses the host's interpreter) to 1e-12: both run the same code, only the host
differs. Also: several FMUs and several instances in one process, exiting without freeing, a missing
recorded interpreter, fmi2FreeInstance after fmi2Error, the DefaultExperiment against the systems the
master runs, and ``coopfmu doctor``.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description

from fmus import native_build

TESTS = Path(__file__).resolve().parent
REPO = TESTS.parent
HOST_SOURCE = TESTS / "c_host" / "fmi_host.c"
DRIVER = TESTS / "fmu_driver.py"
STEPS = 100
REPEATS = 5
#: both hosts run the same Python code through the same binary
RTOL = ATOL = 1e-12
MODELS = ("CoopfmuPlant", "CoopfmuObjectContact", "CoopfmuVelocityObserver", "CoopfmuHybridController",
          "EH_Plant", "EH_Object", "EH_Ctrl")
#: the FMUs that crashed at exit under pythonfmu's own start-up/shut-down (issue 9)
EXIT_CRASHERS = ("CoopfmuPlant", "EH_Plant", "EH_Object", "CoopfmuObjectContact")


class ExtractedFmu:
    """An FMU extracted under ``root`` for a C host: its model description, model identifier and folder."""

    def __init__(self, fmu: Path, root: Path):
        self.fmu = fmu
        self.md = read_model_description(str(fmu))
        self.model = self.md.coSimulation.modelIdentifier
        self.dir = Path(extract(str(fmu), unzipdir=str(root / self.model)))


class Case(ExtractedFmu):
    """One extracted FMU, the inputs the tests set and the outputs they read (Real variables)."""

    def __init__(self, fmu: Path, root: Path):
        super().__init__(fmu, root)
        self.step_s = float(self.md.defaultExperiment.stepSize)
        reals = [v for v in self.md.modelVariables if v.type == "Real"]
        self.inputs = [v for v in reals if v.causality == "input"]
        self.outputs = [v for v in reals if v.causality == "output"]
        # a small distinct offset on every input moves the block off its start, deterministically
        self.input_values = [float(v.start or 0.0) + 1e-3 * (k + 1) for k, v in enumerate(self.inputs)]

    def host_args(self, steps: int = STEPS) -> list[str]:
        def vrs(variables): return ",".join(str(v.valueReference) for v in variables) or "-"
        values = ",".join(repr(x) for x in self.input_values) or "-"
        return [str(self.dir), self.model, self.md.guid, repr(self.step_s), str(steps), vrs(self.inputs), values,
                vrs(self.outputs)]


@pytest.fixture(scope="module")
def host(tmp_path_factory) -> Path:
    tc = native_build.toolchain()
    assert tc.compiler and tc.fmi_include, f"cannot compile the C host here: {tc.problems}"
    exe = tmp_path_factory.mktemp("c_host") / "fmi_host"
    proc = subprocess.run([tc.compiler, "-O1", "-Wall", f"-I{tc.fmi_include}", "-o", str(exe), str(HOST_SOURCE),
                           "-ldl"], capture_output=True, text=True, encoding="utf-8")
    assert proc.returncode == 0, f"compiling {HOST_SOURCE} failed:\n{proc.stderr}"
    return exe


@pytest.fixture(scope="module")
def cases(built_fmus, tmp_path_factory) -> dict[str, Case]:
    root = tmp_path_factory.mktemp("native_extracted")
    out = {name: Case(built_fmus[name], root) for name in MODELS}
    missing = [name for name, case in out.items() if not native_build.has_loader(case.fmu)]
    assert not missing, f"{missing} were built without our binary: {native_build.toolchain().problems}"
    return out


@pytest.fixture(scope="module")
def fmpy_outputs(cases) -> dict[str, np.ndarray]:
    """Every FMU's outputs after STEPS steps with the same inputs, run by fmpy in one fresh process."""
    calls = []
    for name, case in cases.items():
        inputs = dict(zip((v.name for v in case.inputs), case.input_values))
        calls += [{"op": "load", "id": name, "fmu": str(case.fmu)}, {"op": "init", "id": name, "start": 0.0},
                  {"op": "run", "id": name, "h": case.step_s, "inputs": [inputs] * STEPS,
                   "outputs": [v.name for v in case.outputs]}]
    proc = subprocess.run([sys.executable, str(DRIVER), "-"], input=json.dumps(calls), capture_output=True,
                          text=True, encoding="utf-8", timeout=300, cwd=str(TESTS))
    assert proc.returncode == 0, f"fmpy driver failed:\n{proc.stderr[-3000:]}"
    results = json.loads(proc.stdout.splitlines()[-1])["results"]
    failed = [r for r in results if not r["ok"]]
    assert not failed, f"fmpy run failed: {failed[0]}"
    return {r["id"]: np.array(r["rows"][-1], dtype=float) for r in results if r["op"] == "run"}


def run_host(host: Path, args: list[str], env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    """The host in an empty environment (plus ``env``), from a folder that is not this repository."""
    command = ["env", "-i"] + [f"{k}={v}" for k, v in (env or {}).items()] + [str(host)] + args
    return subprocess.run(command, capture_output=True, text=True, encoding="utf-8", errors="replace",
                          timeout=120, cwd="/")


def host_outputs(proc: subprocess.CompletedProcess) -> dict[str, np.ndarray]:
    """``{"<fmu>.<instance>": outputs}`` printed by the host."""
    out = {}
    for line in proc.stdout.splitlines():
        if line.startswith("outputs "):
            label, *values = line.split()[1:]
            out[label] = np.array([float(v) for v in values])
    return out


def assert_clean(proc: subprocess.CompletedProcess, what: str) -> None:
    assert proc.returncode == 0, f"{what}: host exited with {proc.returncode}\n{proc.stdout}\n{proc.stderr[-3000:]}"


@pytest.mark.parametrize("model", MODELS)
def test_each_fmu_runs_in_a_c_host_with_an_empty_environment(host, cases, fmpy_outputs, model):
    case = cases[model]
    with ThreadPoolExecutor(max_workers=2) as pool:
        runs = list(pool.map(lambda _: run_host(host, case.host_args()), range(REPEATS)))
    for k, proc in enumerate(runs):
        assert_clean(proc, f"{model}, run {k + 1} of {REPEATS}")
        outputs = host_outputs(proc)
        assert set(outputs) == {"0.0"}, f"{model}: no outputs:\n{proc.stdout}\n{proc.stderr[-2000:]}"
        np.testing.assert_allclose(outputs["0.0"], fmpy_outputs[model], rtol=RTOL, atol=ATOL,
                                   err_msg=f"{model}, run {k + 1}: C host and fmpy differ")


def test_two_different_fmus_in_one_process(host, cases, fmpy_outputs):
    plant, ctrl = cases["CoopfmuPlant"], cases["EH_Ctrl"]
    proc = run_host(host, plant.host_args() + ctrl.host_args())
    assert_clean(proc, "plant + EH_Ctrl")
    outputs = host_outputs(proc)
    np.testing.assert_allclose(outputs["0.0"], fmpy_outputs["CoopfmuPlant"], rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(outputs["1.0"], fmpy_outputs["EH_Ctrl"], rtol=RTOL, atol=ATOL)


def test_two_instances_of_one_fmu_are_independent_and_exact(host, cases, fmpy_outputs):
    proc = run_host(host, ["--instances", "2"] + cases["CoopfmuObjectContact"].host_args())
    assert_clean(proc, "two contact instances")
    outputs = host_outputs(proc)
    for label in ("0.0", "0.1"):
        np.testing.assert_allclose(outputs[label], fmpy_outputs["CoopfmuObjectContact"], rtol=RTOL, atol=ATOL,
                                   err_msg=f"instance {label}")


@pytest.mark.parametrize("mode", ["--no-free", "--no-unload"])
def test_exit_with_live_instances_or_loaded_libraries_is_clean(host, cases, fmpy_outputs, mode):
    args = [mode]
    for model in EXIT_CRASHERS:
        args += cases[model].host_args(steps=10)
    for k in range(2):
        proc = run_host(host, args)
        assert_clean(proc, f"{mode}, run {k + 1}")
        assert len(host_outputs(proc)) == len(EXIT_CRASHERS), proc.stderr[-2000:]


def test_missing_recorded_interpreter_gives_null_and_says_why(host, cases):
    missing = "/nonexistent/coopfmu/libpython3.so"
    proc = run_host(host, cases["CoopfmuPlant"].host_args(), env={"COOPFMU_LIBPYTHON": missing})
    assert_clean(proc, "missing libpython")
    assert "instantiate-null 0.0" in proc.stdout, proc.stdout
    assert missing in proc.stderr and "COOPFMU_LIBPYTHON" in proc.stderr, proc.stderr


def test_missing_modules_give_null_naming_them(host, cases):
    # the standard library alone: numpy, scipy and pinocchio cannot be imported
    stdlib = str(Path(os.__file__).parent)
    proc = run_host(host, cases["EH_Object"].host_args(), env={"COOPFMU_PYTHONPATH": stdlib})
    assert_clean(proc, "missing modules")
    assert "instantiate-null 0.0" in proc.stdout, proc.stdout
    assert "cannot import" in proc.stderr and "numpy" in proc.stderr, proc.stderr


def test_a_value_reference_of_the_wrong_type_is_an_error_and_free_exits_cleanly(host, cases):
    case = cases["CoopfmuPlant"]
    wrong = next(v for v in case.md.modelVariables if v.type != "Real")  # not a Real: fmi2GetReal must fail
    proc = run_host(host, ["--bad-vr", str(wrong.valueReference)] + case.host_args())
    assert_clean(proc, "fmi2FreeInstance after fmi2Error")
    assert "bad-vr-status 0.0 3" in proc.stdout, proc.stdout + proc.stderr[-2000:]  # fmi2Error, not fatal
    assert f"value reference {wrong.valueReference} is '{wrong.name}'" in proc.stderr, proc.stderr[-2000:]


#: the parameter each block's own step comes from (blocks without one run at the 9 ms of their seed)
OWN_STEP = {"CoopfmuVelocityObserver": "sample_time_s", "CoopfmuPlant": "internal_step_s",
            "CoopfmuObjectContact": "internal_step_s", "EH_Object": None, "EH_Plant": None, "EH_Ctrl": None,
            "CoopfmuHybridController": None}


def test_default_experiment_is_the_blocks_own(cases):
    """Each FMU's DefaultExperiment is its block's own, independent of any scenario: a run of whole steps at the
    step its own start values call for (the observer accepts its sample time only; plant and contact exchange
    at their internal step). The C host above runs every FMU at it."""
    assert set(OWN_STEP) == set(MODELS)
    for model, case in cases.items():
        de = case.md.defaultExperiment
        steps = (float(de.stopTime) - float(de.startTime or 0.0)) / float(de.stepSize)
        assert abs(steps - round(steps)) < 1e-9 and round(steps) >= 1, model
        if OWN_STEP[model]:
            start = {v.name: v.start for v in case.md.modelVariables}[OWN_STEP[model]]
            assert float(de.stepSize) == float(start), model


def test_each_scenario_steps_each_component_as_its_bound_parameters_allow(cases, tmp_path):
    """Every registered scenario binds every parameter of each component and declares its step in its SSP;
    where a block's bound parameters fix its step (the observer accepts its sample time only) the two agree.
    A scenario with other steps (README "Adding a scenario") uses the same FMUs."""
    from coopfmu.scenarios import get_scenario, scenario_names

    checked = set()
    for name in scenario_names():
        sc = get_scenario(name)
        for component in sc.system(sc.load_params(()), tmp_path).components:
            model = Path(component.source).stem
            if model not in cases:
                continue
            bound = {p.name: p.value for p in component.parameters}
            assert set(bound) == {v.name for v in cases[model].md.modelVariables if v.causality == "parameter"}, \
                f"{name}: {component.name} binds every parameter of {model}"
            if OWN_STEP[model] == "sample_time_s":
                assert component.step_size == bound["sample_time_s"], (name, component.name)
            checked.add(model)
    assert checked == set(MODELS)


def _doctor(paths: list[Path], env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "coopfmu.cli", "doctor"] + [str(p) for p in paths],
                          capture_output=True, text=True, encoding="utf-8", timeout=300, cwd=str(REPO),
                          env={**os.environ, **(env or {})})


def test_doctor_passes_the_built_fmus_and_names_what_is_wrong(cases, tmp_path):
    fmus = [cases["CoopfmuPlant"].fmu, cases["EH_Ctrl"].fmu]
    ok = _doctor(fmus)
    assert ok.returncode == 0, ok.stdout + ok.stderr
    assert "PROBLEM" not in ok.stdout and "linux64 binary is coopfmu's FMI 2.0 binary" in ok.stdout

    missing = "/nonexistent/coopfmu/libpython3.so"
    bad = _doctor(fmus[:1], env={"COOPFMU_LIBPYTHON": missing})
    assert bad.returncode == 1 and f"PROBLEM CoopfmuPlant.fmu: the Python library {missing}" in bad.stdout, bad.stdout

    # an FMU whose linux64 binary is pythonfmu's own (as built on a machine without a C compiler)
    plain = tmp_path / "CoopfmuPlant.fmu"
    _strip_loader(cases["CoopfmuPlant"].fmu, plain, "CoopfmuPlant")
    report = _doctor([plain])
    assert report.returncode == 1 and "pythonfmu's own binary" in report.stdout, report.stdout


def _strip_loader(src: Path, dst: Path, model: str) -> None:
    native_build.with_pythonfmu_binary(src, dst, model)
    assert not native_build.has_loader(dst)


_BUILD_WITHOUT_LOADER = """
import sys, warnings, zipfile
from pathlib import Path
from fmus import build, native_build
native_build.prepare = lambda *args, **kwargs: None   # as on a machine without a C compiler
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    built = build.build_all(Path(sys.argv[1]), force=True,
                            blocks=[b for b in build.BLOCKS if b.model_name == "CoopfmuVelocityObserver"])
print("our binary:", native_build.has_loader(built["CoopfmuVelocityObserver"][0]))
for w in caught:
    print(f"{w.category.__name__}: {w.message}")
"""


def test_a_build_without_the_native_loader_says_so(tmp_path):
    """No silent fallback: every builder (coopfmu build, run, sweep) warns when the FMUs keep pythonfmu's binary."""
    proc = subprocess.run([sys.executable, "-c", _BUILD_WITHOUT_LOADER, str(tmp_path)], cwd=str(REPO),
                          capture_output=True, text=True, encoding="utf-8", timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "our binary: False" in proc.stdout, proc.stdout
    assert "NativeLoaderUnavailable: CoopfmuVelocityObserver keep pythonfmu's linux64 binary" in proc.stdout, \
        proc.stdout
