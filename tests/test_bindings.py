"""A scenario's SSP bindings come from its typed parameters, built once from one read of its file.

``coopfmu export-ssp`` of the circle reads ``circle.toml`` once and builds two RobotModels (one per arm: the
grasp equilibrium and the reachability check share them), also when it builds the FMUs first; the probe
adapters of before built 23 and read the file 47 times (20 and 27 with the FMUs current). Every FMU
parameter is bound, from the typed values, to the value the file gives.
"""
from __future__ import annotations

import builtins
import io
from pathlib import Path

import pytest

import plant.robot
from coopfmu.cli import main
from coopfmu.scenarios import get_scenario
from fmus.ports import parameter_scalars
from master.ssp import read_ssp


@pytest.fixture
def counted(monkeypatch):
    """{"RobotModel": constructions, "<file>.toml": text reads} while the test runs. (The build's staleness
    check hashes the bytes of every file the FMUs ship, the data files too: a binary read, not a parameter
    read, and not counted.)"""
    counts: dict[str, int] = {"RobotModel": 0}
    init = plant.robot.RobotModel.__init__

    def counting_init(self, *args, **kwargs):
        counts["RobotModel"] += 1
        init(self, *args, **kwargs)

    real_open = io.open

    def counting_open(file, mode="r", *args, **kwargs):
        if isinstance(file, (str, Path)) and str(file).endswith(".toml") and "b" not in mode:
            counts[Path(file).name] = counts.get(Path(file).name, 0) + 1
        return real_open(file, mode, *args, **kwargs)

    monkeypatch.setattr(plant.robot.RobotModel, "__init__", counting_init)
    monkeypatch.setattr(io, "open", counting_open)
    monkeypatch.setattr(builtins, "open", counting_open)
    return counts


@pytest.mark.parametrize("scenario, file, models", [("circle", "circle.toml", 2),
                                                    ("uncertain-length", "uncertain_length.toml", 0)])
def test_export_ssp_reads_the_file_once_and_builds_the_robot_models_once(built_fmus, tmp_path, counted, scenario,
                                                                         file, models):
    fmu_dir = next(iter(built_fmus.values())).parent   # current: nothing to build
    assert main(["export-ssp", scenario, str(tmp_path / "system.ssp"), "--fmu-dir", str(fmu_dir)]) == 0
    assert counted == {"RobotModel": models, file: 1}, counted


def test_export_ssp_that_builds_the_fmus_first_reads_nothing_more(tmp_path, counted):
    assert main(["export-ssp", "circle", str(tmp_path / "circle.ssp"), "--fmu-dir", str(tmp_path / "fmus")]) == 0
    assert sorted(p.name for p in (tmp_path / "fmus").glob("*.fmu")) == sorted(
        f"{m}.fmu" for m in get_scenario("circle").fmu_models)
    assert counted == {"RobotModel": 2, "circle.toml": 1}, counted


def test_every_binding_is_the_typed_value_of_its_file_key(built_fmus, tmp_path):
    """The exported circle binds every parameter of every FMU (the FMU's own defaults never matter) to the
    scenario's typed values, which hold the file's values: spot checks of each block against the file."""
    sc = get_scenario("circle")
    params = sc.load_params(["robots.A255.motor.gear_efficiency=0.9", "object.mass_kg=0.5"])
    fmu_dir = next(iter(built_fmus.values())).parent
    spec = read_ssp(__import__("master").write_ssp(tmp_path / "circle.ssp", sc.system(params, fmu_dir)))
    try:
        bound = {c.name: {p.name: p.value for p in c.parameters} for c in spec.components}
        for robot in params.robots:
            for component, values in ((f"plant_{robot.name}", robot.plant), (f"observer_{robot.name}", robot.observer),
                                      (f"controller_{robot.name}", robot.controller)):
                assert bound[component] == {s.name: s.start for s in parameter_scalars(values)}, component
        assert bound["plant_A255"]["motor.gear_efficiency"] == 0.9 and bound["plant_A465"]["motor.gear_efficiency"] == 1.0
        assert bound["controller_A255"]["motor.gear_ratio"] == params["robots"]["A255"]["motor"]["gear_ratio"]
        assert bound["observer_A465"]["k_d_per_s"] == params["robots"]["A465"]["gains"]["k_d_per_s"]
        assert bound["contact"]["object.mass_kg"] == 0.5 and bound["contact"]["sensor2.seed"] == 2
        assert bound["contact"]["object.squeeze_force_N"] == params["task"]["squeeze_force_N"]
        assert [bound["plant_A255"][f"q_start_rad[{j}]"] for j in (1, 2, 3)] == \
            [bound["observer_A255"][f"qhat_start_rad[{j}]"] for j in (1, 2, 3)]
    finally:
        spec.cleanup()
