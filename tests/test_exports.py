"""Every export is valid SSP 1.0 and the single-rate and container exports run unchanged in engines that give every
component one step (issue 16, items 2 and 3).

Checked against the SSP 1.0 XSD fmpy ships (``fmpy.ssp.ssd.validate_tree``, what ``fmpy.ssp`` applies when it
reads a file), for every scenario and every export option that changes the file's structure: the rate
(multi/uniform), the mechanics (separate/container, circle), the feedthrough annotation (resolve/delay) and
the sensing mode (uncertain-length); the default export also through ``coopfmu export-ssp`` itself.
"""
from __future__ import annotations

import itertools
import math
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from fmpy.ssp.ssd import read_ssd, validate_tree
from lxml import etree

from coopfmu.scenarios import get_scenario
from master import ComponentSpec, SystemSpec, read_ssp, write_ssp
from master.ssp import NS, OMS_ANNOTATION_TYPE

CIRCLE_OPTIONS = [dict(zip(("rate", "mechanics", "feedthrough"), combo)) for combo in
                  itertools.product(("multi", "uniform"), ("separate", "container"), ("resolve", "delay"))]
UNCERTAIN_LENGTH_OPTIONS = [dict(zip(("rate", "sensing", "feedthrough"), combo)) for combo in
                            itertools.product(("multi", "uniform"), ("oracle", "force"), ("resolve", "delay"))]
CASES = ([("circle", o) for o in CIRCLE_OPTIONS] + [("uncertain-length", o) for o in UNCERTAIN_LENGTH_OPTIONS])


@pytest.fixture(scope="module")
def fmu_dir(own_fmu_dir) -> Path:
    return own_fmu_dir


def _ssd(ssp: Path) -> etree._Element:
    with zipfile.ZipFile(ssp) as zf:
        return etree.fromstring(zf.read("SystemStructure.ssd"))


def _export(fmu_dir: Path, out: Path, scenario: str, options: dict[str, str]) -> Path:
    sc = get_scenario(scenario)
    params = sc.load_params([f"{k}={v}" for k, v in options.items()])
    return write_ssp(out, sc.system(params, fmu_dir))


def _single_rate(scenario: str, options: dict[str, str]) -> bool:
    return scenario == "uncertain-length" or options["rate"] == "uniform" or options["mechanics"] == "container"


@pytest.mark.parametrize("scenario, options", CASES, ids=[f"{s}-{'-'.join(o.values())}" for s, o in CASES])
def test_every_export_is_valid_ssp_1_0(fmu_dir, tmp_path, scenario, options):
    ssp = _export(fmu_dir, tmp_path / "system.ssp", scenario, options)
    root = _ssd(ssp)
    validate_tree(root, "SystemStructureDescription.xsd")  # raises, listing every violation
    read_ssd(str(ssp), validate=True)                      # and fmpy.ssp reads it
    spec = read_ssp(ssp)  # our reader reads back what the writer wrote
    try:
        assert spec.feedthrough == options["feedthrough"] and spec.algorithm == "jacobi"
    finally:
        spec.cleanup()
    # OMSimulator's fixed-step master is the first annotation of ssd:System, with the base step
    first = root.find("ssd:System/ssd:Annotations/ssc:Annotation", NS)
    assert first is not None and first.get("type") == OMS_ANNOTATION_TYPE
    master = first.find("oms:Annotations/oms:SimulationInformation/oms:FixedStepMaster", NS)
    base = float(root.find("ssd:DefaultExperiment/ssd:Annotations/ssc:Annotation/osp:Algorithm/"
                           "osp:FixedStepAlgorithm", NS).get("baseStepSize"))
    assert float(master.get("stepSize")) == base
    # what OMSimulator rejects appears nowhere: String connectors and bindings
    assert root.findall(".//ssc:String", NS) == [] and root.findall(".//ssv:String", NS) == []
    stop = float(root.find("ssd:DefaultExperiment", NS).get("stopTime"))
    assert math.isclose(stop / base, round(stop / base), rel_tol=0, abs_tol=1e-9)  # the stop time is on the grid
    hints = root.findall("ssd:System/ssd:Elements/ssd:Component/ssd:Annotations", NS)
    if _single_rate(scenario, options):  # every component at the base step: no component annotation at all
        assert hints == []
    else:  # the multi-rate circle: controllers and observers at 9 ms, plants and contact at the 1 ms base step
        steps = {c.get("name"): c.find("ssd:Annotations/ssc:Annotation/osp:StepSizeHint", NS)
                 for c in root.findall("ssd:System/ssd:Elements/ssd:Component", NS)}
        assert {name for name, hint in steps.items() if hint is not None} == {
            f"{kind}_{robot}" for kind in ("observer", "controller") for robot in ("A465", "A255")}


def test_export_ssp_writes_the_uniform_export_from_the_command_line(fmu_dir, tmp_path):
    target = tmp_path / "circle_uniform.ssp"
    proc = subprocess.run([sys.executable, "-m", "coopfmu", "export-ssp", "circle", "--rate", "uniform", str(target),
                           "--fmu-dir", str(fmu_dir)], capture_output=True, text=True, encoding="utf-8", timeout=300)
    assert proc.returncode == 0, proc.stderr
    root = _ssd(target)
    validate_tree(root, "SystemStructureDescription.xsd")
    components = root.findall("ssd:System/ssd:Elements/ssd:Component", NS)
    assert len(components) == 7 and root.findall(".//ssd:Component/ssd:Annotations", NS) == []
    assert float(root.find(".//osp:FixedStepAlgorithm", NS).get("baseStepSize")) == 0.001


def test_choices_travel_as_integer_bindings(fmu_dir, tmp_path):
    """controller.variant = baseline is bound as the Integer 1 its FMU documents (law.variant), and the plant
    names its robot by the Integer robot.index."""
    ssp = _export(fmu_dir, tmp_path / "baseline.ssp", "circle", {"rate": "uniform", "controller": "baseline"})
    spec = read_ssp(ssp)
    try:
        bound = {(c.name, p.name): (p.type, p.value) for c in spec.components for p in c.parameters}
    finally:
        spec.cleanup()
    assert bound[("controller_A465", "law.variant")] == ("Integer", 1)
    assert bound[("plant_A255", "robot.index")] == ("Integer", 2)
    from fmpy import read_model_description
    md = read_model_description(str(fmu_dir / "CoopfmuHybridController.fmu"))
    variant = next(v for v in md.modelVariables if v.name == "law.variant")
    assert variant.type == "Integer" and "1 = baseline, 2 = proposed" in variant.description
    assert (variant.min, variant.max) == ("1", "2") or (variant.min, variant.max) == (1, 2)


def test_the_reader_reads_the_earlier_feedthrough_annotation(tmp_path, built_fmus):
    """Files written before cf:Master held cf:Algorithm and cf:Feedthrough directly in the annotation (not valid
    SSP 1.0, but ours): they are still read."""
    spec = SystemSpec(components=[ComponentSpec("p", str(built_fmus["CoopfmuPlant"]), use_start_values="all")],
                      stop_time=0.009, step_size=0.001, algorithm="gauss-seidel", feedthrough="delay")
    ssp = write_ssp(tmp_path / "new.ssp", spec)
    with zipfile.ZipFile(ssp) as zf:
        members = {name: zf.read(name) for name in zf.namelist()}
    root = etree.fromstring(members["SystemStructure.ssd"])
    master = root.find(".//cf:Master", NS)
    annotation = master.getparent()
    for child in list(master):
        annotation.append(child)
    annotation.remove(master)
    members["SystemStructure.ssd"] = etree.tostring(root, xml_declaration=True, encoding="UTF-8")
    old = tmp_path / "old.ssp"
    with zipfile.ZipFile(old, "w") as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    with pytest.raises(Exception, match="Failed to validate"):
        validate_tree(_ssd(old), "SystemStructureDescription.xsd")
    for path in (ssp, old):
        read = read_ssp(path)
        try:
            assert (read.algorithm, read.feedthrough) == ("gauss-seidel", "delay"), path.name
        finally:
            read.cleanup()


def test_export_ssp_refuses_an_existing_file_unless_overwrite(fmu_dir, tmp_path, capsys):
    """As ``--out`` folders: an existing .ssp is never replaced silently; ``--overwrite`` replaces it whole."""
    from coopfmu.cli import main
    target = tmp_path / "circle.ssp"
    assert main(["export-ssp", "circle", str(target), "--fmu-dir", str(fmu_dir)]) == 0
    multi_rate = target.read_bytes()
    capsys.readouterr()
    assert main(["export-ssp", "circle", "--rate", "uniform", str(target), "--fmu-dir", str(fmu_dir)]) == 2
    err = capsys.readouterr().err
    assert f"coopfmu: output file: {target} exists: give --overwrite to replace it" in err
    assert target.read_bytes() == multi_rate, "the refused export left the file as it was"
    assert main(["export-ssp", "circle", "--rate", "uniform", str(target), "--fmu-dir", str(fmu_dir),
                 "--overwrite"]) == 0
    assert float(_ssd(target).find(".//osp:FixedStepAlgorithm", NS).get("baseStepSize")) == 0.001  # the new one
    assert sorted(p.name for p in tmp_path.iterdir()) == ["circle.ssp"]  # nothing .tmp beside it
    for bad, says in ((str(tmp_path), "is a folder"), ("", "the output file is empty")):
        assert main(["export-ssp", "circle", bad, "--fmu-dir", str(fmu_dir), "--overwrite"]) == 2
        assert says in capsys.readouterr().err
