"""The velocity observer written in C (fmus/c_observer/) as a third-party block in our systems.

Its modelDescription.xml is written by hand; it must offer the interface of our Python observer FMU (names,
causalities, units, output dependencies, parameters), so that swapping it into the exported circle SSP is an
edit of the system file only (docs/third_party_block.md). The observer is a linear discrete system and the C
code evaluates the same ZOH coefficients and sums in the same order as observer.velocity, compiled without
floating-point contraction: both produce the same doubles, so the circle run with the C observer equals the
all-Python run to round-off (1e-9 allows for nothing but that) on every recorded output.
"""
from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from coopfmu.results import read_csv
from fmus.c_build import C_OBSERVER_FMU, CBuildError, CompilerMissing, build_c_fmu, find_c_compiler

PY_OBSERVER_FMU = "CoopfmuVelocityObserver.fmu"
SWAPPED_COMPONENT = "observer_A255"
EQUIVALENCE_TOL = 1e-9
STOP_TIME_S = 1.8  # 200 controller samples: the observer's transient and the start of the circle


def _require_compiler() -> None:
    """A C compiler is part of the set-up (every FMU's binary is compiled, fmus/native/): its absence fails."""
    try:
        find_c_compiler()
    except CompilerMissing as exc:
        pytest.fail(f"C observer not built: {exc}")


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory):
    """Our FMUs and the C observer, built as a user does: ``coopfmu build --with-c-observer``."""
    _require_compiler()
    out = tmp_path_factory.mktemp("fmus_c")
    proc = subprocess.run([sys.executable, "-m", "coopfmu", "build", "--out", str(out), "--with-c-observer"],
                          capture_output=True, text=True, encoding="utf-8", timeout=300)
    assert proc.returncode == 0, f"coopfmu build --with-c-observer failed:\n{proc.stdout}\n{proc.stderr}"
    assert (out / C_OBSERVER_FMU).is_file() and (out / PY_OBSERVER_FMU).is_file()
    return out


def _interface(fmu: Path) -> dict[str, tuple]:
    """name -> (causality, variability, type, unit, names of the inputs an output depends on directly)."""
    from fmpy import read_model_description

    md = read_model_description(str(fmu))
    deps = {u.variable.name: sorted(d.name for d in u.dependencies) for u in md.outputs}
    return {v.name: (v.causality, v.variability, v.type, v.unit or (v.declaredType.unit if v.declaredType else None),
                     deps.get(v.name)) for v in md.modelVariables}


def test_compile_error_is_reported_not_skipped(tmp_path):
    _require_compiler()
    broken = tmp_path / "broken.c"
    broken.write_text("#include \"fmi2Functions.h\"\nfmi2Status fmi2DoStep(fmi2Component c) { return }\n",
                      encoding="utf-8")
    description = (Path(__file__).resolve().parent.parent / "fmus" / "c_observer" / "modelDescription.xml"
                   ).read_text(encoding="utf-8")
    with pytest.raises(CBuildError) as info:
        build_c_fmu([broken], description, tmp_path / "broken.fmu")
    assert "broken.c" in str(info.value) and "error" in str(info.value)
    assert not (tmp_path / "broken.fmu").exists()


def test_c_observer_has_the_python_observer_interface(fmu_dir):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(fmu_dir / C_OBSERVER_FMU)) == []
    c, py = _interface(fmu_dir / C_OBSERVER_FMU), _interface(fmu_dir / PY_OBSERVER_FMU)
    assert c == py


def _fmu_slave(fmu: Path, tmp: Path, name: str):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(fmu))
    slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu), str(tmp / name)),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    return slave, {v.name: v.valueReference for v in md.modelVariables}


def test_c_observer_steps_like_observer_velocity(fmu_dir, tmp_path, params):
    """The C FMU driven through FMI against observer.velocity on the same random encoder and acceleration
    sequence: identical doubles at every sample (same operations in the same order)."""
    import dataclasses

    from observer.velocity import VelocityObserver

    q0 = np.array([0.1, 1.2, -1.7])
    observer = dataclasses.replace(params.robot("A255").observer, qhat_start_rad=tuple(q0))
    block = VelocityObserver(observer)
    h = observer.sample_time_s
    slave, vr = _fmu_slave(fmu_dir / C_OBSERVER_FMU, tmp_path, "observer")
    slave.instantiate()
    slave.setReal([vr["Lambda_z_per_s"], vr["k_d_per_s"], vr["sample_time_s"]],
                  [observer.Lambda_z_per_s, observer.k_d_per_s, h])
    slave.setReal([vr[f"qhat_start_rad[{j + 1}]"] for j in range(3)], list(q0))
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    q_vr, a_vr = [vr[f"q[{j + 1}]"] for j in range(3)], [vr[f"qrdd[{j + 1}]"] for j in range(3)]
    out_vr = [vr[f"{n}[{j + 1}]"] for n in ("qhat", "qhatdot", "qodot") for j in range(3)]
    rng = np.random.default_rng(11)
    q = q0.copy()
    for k in range(300):
        q = q + rng.normal(0.0, 1e-3, 3)
        qrdd = rng.normal(0.0, 2.0, 3)
        slave.setReal(q_vr, list(q))
        slave.setReal(a_vr, list(qrdd))
        expected = np.concatenate(block.outputs(q))
        np.testing.assert_array_equal(np.array(slave.getReal(out_vr)), expected, err_msg=f"sample {k}")
        slave.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
        block.update(q, qrdd)
    with pytest.raises(Exception, match=r"status 3 \(error\)"):  # a step other than the sample time is refused
        slave.doStep(currentCommunicationPoint=300 * h, communicationStepSize=2 * h)
    slave.terminate()
    slave.freeInstance()


def swap_component_source(ssp: Path, out_dir: Path, component: str, fmu: Path) -> Path:
    """The edit docs/third_party_block.md describes: unpack the archive, add the FMU under resources/,
    point the component's ``source`` at it. Nothing but the system file changes."""
    with zipfile.ZipFile(ssp) as zf:
        zf.extractall(out_dir)
    (out_dir / "resources" / fmu.name).write_bytes(fmu.read_bytes())
    ssd = out_dir / "SystemStructure.ssd"
    text = ssd.read_text(encoding="utf-8")
    old = f'<ssd:Component name="{component}" source="resources/{PY_OBSERVER_FMU}"'
    assert text.count(old) == 1, f"{ssd} has no component {component} of {PY_OBSERVER_FMU}"
    ssd.write_text(text.replace(old, f'<ssd:Component name="{component}" source="resources/{fmu.name}"'),
                   encoding="utf-8")
    return out_dir


def test_circle_with_c_observer_equals_all_python_run(fmu_dir, tmp_path):
    ssp = tmp_path / "circle.ssp"
    subprocess.run([sys.executable, "-m", "coopfmu", "export-ssp", "circle", str(ssp), "--fmu-dir", str(fmu_dir)],
                   check=True, capture_output=True, timeout=300)
    swapped = swap_component_source(ssp, tmp_path / "circle_c", SWAPPED_COMPONENT, fmu_dir / C_OBSERVER_FMU)
    runs = {"python": ssp, "c": swapped}
    procs = {k: subprocess.Popen([sys.executable, "-m", "coopfmu", "run", str(target), "--out", str(tmp_path / k),
                                  "--stop-time", str(STOP_TIME_S)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                 text=True, encoding="utf-8") for k, target in runs.items()}
    for k, proc in procs.items():  # both at once: two cores
        out, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, f"run with the {k} observer failed:\n{out}\n{err}"
    import json
    summary_c = json.loads((tmp_path / "c" / "summary.json").read_text(encoding="utf-8"))
    assert summary_c["components"][SWAPPED_COMPONENT]["fmu"].endswith(C_OBSERVER_FMU)
    py, c = read_csv(tmp_path / "python" / "results.csv"), read_csv(tmp_path / "c" / "results.csv")
    assert list(py) == list(c) and len(py["time"]) == round(STOP_TIME_S / 0.009) + 1
    observed = [n for n in c if n.startswith(f"{SWAPPED_COMPONENT}.")]
    assert len(observed) == 9  # the C observer's outputs are recorded like the Python one's
    worst = max(float(np.max(np.abs(c[n] - py[n]))) for n in py)
    assert worst <= EQUIVALENCE_TOL, f"largest difference {worst:.3g} over {len(py)} columns"
