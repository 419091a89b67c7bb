"""Build the master tests' FMUs (pythonfmu scripts and the fault-injection C FMU) once per process.

Each pythonfmu script has a project-wide unique module name (``coopfmu_test_*``)
because all pythonfmu FMUs of a process share one interpreter and ``sys.modules``.
pythonfmu writes no ``dependencies``: :func:`fmus.model_description.patch_model_description`
adds the declared direct feedthrough (and units) after the build.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

HERE = Path(__file__).resolve().parent

# script stem -> (dependencies {output: [inputs]}, units {var: unit})
PYTHON_FMUS: dict[str, tuple[dict[str, list[str]], dict[str, str]]] = {
    "coopfmu_test_ramp": ({"y": []}, {}),
    "coopfmu_test_gain": ({"y": ["u"]}, {}),
    "coopfmu_test_hold": ({"y": []}, {}),
    "coopfmu_test_lag": ({"x": []}, {"x": "m", "u": "m", "T": "s"}),
    "coopfmu_test_sum": ({"y": ["u1", "u2"]}, {}),
    "coopfmu_test_counter": ({"n": [], "odd": [], "label": []}, {}),
    "coopfmu_test_select": ({"y": ["i", "b"], "n_out": ["i"], "s_out": ["s"]}, {}),
    "coopfmu_test_mass": ({"x": [], "v": []}, {"x": "m", "v": "m/s", "F1": "N", "F2": "N", "m": "kg"}),
    "coopfmu_test_springmass": (
        {"F": ["x_in", "v_in"], "x": [], "v": []},
        {"x": "m", "v": "m/s", "x_in": "m", "v_in": "m/s", "F": "N", "m": "kg"},
    ),
    "coopfmu_test_pd": ({"F": ["x", "v"]}, {"F": "N", "x": "m", "v": "m/s"}),
    "coopfmu_test_faulty": ({"y": []}, {}),
    "coopfmu_test_latch": ({"y": []}, {}),
}
# Initialization Mode dependencies (ModelStructure/InitialUnknowns)
INITIAL_DEPENDENCIES = {"coopfmu_test_latch": {"y": ["u"]}}

_BUILT: dict[str, dict[str, Path]] = {}


def _build_python(stem: str, dest: Path) -> Path:
    from pythonfmu import FmuBuilder

    from fmus.model_description import patch_model_description

    fmu = FmuBuilder.build_FMU(HERE / f"{stem}.py", dest=dest, needsExecutionTool=False)
    deps, units = PYTHON_FMUS[stem]
    patch_model_description(fmu, dependencies=deps, units=units or None,
                            initial_dependencies=INITIAL_DEPENDENCIES.get(stem))
    return Path(fmu)


def build_with_our_binary(stem: str, dest: Path) -> Path:
    """The Python test FMU ``stem`` with coopfmu's FMI binary (fmus/native/) as its linux64 binary, as every block
    FMU of ours has it: a Python exception is then fmi2Error for that instance (pythonfmu's binary: fmi2Fatal).

    Raises ``fmus.c_build.CompilerMissing`` when this machine cannot compile the binary (the tests then fail).
    """
    from fmus.native_build import build_script_fmu

    dest.mkdir(parents=True, exist_ok=True)
    return build_script_fmu(HERE / f"{stem}.py", dest, dependencies=PYTHON_FMUS[stem][0])


# The fault-injection C FMU, with and without variable communication step sizes (discard -> retry or stop).
C_FAULT_MODEL_DESCRIPTION = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="CoopfmuTestCfault" guid="{{8d3f2b61-5e0c-4a7b-9c1d-2f6e0a4b7c90}}"
    generationTool="coopfmu tests" variableNamingConvention="flat">
  <CoSimulation modelIdentifier="CoopfmuTestCfault" canHandleVariableCommunicationStepSize="{variable}"/>
  <UnitDefinitions><Unit name="s"><BaseUnit s="1"/></Unit></UnitDefinitions>
  <TypeDefinitions><SimpleType name="WallTime"><Real unit="s" min="0"/></SimpleType></TypeDefinitions>
  <LogCategories>
    <Category name="logStatusWarning"/>
    <Category name="logStatusDiscard"/>
    <Category name="logStatusError"/>
    <Category name="logStatusFatal"/>
  </LogCategories>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.1"/>
  <ModelVariables>
    <ScalarVariable name="y" valueReference="0" causality="output" variability="continuous" initial="exact">
      <Real start="0" unit="s"/>
    </ScalarVariable>
    <ScalarVariable name="steps" valueReference="11" causality="output" variability="discrete" initial="exact">
      <Integer start="0"/>
    </ScalarVariable>
    <ScalarVariable name="mode" valueReference="10" causality="parameter" variability="fixed">
      <Integer start="0" min="0" max="8"/>
    </ScalarVariable>
    <ScalarVariable name="fail_at" valueReference="1" causality="parameter" variability="fixed">
      <Real start="1e300" unit="s"/>
    </ScalarVariable>
    <ScalarVariable name="sleep_s" valueReference="2" causality="parameter" variability="fixed">
      <Real declaredType="WallTime" start="0"/>
    </ScalarVariable>
    <ScalarVariable name="max_step_s" valueReference="3" causality="parameter" variability="fixed">
      <Real start="0" unit="s" min="0"/>
    </ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="1" dependencies=""/>
      <Unknown index="2" dependencies=""/>
    </Outputs>
  </ModelStructure>
</fmiModelDescription>
"""
C_FAULT_MODES = {"none": 0, "terminate": 1, "discard": 2, "error": 3, "fatal": 4, "nan": 5, "sleep": 6, "warning": 7,
                 "slow_teardown": 8}

_BUILT_C: dict[str, dict[str, Path]] = {}


def build_c_fmus(dest: Path) -> dict[str, Path]:
    """The C test FMUs: 'cfault' (variable step sizes) and 'cfault_fixed' (fixed step), once per process.

    Raises ``fmus.c_build.CompilerMissing`` (the tests then fail, saying so) or ``CBuildError`` with the
    compiler's messages (a test using a C FMU then fails).
    """
    from fmus.c_build import build_c_fmu

    key = str(dest)
    if key not in _BUILT_C:
        dest.mkdir(parents=True, exist_ok=True)
        source = [HERE / "coopfmu_test_cfault.c"]
        _BUILT_C[key] = {
            name: build_c_fmu(source, C_FAULT_MODEL_DESCRIPTION.format(variable=variable), dest / f"{name}.fmu")
            for name, variable in (("cfault", "true"), ("cfault_fixed", "false"))
        }
    return _BUILT_C[key]


def _rewrite_model_description(fmu: Path, target: Path, pattern: bytes, replacement: bytes) -> Path:
    import re

    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            blob = src.read(item.filename)
            if item.filename == "modelDescription.xml":
                blob = re.sub(pattern, replacement, blob, flags=re.S)
            dst.writestr(item, blob)
    return target


def _strip_initial_unknowns(fmu: Path, target: Path) -> Path:
    return _rewrite_model_description(fmu, target, rb"\s*<InitialUnknowns>.*?</InitialUnknowns>", b"")


def with_default_step(fmu: Path, step_s: float, target: Path) -> Path:
    """A copy of ``fmu`` whose DefaultExperiment declares ``stepSize = step_s``."""
    return _rewrite_model_description(fmu, target, rb'stepSize="[^"]*"', f'stepSize="{step_s!r}"'.encode())


def build_all(dest: Path) -> dict[str, Path]:
    """Build every test FMU into ``dest`` (once per process).  Keys: 'ramp', 'gain', ...,
    plus 'gain_m'/'gain_s' (gain with units m / s); the C FMUs come from :func:`build_c_fmus`."""
    key = str(dest)
    if key in _BUILT:
        return _BUILT[key]
    from fmus.model_description import patch_model_description

    dest.mkdir(parents=True, exist_ok=True)
    out: dict[str, Path] = {}
    for stem in PYTHON_FMUS:
        out[stem.removeprefix("coopfmu_test_")] = _build_python(stem, dest)
    out["gain_m"] = patch_model_description(out["gain"], units={"u": "m", "y": "m"}, output_path=dest / "gain_m.fmu")
    out["gain_s"] = patch_model_description(out["gain"], units={"u": "s", "y": "s"}, output_path=dest / "gain_s.fmu")
    out["latch_noinit"] = _strip_initial_unknowns(out["latch"], dest / "latch_noinit.fmu")
    _BUILT[key] = out
    return out


# ---- child processes of the signal and fault tests ---------------------------------------------------------

def default_signals() -> None:
    """``preexec_fn`` of a child that must handle SIGINT and SIGTERM itself: a pytest started with them ignored
    (a background job, ``nohup``) passes SIG_IGN on, and Python installs no handler over an ignored signal."""
    import signal

    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, signal.SIG_DFL)


def start(command: list[str], **kwargs):
    """``command`` in a child with default signal handling; (process, queue of its stderr lines)."""
    import queue
    import subprocess
    import threading

    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, encoding="utf-8",
                            preexec_fn=default_signals, **kwargs)
    lines: queue.Queue[str] = queue.Queue()
    threading.Thread(target=lambda: [lines.put(line) for line in proc.stderr], daemon=True).start()
    return proc, lines


def wait_for(predicate, what: str, timeout_s: float = 60.0) -> None:
    import time

    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.01)


def wait_for_line(lines, text: str, timeout_s: float = 60.0) -> list[str]:
    """Read the child's stderr lines until one holds ``text``; the lines read."""
    seen = []
    while True:
        line = lines.get(timeout=timeout_s)
        seen.append(line)
        if text in line:
            return seen
