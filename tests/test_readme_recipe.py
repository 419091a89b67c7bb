"""README "Adding a scenario", followed word for word: its files written into a temporary folder, its
commands run there (``coopfmu`` as ``python -m coopfmu``, the same command).

The one step emulated is ``pip install -e .``: it would register the package's entry point by writing the
distribution's metadata; the test writes that metadata itself (``<name>-<version>.dist-info`` with the
``entry_points.txt`` of the README's ``pyproject.toml``) beside the package, on the ``PYTHONPATH``. Every other
command is the README's, and an existing test that iterates the registered scenarios (the one a new scenario
with another step used to break) runs with the new scenario registered.
"""
from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from coopfmu.results import read_csv

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"


def recipe() -> tuple[dict[str, str], list[str]]:
    """The recipe's files ({path: text}, the path on each block's first comment line) and shell commands."""
    text = README.read_text(encoding="utf-8").split("<!-- recipe -->", 1)[1].split("<!-- /recipe -->", 1)[0]
    files, commands = {}, []
    for lang, body in re.findall(r"```(\w+)\n(.*?)```", text, flags=re.S):
        if lang == "sh":
            commands += [line for line in body.splitlines() if line.strip()]
            continue
        path = re.match(r"#\s*([\w./-]+)", body).group(1).rstrip(":")
        files[path] = body
    return files, commands


def install(project: Path) -> None:
    """What ``pip install -e .`` leaves for importlib.metadata: the distribution's metadata and entry points."""
    meta = tomllib.loads((project / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    info = project / f"{meta['name'].replace('-', '_')}-{meta['version']}.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {meta['name']}\nVersion: {meta['version']}\n",
                                   encoding="utf-8")
    lines = []
    for group, points in meta.get("entry-points", {}).items():
        lines += [f"[{group}]", *(f"{name} = {target}" for name, target in points.items()), ""]
    (info / "entry_points.txt").write_text("\n".join(lines), encoding="utf-8")


@pytest.fixture(scope="module")
def project(tmp_path_factory):
    """The README's package written and its commands run in a fresh folder: (folder, environment)."""
    folder = tmp_path_factory.mktemp("recipe")
    files, commands = recipe()
    assert set(files) == {"arm_drop/arm_drop.toml", "arm_drop/__init__.py", "pyproject.toml"}, sorted(files)
    for path, text in files.items():
        (folder / path).parent.mkdir(parents=True, exist_ok=True)
        (folder / path).write_text(text, encoding="utf-8")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(folder), os.environ.get("PYTHONPATH")]))}
    assert commands[0] == "python3 -m pip install -e .", commands
    install(folder)
    for line in commands[1:]:
        words = shlex.split(line)
        assert words[0] == "coopfmu", line
        proc = subprocess.run([sys.executable, "-m", "coopfmu", *words[1:]], cwd=str(folder), env=env,
                              capture_output=True, text=True, encoding="utf-8", timeout=600)
        assert proc.returncode == 0, f"{line}\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return folder, env


def test_export_ssp_binds_the_scenario_typed_values(project):
    from master.ssp import read_ssp

    folder, _ = project
    spec = read_ssp(folder / "arm_drop.ssp")
    try:
        (arm,) = spec.components
        bound = {p.name: p.value for p in arm.parameters}
        assert [bound[f"q_start_rad[{j}]"] for j in (1, 2, 3)] == [0.0, 1.2, -1.4]      # the file's values
        # the arm at the system's base step: no step hint of its own (master/README.md)
        assert bound["internal_step_s"] == 0.0005 and arm.step_size is None and spec.step_size == 0.002
        assert bound["motor.gear_ratio"] == 100.0 and bound["robot.index"] == 1         # the block's own defaults
    finally:
        spec.cleanup()


def test_run_starts_where_bound_and_the_arm_falls(project):
    folder, _ = project
    for run, q2_start in (("drop", 1.2), ("drop_high", 1.5)):
        data = read_csv(folder / "runs" / run / "results.csv")
        np.testing.assert_allclose(data["time"], np.arange(251) * 0.002, rtol=0, atol=1e-12)
        assert data["arm.q[2]"][0] == q2_start and data["arm.qdot_true[2]"][0] == 0.0   # released at rest there
        # amplifiers off: the currents that held gravity decay with the 1 ms current loop, then the arm falls
        assert np.max(np.abs(data["arm.current[2]"][data["time"] > 0.02])) < 1e-6 * np.abs(data["arm.current[2]"][0])
        q2 = data["arm.q[2]"]
        assert q2[-1] < q2[0] - 0.1 and np.all(np.diff(q2[:50]) <= 0.0)
        summary = json.loads((folder / "runs" / run / "summary.json").read_text(encoding="utf-8"))
        assert summary["scenario"] == "arm-drop" and summary["status"] == "completed"
        assert summary["drop_q2_rad"] == pytest.approx(q2[0] - q2[-1], rel=1e-12)


def test_compare_tabulates_both_runs(project):
    folder, _ = project
    comparison = json.loads((folder / "runs" / "comparison.json").read_text(encoding="utf-8"))
    values = comparison["indices"]["run"]["drop_q2_rad"]
    assert set(values) == {"drop", "drop_high"} and comparison["reference"] == "drop"
    assert comparison["relative_change_pct"]["run"]["drop_q2_rad"]["drop_high"] == pytest.approx(
        100.0 * (values["drop_high"] - values["drop"]) / values["drop"], rel=1e-12)


def test_sweep_runs_every_point_and_the_internal_step_converges(project):
    folder, _ = project
    lines = (folder / "runs" / "sweep" / "runs.csv").read_text(encoding="utf-8").splitlines()
    header, rows = lines[0].split(","), [dict(zip(lines[0].split(","), line.split(","))) for line in lines[1:]]
    assert "arm.internal_step_s" in header and "drop_q2_rad" in header
    assert sorted(float(r["arm.internal_step_s"]) for r in rows) == [0.0005, 0.001]
    assert all(r["status"] == "ok" for r in rows), rows
    drops = [float(r["drop_q2_rad"]) for r in rows]
    # RK4 at 0.5 ms and 1 ms agree: the drop converges with the step. While the joints start from rest the smoothed
    # Coulomb term (v_s = 0.01 rad/s) is stiff and RK4 loses order (tests/test_reference.py: >= 2.5), so the bound
    # is 1e-5 of the drop (measured: 1.0e-6)
    assert abs(drops[0] - drops[1]) < 1e-5 * abs(drops[0])


def test_a_step_size_for_the_scenario_is_refused_naming_its_own_parameter_file(project):
    """Its steps are parameters of its own file (issue 17: --step-size for a scenario is refused, not ignored),
    which is not one of foundation/data/."""
    folder, env = project
    proc = subprocess.run([sys.executable, "-m", "coopfmu", "run", "arm-drop", "--step-size", "0.001", "--out",
                           "runs/stepped"], cwd=str(folder), env=env, capture_output=True, text=True,
                          encoding="utf-8", timeout=120)
    assert proc.returncode == 2 and f"parameters of {folder / 'arm_drop' / 'arm_drop.toml'}:" in proc.stderr, \
        proc.stderr
    assert not (folder / "runs" / "stepped").exists()


def test_the_test_that_iterates_the_registered_scenarios_still_passes(project):
    folder, env = project
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                           "tests/test_native_host.py::test_each_scenario_steps_each_component_as_its_bound_"
                           "parameters_allow"], cwd=str(REPO), env=env, capture_output=True, text=True,
                          encoding="utf-8", timeout=900)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    listed = subprocess.run([sys.executable, "-c", "from coopfmu.scenarios import scenario_names; "
                             "print(scenario_names())"], env=env, capture_output=True, text=True, encoding="utf-8")
    assert "arm-drop" in listed.stdout, listed.stdout + listed.stderr


@pytest.mark.parametrize("package", ["foundation", "plant", "controller", "observer", "fmus", "coopfmu",
                                     "coopfmu/scenarios"])
def test_the_readme_folder_table_names_every_module(package):
    """README "Folders": every module and sub-folder of the packages above the master is named in its row."""
    text = README.read_text(encoding="utf-8").split("## Folders", 1)[1].split("## Architecture", 1)[0]
    row = next(line for line in text.splitlines() if line.startswith(f"| `{package}/` |"))
    folder = REPO / package
    names = [p.name for p in folder.glob("*.py") if p.name != "__init__.py" or package == "coopfmu/scenarios"]
    names += [f"{p.name}/" for p in folder.iterdir() if p.is_dir() and p.name != "__pycache__"
              and not (package == "coopfmu" and p.name == "scenarios")]
    missing = [n for n in names if f"`{n}`" not in row and not (n.endswith("_fmu.py") and "`*_fmu.py`" in row)]
    assert not missing, f"README's {package}/ row does not name {missing}"
