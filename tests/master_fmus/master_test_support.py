"""Build the master tests' FMUs (pythonfmu + one small C FMU) once per process.

Each pythonfmu script has a project-wide unique module name (``coopfmu_test_*``)
because all pythonfmu FMUs of a process share one interpreter and ``sys.modules``.
pythonfmu writes no ``dependencies``: :func:`fmus.model_description.patch_model_description`
adds the declared direct feedthrough (and units) after the build.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import uuid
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


C_MODEL_DESCRIPTION = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="CoopfmuTestCerror" guid="{guid}"
    generationTool="coopfmu tests" variableNamingConvention="flat">
  <CoSimulation modelIdentifier="CoopfmuTestCerror" canHandleVariableCommunicationStepSize="true"/>
  <LogCategories>
    <Category name="logStatusError"/>
  </LogCategories>
  <ModelVariables>
    <ScalarVariable name="y" valueReference="0" causality="output" variability="continuous" initial="exact">
      <Real start="0"/>
    </ScalarVariable>
    <ScalarVariable name="fail_at" valueReference="1" causality="parameter" variability="fixed" initial="exact">
      <Real start="1e300"/>
    </ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="1" dependencies=""/>
    </Outputs>
  </ModelStructure>
</fmiModelDescription>
"""


def build_c_fmu(dest: Path) -> Path | None:
    """Compile the C FMU that returns fmi2Error; ``None`` when no C compiler is available."""
    import fmpy

    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        return None
    work = dest / "cerror_build"
    (work / "binaries" / fmpy.platform).mkdir(parents=True, exist_ok=True)
    lib = work / "binaries" / fmpy.platform / f"CoopfmuTestCerror{fmpy.sharedLibraryExtension}"
    include = Path(fmpy.__file__).parent / "c-code"
    proc = subprocess.run(
        [cc, "-shared", "-fPIC", "-O1", f"-I{include}", "-o", str(lib), str(HERE / "coopfmu_test_cerror.c")],
        capture_output=True,
        text=True, encoding="utf-8"
    )
    if proc.returncode != 0:
        sys.stderr.write(proc.stderr)
        return None
    (work / "modelDescription.xml").write_text(C_MODEL_DESCRIPTION.format(guid="{" + str(uuid.uuid4()) + "}"),
                                               encoding="utf-8")
    fmu = dest / "CoopfmuTestCerror.fmu"
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.write(work / "modelDescription.xml", "modelDescription.xml")
        zf.write(lib, f"binaries/{fmpy.platform}/{lib.name}")
    return fmu


def _strip_initial_unknowns(fmu: Path, target: Path) -> Path:
    import re

    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            blob = src.read(item.filename)
            if item.filename == "modelDescription.xml":
                blob = re.sub(rb"\s*<InitialUnknowns>.*?</InitialUnknowns>", b"", blob, flags=re.S)
            dst.writestr(item, blob)
    return target


def build_all(dest: Path) -> dict[str, Path]:
    """Build every test FMU into ``dest`` (once per process).  Keys: 'ramp', 'gain', ...,
    plus 'gain_m'/'gain_s' (gain with units m / s) and 'cerror' (may be None)."""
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
    out["cerror"] = build_c_fmu(dest)
    _BUILT[key] = out
    return out
