"""The built FMUs (spec §8.1-§8.2), each loaded by fmpy in a subprocess (tests/fmu_driver.py).

Covers: the modelDescription (fmpy validation, units, descriptions, declared feedthrough, checked against the
FMU's behaviour); equivalence of every FMU with the pure model it wraps; independent instances with their
own parameters; FMU state save/restore and serialization; loading together, alone, and after another FMU
of the same build was deleted; isolation of FMUs built from different sources; and the errors a user can provoke (corrupt archive, broken source, bad value reference, out-of-range
parameter, bad communication step).

The pure models run in this process; the FMUs never do (pythonfmu would load them into this interpreter).
"""
from __future__ import annotations

import json
import math
import os
import re
import shutil
import subprocess
import sys
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.validation import validate_fmu

import dataclasses

from conftest import load_circle
from controller.hybrid import HybridController
from fmus.ports import parameter_scalars
from observer.velocity import VelocityObserver
from plant.arm import ArmPlant
from plant.contact import ObjectContact
from plant.grasp import initial_tool_tips

TESTS = Path(__file__).resolve().parent
REPO = TESTS.parent
DRIVER = TESTS / "fmu_driver.py"

PLANT, CONTACT, OBSERVER, CONTROLLER = ("CoopfmuPlant", "CoopfmuObjectContact", "CoopfmuVelocityObserver",
                                        "CoopfmuHybridController")
ALL = (PLANT, CONTACT, OBSERVER, CONTROLLER)
FMI_ERROR = 3
AXES = ("x", "y", "z")
#: the controller runs from inside the circle motion (t_i = 1 s < t0 < t_f = 11 s), so its references move
CONTROLLER_T0 = 2.0
#: a tight match: the FMUs run the same code as the pure models, only through the FMI mapping
RTOL = ATOL = 1e-12


# --- running the driver ---------------------------------------------------------------------------------
def bindings(values) -> dict[str, Any]:
    """``{FMI parameter: value}`` of a block's typed parameters, as a scenario's SSP binds them."""
    return {s.name: s.start for s in parameter_scalars(values)}


def circle_bindings(model: str) -> dict[str, Any]:
    """What the circle system binds to the A465's instance of ``model`` (the contact: its one instance)."""
    params, a465 = load_circle(), load_circle().robot("A465")
    return bindings({PLANT: a465.plant, CONTACT: params.contact, OBSERVER: a465.observer,
                     CONTROLLER: a465.controller}[model])


def bound(calls: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """``calls`` with every ``init`` of one of our circle FMUs binding the circle scenario's A465 values first
    (as the circle SSP does; the call's own ``parameters`` win): the FMUs' own defaults are the blocks', not a
    scenario's."""
    models: dict[str, str] = {}
    out = []
    for call in calls:
        if call["op"] == "load":
            models[call["id"]] = Path(call["fmu"]).stem
        if call["op"] == "init" and models.get(call["id"]) in ALL:
            call = {**call, "parameters": {**circle_bindings(models[call["id"]]), **call.get("parameters", {})}}
        out.append(call)
    return out


def drive(calls: list[dict[str, Any]], expect_ok: bool = True, timeout: float = 120.0) -> dict[str, Any]:
    """Run ``calls`` (:func:`bound`) in a fresh process; return ``{"results": [...], "logs": {...}}``."""
    calls = bound(calls)
    proc = subprocess.run([sys.executable, str(DRIVER), "-"], input=json.dumps(calls), capture_output=True,
                          text=True, timeout=timeout, cwd=str(TESTS), encoding="utf-8")
    assert proc.returncode == 0, f"driver crashed ({proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    lines = [line for line in proc.stdout.splitlines() if line.strip()]
    assert lines, f"driver printed nothing:\n{proc.stderr[-3000:]}"
    out = json.loads(lines[-1])
    if expect_ok:
        failed = [r for r in out["results"] if not r["ok"]]
        assert not failed, f"FMI call failed: {failed[0]}\nlogs: {_log_text(out)}"
    return out


def drive_many(call_lists: list[list[dict[str, Any]]]) -> list[dict[str, Any]]:
    """Several independent processes at once."""
    with ThreadPoolExecutor(max_workers=4) as pool:
        return list(pool.map(drive, call_lists))


def _log_text(out: dict[str, Any]) -> str:
    return "\n".join(m["message"] for msgs in out["logs"].values() for m in msgs)


def result_of(out: dict[str, Any], op: str, id_: str | None = None, nth: int = 0) -> dict[str, Any]:
    hits = [r for r in out["results"] if r["op"] == op and (id_ is None or r["id"] == id_)]
    return hits[nth]


def rows(out: dict[str, Any], id_: str, nth: int = 0) -> tuple[list[str], np.ndarray]:
    r = result_of(out, "run", id_, nth)
    return r["outputs"], np.array(r["rows"], float)


def run_alone(fmu: Path, seq: list[dict[str, float]], h: float, t0: float = 0.0):
    """One instance of ``fmu`` (bound as the circle binds the A465's) run over ``seq``: (output names, rows,
    {name: column})."""
    out = drive([{"op": "load", "id": "x", "fmu": str(fmu)}, {"op": "init", "id": "x", "start": t0},
                 {"op": "run", "id": "x", "t0": t0, "h": h, "inputs": seq}])
    names, values = rows(out, "x")
    return names, values, {name: values[:, c] for c, name in enumerate(names)}


# --- the pure models, stepped as an FMI master steps the FMUs ---------------------------------------------
def grid(t0: float, h: float, k: int) -> float:
    """t_k on the communication grid, formed as the driver forms it."""
    return t0 + k * h


def plant_values(plant: ArmPlant) -> dict[str, float]:
    """Spec §8.1 outputs of one arm from the pure model."""
    o = plant.outputs()
    values: dict[str, float] = {}
    for j in range(3):
        for key, name in (("q", "q"), ("qdot_true", "qdot_true"), ("current", "current"), ("tau", "tau")):
            values[f"{name}[{j + 1}]"] = float(o[key][j])
    for a, axis in enumerate(AXES):
        values[f"ee_{axis}"] = float(o["ee"][a])
        values[f"ee_v{axis}"] = float(o["ee_v"][a])
    return values


def contact_values(block: ObjectContact) -> dict[str, float]:
    F_c, lam, delta, slip, x_o, v_o = block.outputs()
    values: dict[str, float] = {}
    for i in (1, 2):
        for a, axis in enumerate(AXES):
            values[f"r{i}_Fc_{axis}"] = float(F_c[i - 1][a])
        values[f"r{i}_lambda"] = float(lam[i - 1])
        values[f"r{i}_pen"] = float(delta[i - 1])
        values[f"r{i}_slip"] = float(slip[i - 1])
    for a, axis in enumerate(AXES):
        values[f"obj_{axis}"] = float(x_o[a])
        values[f"obj_v{axis}"] = float(v_o[a])
    return values


def vec(inputs: dict[str, float], name: str) -> np.ndarray:
    return np.array([inputs[f"{name}[{j + 1}]"] for j in range(3)])


def q_start(params, name: str) -> np.ndarray:
    """The robot's joint angles at the grasp equilibrium (what the circle system starts its plant at)."""
    return np.array(params.robot(name).plant.q_start_rad)


def pure_plant_rows(params, name: str, q0, inputs: list[dict[str, float]], h: float, names: list[str]) -> np.ndarray:
    plant = ArmPlant(dataclasses.replace(params.robot(name).plant, q_start_rad=tuple(np.asarray(q0, float))))
    u, F = np.zeros(3), np.zeros(3)
    out = []
    for step_inputs in inputs:
        u = np.array([step_inputs.get(f"u[{j + 1}]", u[j]) for j in range(3)])
        F = np.array([step_inputs.get(f"Fc_{a}", F[k]) for k, a in enumerate(AXES)])
        out.append([plant_values(plant)[n] for n in names])
        plant.command_V, plant.contact_force_N = u, F
        plant.step(h)
    out.append([plant_values(plant)[n] for n in names])
    return np.array(out)


def pure_contact_rows(params, inputs: list[dict[str, float]], h: float, names: list[str]) -> np.ndarray:
    block = ObjectContact.of(params.contact)
    out = []
    for step_inputs in inputs:
        x = [[step_inputs[f"r{i}_ee_{a}"] for a in AXES] for i in (1, 2)]
        v = [[step_inputs[f"r{i}_ee_v{a}"] for a in AXES] for i in (1, 2)]
        block.set_tips(np.array(x), np.array(v))
        out.append([contact_values(block)[n] for n in names])
        block.step(h)
    out.append([contact_values(block)[n] for n in names])
    return np.array(out)


def pure_observer_rows(params, q0, inputs: list[dict[str, float]], names: list[str]) -> np.ndarray:
    observer = VelocityObserver(dataclasses.replace(params.robot("A465").observer,
                                                    qhat_start_rad=tuple(np.asarray(q0, float))))
    out = []

    def values(q):
        qhat, qhatdot, qodot = observer.outputs(q)
        d = {}
        for j in range(3):
            d[f"qhat[{j + 1}]"], d[f"qhatdot[{j + 1}]"], d[f"qodot[{j + 1}]"] = qhat[j], qhatdot[j], qodot[j]
        return [float(d[n]) for n in names]

    for step_inputs in inputs:
        q, qrdd = vec(step_inputs, "q"), vec(step_inputs, "qrdd")
        out.append(values(q))
        observer.update(q, qrdd)
    out.append(values(q))
    return np.array(out)


def pure_controller_rows(params, inputs: list[dict[str, float]], t0: float, h: float, names: list[str]) -> np.ndarray:
    controller = HybridController(params.robot("A465").controller)
    out = []

    def values(t, step_inputs):
        o = controller.outputs(t, vec(step_inputs, "q"), step_inputs["lambda"], vec(step_inputs, "qhat"),
                               vec(step_inputs, "qhatdot"), vec(step_inputs, "qodot"))
        d = {"lambda_d": o.lambda_d_N, "dF": o.dF_N_s}
        for j in range(3):
            d[f"u[{j + 1}]"], d[f"qrdd[{j + 1}]"] = o.u_V[j], o.qrdd_rad_s2[j]
            d[f"tau_cmd[{j + 1}]"], d[f"usat[{j + 1}]"] = o.tau_cmd_N_m[j], float(o.usat[j])
        for a, axis in enumerate(AXES):
            d[f"xd_{axis}"] = o.x_d_m[a]
        return [float(d[n]) for n in names]

    for k, step_inputs in enumerate(inputs):
        out.append(values(grid(t0, h, k), step_inputs))
        controller.update(h, step_inputs["lambda"])
    out.append(values(grid(t0, h, len(inputs)), inputs[-1]))
    return np.array(out)


# --- input sequences ---------------------------------------------------------------------------------------
def balancing_command(params, name: str, q0) -> np.ndarray:
    """Amplifier command (mode C) whose current balances gravity at rest: i = g(q0) / (eta r K_t) (§2.1, §3.6)."""
    m = params.robot(name).plant.motor
    g = params.robot(name).plant.rigid_body_model().gravity(np.asarray(q0, float))
    return g / (m.gear_efficiency * m.gear_ratio * m.torque_constant_N_m_per_A) / m.amp_gain_A_per_V


def plant_inputs(params, name: str, n: int, h: float, amplitude_V: float = 0.3) -> list[dict[str, float]]:
    """Sinusoidal commands about the balancing command; a contact force set once and then held."""
    q0 = q_start(params, name)
    u_eq = balancing_command(params, name, q0)
    sigma = -1.0 if params.robot(name).index == 1 else 1.0
    seq = []
    for k in range(n):
        t = k * h
        step = {f"u[{j + 1}]": float(u_eq[j] + amplitude_V * math.sin(2 * math.pi * t / 0.45 + j)) for j in range(3)}
        if k == 0:   # pressed by the object along n_i and carrying half its weight, then held
            step.update({"Fc_x": 10.0 * sigma, "Fc_y": 0.3, "Fc_z": -1.962})
        seq.append(step)
    return seq


TIP_AMPLITUDE_M, TIP_PERIOD_S = 0.01, 0.9


def tip_offset(t: float) -> tuple[np.ndarray, np.ndarray]:
    """Common translation of both tool tips in the y-z plane, starting from rest, and its velocity."""
    w = 2 * math.pi / TIP_PERIOD_S
    a = TIP_AMPLITUDE_M
    return (np.array([0.0, a * (1 - math.cos(w * t)), a * math.sin(w * t) ** 2]),
            np.array([0.0, a * w * math.sin(w * t), a * w * math.sin(2 * w * t)]))


def contact_inputs(params, n: int, h: float) -> list[dict[str, float]]:
    tips0 = initial_tool_tips(params.contact.object)
    seq = []
    for k in range(n):
        d, v = tip_offset(k * h)
        step = {}
        for i in (1, 2):
            for a, axis in enumerate(AXES):
                step[f"r{i}_ee_{axis}"] = float(tips0[i - 1][a] + d[a])
                step[f"r{i}_ee_v{axis}"] = float(v[a])
        seq.append(step)
    return seq


RAMP_RAD_S = np.array([0.2, -0.1, 0.15])


def observer_inputs(params, n: int, h: float) -> list[dict[str, float]]:
    """Encoder readings of joints moving at constant speed; the nominal acceleration is then zero."""
    q0 = q_start(params, "A465")
    seq = []
    for k in range(n):
        q = q0 + RAMP_RAD_S * (k * h)
        step = {f"q[{j + 1}]": float(q[j]) for j in range(3)}
        step.update({f"qrdd[{j + 1}]": 0.0 for j in range(3)})
        seq.append(step)
    return seq


def controller_inputs(params, n: int, t0: float, h: float) -> list[dict[str, float]]:
    """Near the reference (joint offsets of a few mrad), observer signals near its velocity, a varying force."""
    task = params.circle_task()
    lam_d = params["task"]["squeeze_force_N"]
    seq = []
    for k in range(n):
        t = grid(t0, h, k)
        ref = task.robot_reference("A465", t)
        off = 2e-3 * np.array([math.sin(7 * t), math.cos(5 * t), math.sin(3 * t)])
        step = {"lambda": float(lam_d + 0.8 * math.sin(2 * math.pi * t / 0.05))}
        for j in range(3):
            step[f"q[{j + 1}]"] = float(ref.q_d[j] + off[j])
            step[f"qhat[{j + 1}]"] = float(ref.q_d[j] + 0.9 * off[j])
            step[f"qhatdot[{j + 1}]"] = float(ref.qd_dot[j] + 0.01 * j)
            step[f"qodot[{j + 1}]"] = float(ref.qd_dot[j] - 0.005 * j)
        seq.append(step)
    return seq


@pytest.fixture(scope="module")
def h(params) -> float:
    return float(params["cell"]["sample_time_s"])


def start_time(model: str) -> float:
    return CONTROLLER_T0 if model == CONTROLLER else 0.0


def inputs_for(model: str, params, n: int, h: float) -> list[dict[str, float]]:
    if model == PLANT:
        return plant_inputs(params, "A465", n, h)
    if model == CONTACT:
        return contact_inputs(params, n, h)
    if model == OBSERVER:
        return observer_inputs(params, n, h)
    return controller_inputs(params, n, start_time(model), h)


def vendor_name(fmu: Path) -> str:
    """The hashed package the FMU ships its sources under (``resources/coopfmu_<hash>/``)."""
    with zipfile.ZipFile(fmu) as zf:
        names = {n.split("/")[1] for n in zf.namelist() if n.startswith("resources/coopfmu_") and n.count("/") >= 2}
    assert len(names) == 1, names
    return names.pop()


def assert_rows_close(fmu: np.ndarray, pure: np.ndarray, names: list[str], what: str) -> None:
    assert fmu.shape == pure.shape, (fmu.shape, pure.shape)
    bad = ~np.isclose(fmu, pure, rtol=RTOL, atol=ATOL)
    if bad.any():
        k, c = np.argwhere(bad)[0]
        raise AssertionError(f"{what}: {names[c]} at row {k}: FMU {fmu[k, c]!r} != pure model {pure[k, c]!r} "
                             f"({bad.sum()} mismatches)")


# =============================================================================================================
# 1. modelDescription: validation, units, descriptions, ModelStructure
# =============================================================================================================
SPEC_UNITS = {  # spec §8.1 port units
    PLANT: {r"u\[\d\]": "V", r"Fc_[xyz]": "N", r"q\[\d\]": "rad", r"qdot_true\[\d\]": "rad/s", r"ee_[xyz]": "m",
            r"ee_v[xyz]": "m/s", r"current\[\d\]": "A", r"tau\[\d\]": "N.m"},
    CONTACT: {r"r\d_ee_[xyz]": "m", r"r\d_ee_v[xyz]": "m/s", r"r\d_Fc_[xyz]": "N", r"r\d_lambda": "N",
              r"r\d_pen": "m", r"r\d_slip": "1", r"obj_[xyz]": "m", r"obj_v[xyz]": "m/s"},
    OBSERVER: {r"q\[\d\]": "rad", r"qrdd\[\d\]": "rad/s2", r"qhat\[\d\]": "rad", r"qhatdot\[\d\]": "rad/s",
               r"qodot\[\d\]": "rad/s"},
    CONTROLLER: {r"q\[\d\]": "rad", r"lambda": "N", r"qhat\[\d\]": "rad", r"qhatdot\[\d\]": "rad/s",
                 r"qodot\[\d\]": "rad/s", r"u\[\d\]": "V", r"qrdd\[\d\]": "rad/s2", r"xd_[xyz]": "m",
                 r"lambda_d": "N", r"dF": "N.s", r"tau_cmd\[\d\]": "N.m", r"usat\[\d\]": "1"},
}


def expected_dependencies(model: str, inputs: list[str], output: str) -> set[str]:
    """The true direct feedthrough (spec §8.1-§8.2)."""
    if model == PLANT:
        return set()                                     # state only
    if model == CONTACT:
        if output.startswith("obj_"):
            return set()                                 # object state
        robot = output.split("_")[0]                     # contact i: its own tool tip, position and velocity
        return {n for n in inputs if n.startswith(robot + "_ee_")}
    if model == OBSERVER:
        if output.startswith(("qhatdot", "qodot")):
            return {f"q[{j}]" for j in (1, 2, 3)}        # through the innovation q - q_hat
        return set()                                     # q_hat is a state
    if output.startswith(("xd_", "lambda_d", "dF")):
        return set()                                     # time, a parameter, the force integral
    return set(inputs)                                   # u, qrdd, tau_cmd, usat: the whole control law


def test_fmpy_validation_and_coopfmu_validate(built_fmus):
    for model, path in built_fmus.items():
        assert validate_fmu(str(path)) == [], model
    folder = next(iter(built_fmus.values())).parent
    proc = subprocess.run([sys.executable, "-m", "coopfmu.cli", "validate", str(folder)], capture_output=True,
                          text=True, timeout=120, encoding="utf-8")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    for model in ALL:
        assert re.search(rf"^ok\s+.*{model}\.fmu$", proc.stdout, re.M), proc.stdout


def test_units_descriptions_and_model_structure(built_fmus):
    for model in ALL:
        md = read_model_description(str(built_fmus[model]))
        assert md.coSimulation is not None and md.coSimulation.canGetAndSetFMUstate
        assert md.coSimulation.canSerializeFMUstate and not md.coSimulation.canBeInstantiatedOnlyOncePerProcess
        unit_names = {u.name for u in md.unitDefinitions}
        for v in md.modelVariables:
            if v.type == "Real" or v.causality in ("input", "output"):
                assert v.description, f"{model}: {v.name} has no description"
            if v.type == "Real":
                assert v.unit, f"{model}: Real {v.name} has no unit"
                assert v.unit in unit_names, f"{model}: unit {v.unit!r} of {v.name} not in UnitDefinitions"
        ports = [v for v in md.modelVariables if v.causality in ("input", "output")]
        for v in ports:
            expected = [unit for pattern, unit in SPEC_UNITS[model].items() if re.fullmatch(pattern, v.name)]
            assert expected, f"{model}: port {v.name} is not in spec §8.1"
            assert v.unit == expected[0], f"{model}: {v.name} has unit {v.unit!r}, spec §8.1 says {expected[0]!r}"
        inputs = [v.name for v in md.modelVariables if v.causality == "input"]
        outputs = [v.name for v in md.modelVariables if v.causality == "output"]
        assert [u.variable.name for u in md.outputs] == outputs, f"{model}: ModelStructure/Outputs incomplete"
        for unknown in md.outputs:
            assert unknown.dependencies is not None, f"{model}: {unknown.variable.name} declares no dependencies"
            declared = {d.name for d in unknown.dependencies}
            assert declared == expected_dependencies(model, inputs, unknown.variable.name), \
                f"{model}: {unknown.variable.name} declares {sorted(declared)}"


PERTURBATION = {"rad": 1e-3, "rad/s": 1e-2, "rad/s2": 0.1, "m": 1e-4, "m/s": 1e-3, "N": 0.5, "V": 0.1}


def test_declared_feedthrough_matches_behaviour(built_fmus, params, h):
    """Before a step, changing an input changes exactly the outputs declared to depend on it (none for the
    plant), so a master ordering the exchange by the ModelStructure sees the FMU's real behaviour."""
    calls, plan = [], {}
    for model in ALL:
        path = built_fmus[model]
        md = read_model_description(str(path))
        inputs = [v for v in md.modelVariables if v.causality == "input"]
        id_ = model
        start = inputs_for(model, params, 1, h)[0]
        calls += [{"op": "load", "id": id_, "fmu": str(path)},
                  {"op": "init", "id": id_, "start": start_time(model)},
                  {"op": "set", "id": id_, "values": start},
                  {"op": "get", "id": id_}]
        for v in inputs:
            calls += [{"op": "set", "id": id_, "values": {v.name: start[v.name] + PERTURBATION[v.unit]}},
                      {"op": "get", "id": id_},
                      {"op": "set", "id": id_, "values": {v.name: start[v.name]}}]
        plan[model] = (md, [v.name for v in inputs])
    out = drive(calls)
    for model, (md, inputs) in plan.items():
        units = {v.name: v.unit for v in md.modelVariables}
        base = result_of(out, "get", model, 0)["values"]
        affected_by: dict[str, set[str]] = {}
        for n, name in enumerate(inputs):
            perturbed = result_of(out, "get", model, n + 1)["values"]
            for output, value in perturbed.items():
                if value != base[output]:
                    affected_by.setdefault(output, set()).add(name)
        declared = {u.variable.name: {d.name for d in u.dependencies} for u in md.outputs}
        for output, deps in declared.items():
            assert affected_by.get(output, set()) <= deps, \
                f"{model}: {output} changes with undeclared inputs {sorted(affected_by[output] - deps)}"
            if deps and units[output] != "1":   # flags (slip, saturation) need more than a small change
                assert affected_by.get(output), f"{model}: {output} declares {sorted(deps)} but none changes it"


# =============================================================================================================
# 2. Each built FMU reproduces its pure model
# =============================================================================================================
def test_plant_fmu_matches_pure_model_over_a_trajectory(built_fmus, params, h):
    n = 100
    seq = plant_inputs(params, "A465", n, h)
    names, fmu, col = run_alone(built_fmus[PLANT], seq, h)
    pure = pure_plant_rows(params, "A465", q_start(params, "A465"), seq, h, names)
    assert_rows_close(fmu, pure, names, "plant")

    # physics of the outputs (spec §1.2, §2.1): tool tip from the forward kinematics, joint torque from the current
    model = params.robot("A465").plant.rigid_body_model()
    m = params.robot("A465").plant.motor
    for k in range(0, n + 1, 10):
        q = np.array([col[f"q[{j}]"][k] for j in (1, 2, 3)])
        qdot = np.array([col[f"qdot_true[{j}]"][k] for j in (1, 2, 3)])
        x, xdot, _ = model.tip_state(q, qdot)
        np.testing.assert_allclose([col[f"ee_{a}"][k] for a in AXES], x, atol=1e-12)
        np.testing.assert_allclose([col[f"ee_v{a}"][k] for a in AXES], xdot, atol=1e-12)
        for j in (1, 2, 3):
            assert col[f"tau[{j}]"][k] == pytest.approx(
                m.gear_efficiency * m.gear_ratio * m.torque_constant_N_m_per_A * col[f"current[{j}]"][k], rel=1e-12)
    assert np.ptp(col["q[2]"]) > 1e-3, "the sinusoidal command should move the arm"


def test_plant_fmu_rests_at_the_gravity_equilibrium(built_fmus, params, h):
    """Commanding the gravity-balancing current (spec §3.6) with no contact force keeps the arm at rest at q(0)."""
    q0 = q_start(params, "A465")
    u_eq = balancing_command(params, "A465", q0)
    seq = [{f"u[{j + 1}]": float(u_eq[j]) for j in range(3)} for _ in range(30)]
    _, _, col = run_alone(built_fmus[PLANT], seq, h)
    for j in (1, 2, 3):
        np.testing.assert_allclose(col[f"q[{j}]"], q0[j - 1], atol=1e-9)
        np.testing.assert_allclose(col[f"qdot_true[{j}]"], 0.0, atol=1e-9)
        np.testing.assert_allclose(col[f"current[{j}]"], u_eq[j - 1] * params["robots"]["A465"]["motor"]["amp_gain_A_per_V"],
                                   rtol=1e-9, atol=1e-12)


def test_contact_fmu_matches_pure_model_with_moving_tool_tips(built_fmus, params, h):
    n = 100
    seq = contact_inputs(params, n, h)
    names, fmu, col = run_alone(built_fmus[CONTACT], seq, h)
    assert_rows_close(fmu, pure_contact_rows(params, seq, h, names), names, "object/contact")
    o = params["object"]
    lam_d, m_o, g0, L = params["task"]["squeeze_force_N"], o["mass_kg"], params["cell"]["gravity_m_per_s2"], o["grasp_length_m"]
    # t = 0, grasp equilibrium (spec §3.6): the preload on both faces, the weight shared by the tangential forces
    assert col["r1_lambda"][0] == pytest.approx(lam_d, rel=1e-9)
    assert col["r2_lambda"][0] == pytest.approx(lam_d, rel=1e-9)
    assert col["r1_Fc_z"][0] + col["r2_Fc_z"][0] == pytest.approx(-m_o * g0, rel=1e-9)
    np.testing.assert_allclose([col[f"obj_{a}"][0] for a in AXES], o["centre_initial_m"], atol=1e-15)
    for k in range(n):   # rows 0..n-1 are taken with the inputs of step k
        # normal force along n_i = sigma_i e_x (§3.2), penetration delta_i = n_i.(c_i - x_i) (§3.2)
        assert col["r1_Fc_x"][k] == pytest.approx(-col["r1_lambda"][k], abs=1e-12)
        assert col["r2_Fc_x"][k] == pytest.approx(col["r2_lambda"][k], abs=1e-12)
        for i, sigma in ((1, -1.0), (2, 1.0)):
            delta = sigma * (col["obj_x"][k] + sigma * L / 2 - seq[k][f"r{i}_ee_x"])
            assert col[f"r{i}_pen"][k] == pytest.approx(delta, abs=1e-12)
        # a firm grasp: the object follows the tips (in z within a few mm: the bristle model creeps under the
        # changing tangential velocity), the squeeze stays near lambda_d, nothing slips
        d, _ = tip_offset(k * h)
        follow = np.array([col[f"obj_{a}"][k] for a in AXES]) - (np.array(o["centre_initial_m"]) + d)
        assert abs(follow[0]) < 1e-4 and abs(follow[1]) < 1e-4 and abs(follow[2]) < 3e-3, (k, follow)
        assert 0.5 * lam_d < col["r1_lambda"][k] < 1.5 * lam_d and 0.5 * lam_d < col["r2_lambda"][k] < 1.5 * lam_d
        assert col["r1_slip"][k] == 0.0 and col["r2_slip"][k] == 0.0


def test_observer_fmu_matches_pure_model(built_fmus, params, h):
    n = 60
    seq = observer_inputs(params, n, h)
    names, fmu, col = run_alone(built_fmus[OBSERVER], seq, h)
    assert_rows_close(fmu, pure_observer_rows(params, q_start(params, "A465"), seq, names), names, "observer")
    lambda_z = params["robots"]["A465"]["gains"]["Lambda_z_per_s"]
    for k in range(n):
        for j in (1, 2, 3):
            z = seq[k][f"q[{j}]"] - col[f"qhat[{j}]"][k]
            # q_o_dot = q_hat_dot - Lambda_z z (S3, spec §5.2)
            assert col[f"qodot[{j}]"][k] == pytest.approx(col[f"qhatdot[{j}]"][k] - lambda_z * z, abs=1e-12)
    # a ramp with the true (zero) acceleration fed forward is tracked: the estimate converges to its speed
    for j in (1, 2, 3):
        assert col[f"qhatdot[{j}]"][n - 1] == pytest.approx(RAMP_RAD_S[j - 1], abs=1e-3 * np.abs(RAMP_RAD_S).max())


def test_controller_fmu_matches_pure_model(built_fmus, params, h):
    n = 12
    t0 = CONTROLLER_T0
    seq = controller_inputs(params, n, t0, h)
    names, fmu, col = run_alone(built_fmus[CONTROLLER], seq, h, t0)
    assert_rows_close(fmu, pure_controller_rows(params, seq, t0, h, names), names, "controller")
    task = params["task"]
    lam_d = task["squeeze_force_N"]
    centre = np.array(params["object"]["centre_initial_m"]) - task["circle_radius_m"] * np.array([0.0, 1.0, 0.0])
    dF = 0.0
    for k in range(n + 1):
        assert col["lambda_d"][k] == lam_d
        assert col["dF"][k] == pytest.approx(dF, abs=1e-12)          # Delta F = integral of the force error (§5)
        if k < n:
            dF += h * (seq[k]["lambda"] - lam_d)
        # the desired tool tip rides the circle of radius r_c in the y-z plane (§4)
        radius = math.hypot(col["xd_y"][k] - centre[1], col["xd_z"][k] - centre[2])
        assert radius == pytest.approx(task["circle_radius_m"], rel=1e-9)
        for j in (1, 2, 3):
            assert abs(col[f"u[{j}]"][k]) <= params["robots"]["A465"]["motor"]["command_max_V"]
            assert col[f"usat[{j}]"][k] in (0.0, 1.0)
    assert np.ptp(col["xd_y"]) > 0 and np.ptp(col["dF"]) > 0


# =============================================================================================================
# 3. Two plant instances with different parameters in one process
# =============================================================================================================
def a255_plant_parameters(built_fmus, params) -> dict[str, Any]:
    """The A255's values bound to every parameter of the plant FMU (as the SSP binds them), with its q(0)."""
    values = bindings(params.robot("A255").plant)
    declared = {v.name for v in read_model_description(str(built_fmus[PLANT])).modelVariables
                if v.causality == "parameter"}
    assert set(values) == declared, "the plant FMU's parameters are exactly the arm's typed parameters"
    return values


def test_two_plant_instances_with_different_parameters_do_not_share_state(built_fmus, params, h):
    n = 40
    seq_465, seq_255 = plant_inputs(params, "A465", 2 * n, h), plant_inputs(params, "A255", 2 * n, h)
    a255 = a255_plant_parameters(built_fmus, params)
    assert a255["motor.gear_ratio"] == 72.0 and a255["robot.index"] == 2
    path = str(built_fmus[PLANT])
    # interleaved: half of the A465's run, all of the A255's, the rest of the A465's
    out = drive([{"op": "load", "id": "A465", "fmu": path}, {"op": "load", "id": "A255", "fmu": path},
                 {"op": "init", "id": "A465"}, {"op": "init", "id": "A255", "parameters": a255},
                 {"op": "run", "id": "A465", "h": h, "inputs": seq_465[:n]},
                 {"op": "run", "id": "A255", "h": h, "inputs": seq_255},
                 {"op": "run", "id": "A465", "h": h, "k0": n, "inputs": seq_465[n:]}])
    names, first = rows(out, "A465", 0)
    _, second = rows(out, "A465", 1)
    fmu_465 = np.vstack([first[:-1], second])
    _, fmu_255 = rows(out, "A255")
    pure_465 = pure_plant_rows(params, "A465", q_start(params, "A465"), seq_465, h, names)
    pure_255 = pure_plant_rows(params, "A255", q_start(params, "A255"), seq_255, h, names)
    assert_rows_close(fmu_465, pure_465, names, "A465 plant instance")
    assert_rows_close(fmu_255, pure_255, names, "A255 plant instance")
    # the A255 tool tip starts on its own face of the object (spec §1.1, §3.6)
    ee = names.index("ee_x")
    assert fmu_255[0, ee] == pytest.approx(initial_tool_tips(params.contact.object)[1][0], abs=1e-9)
    assert fmu_465[0, ee] == pytest.approx(initial_tool_tips(params.contact.object)[0][0], abs=1e-9)


# =============================================================================================================
# 4. FMU state: get/set and serialize/deserialize
# =============================================================================================================
@pytest.mark.parametrize("model", ALL)
def test_fmu_state_restore_is_bit_identical(built_fmus, params, h, model, tmp_path):
    path = str(built_fmus[model])
    t0 = start_time(model)
    seq = inputs_for(model, params, 15, h)
    # the contact block with noisy force sensors: the restore must bring back the noise generators too
    parameters = {"sensor1.noisy": True, "sensor2.noisy": True} if model == CONTACT else {}
    blob = tmp_path / "state.bin"
    after = dict(op="run", id="a", t0=t0, h=h, k0=5, inputs=seq[5:])
    out = drive([{"op": "load", "id": "a", "fmu": path}, {"op": "init", "id": "a", "start": t0, "parameters": parameters},
                 {"op": "run", "id": "a", "t0": t0, "h": h, "inputs": seq[:5]},
                 {"op": "get_state", "id": "a", "key": "s"},
                 {"op": "serialize", "id": "a", "key": "s", "file": str(blob)},
                 {"op": "get", "id": "a"},
                 after,                                                       # A
                 {"op": "set_state", "id": "a", "key": "s"},
                 {"op": "get", "id": "a"},
                 after,                                                       # B: after setFMUstate
                 {"op": "deserialize", "id": "a", "key": "s", "as": "s2"},
                 {"op": "set_state", "id": "a", "key": "s2"},
                 after,                                                       # C: after deSerializeFMUstate
                 {"op": "free_state", "id": "a", "key": "s"}, {"op": "free_state", "id": "a", "key": "s2"},
                 {"op": "load", "id": "b", "fmu": path}, {"op": "init", "id": "b", "start": t0},
                 {"op": "deserialize", "id": "b", "key": "s", "as": "s3"},
                 {"op": "set_state", "id": "b", "key": "s3"},
                 dict(after, id="b")])                                        # D: into a fresh instance
    names, a = rows(out, "a", 1)
    assert result_of(out, "get", "a", 1)["values"] == result_of(out, "get", "a", 0)["values"], \
        "the outputs right after setFMUstate differ from those at the saved point"
    assert result_of(out, "serialize", "a")["size"] > 0
    assert np.array_equal(rows(out, "a", 2)[1], a), "setFMUstate did not restore the state"
    assert np.array_equal(rows(out, "a", 3)[1], a), "deSerializeFMUstate did not restore the state"
    assert np.array_equal(rows(out, "b")[1], a), "a serialized state did not restore into another instance"
    assert not np.array_equal(a[0], a[-1]), "the run after the saved point should change the outputs"
    # and into another process
    other = drive([{"op": "load", "id": "c", "fmu": path}, {"op": "init", "id": "c", "start": t0},
                   {"op": "deserialize", "id": "c", "file": str(blob), "as": "s"},
                   {"op": "set_state", "id": "c", "key": "s"}, dict(after, id="c")])
    assert np.array_equal(rows(other, "c")[1], a), "a serialized state did not restore in another process"


# =============================================================================================================
# 5. Loading: all together, each alone, and FMUs built from different sources
# =============================================================================================================
def _load_and_run(built_fmus, params, h, models, n=4) -> list[dict[str, Any]]:
    calls = []
    for model in models:
        t0 = start_time(model)
        calls += [{"op": "load", "id": model, "fmu": str(built_fmus[model])},
                  {"op": "init", "id": model, "start": t0},
                  {"op": "run", "id": model, "t0": t0, "h": h, "inputs": inputs_for(model, params, n, h)}]
    return calls + [{"op": "modules"}]


def test_all_fmus_together_and_each_alone(built_fmus, params, h):
    together, *alone = drive_many([_load_and_run(built_fmus, params, h, ALL)]
                                  + [_load_and_run(built_fmus, params, h, [m]) for m in ALL])
    vendors = {vendor_name(built_fmus[m]) for m in ALL}
    assert len(vendors) == 1, "FMUs built together ship the same hashed package"
    vendor = vendors.pop()
    digest = vendor.removeprefix("coopfmu_")
    scripts = {f"coopfmu_{stem}_{digest}" for stem in ("plant", "contact", "observer", "controller")}
    # only the code inside the FMUs is loaded: no host package (the driver does not import any)
    assert set(result_of(together, "modules")["modules"]) == {vendor} | scripts
    for model, out in zip(ALL, alone):
        assert np.array_equal(rows(out, model)[1], rows(together, model)[1]), model
        assert len(result_of(out, "modules")["modules"]) == 2
    assert np.isfinite(np.concatenate([rows(together, m)[1].ravel() for m in ALL])).all()


def test_fmus_load_after_another_of_the_same_build_was_freed_and_deleted(built_fmus, params, h):
    """FMUs of one build share their vendored modules in a process; an importer deleting the first FMU's
    extraction must not break loading the others (or the same FMU again) afterwards."""
    calls = []
    for n, model in enumerate(ALL + (PLANT,)):
        id_, t0 = f"{model}-{n}", start_time(model)
        calls += [{"op": "load", "id": id_, "fmu": str(built_fmus[model])}, {"op": "init", "id": id_, "start": t0},
                  {"op": "run", "id": id_, "t0": t0, "h": h, "inputs": inputs_for(model, params, 3, h)},
                  {"op": "free", "id": id_, "delete": True}]
    out = drive(calls)
    alone = drive_many([_load_and_run(built_fmus, params, h, [m], n=3) for m in ALL])
    for n, model in enumerate(ALL + (PLANT,)):
        reference = alone[ALL.index(model)]
        assert np.array_equal(rows(out, f"{model}-{n}")[1], rows(reference, model)[1]), model


_SOURCE_DIRS = ("foundation", "plant", "controller", "observer", "fmus", "coopfmu", "master")


def copy_sources(dst: Path) -> Path:
    for name in _SOURCE_DIRS:
        shutil.copytree(REPO / name, dst / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    return dst


def run_in_copy(copy: Path, args: list[str], timeout: float = 300.0) -> subprocess.CompletedProcess:
    """Run Python in a copy of the sources, which then shadows the installed (editable) packages."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONPATH"] = str(copy)
    return subprocess.run([sys.executable, *args], cwd=str(copy), env=env, capture_output=True, text=True,
                          timeout=timeout, encoding="utf-8")


_BUILD_PLANT = ("import sys, fmus.build as b; assert b.__file__.startswith(sys.argv[1]), b.__file__; "
                "b.build_all(sys.argv[2], force=True, blocks=[x for x in b.BLOCKS if x.model_name == 'CoopfmuPlant'])")
ENCODER_OFFSET_RAD = 0.5


def test_fmus_built_from_different_sources_do_not_share_code(built_fmus, params, h, tmp_path):
    copy = copy_sources(tmp_path / "src")
    sensors = copy / "plant" / "sensors.py"   # a visible change: the encoders of the copy read 0.5 rad more
    sensors.write_text(sensors.read_text(encoding="utf-8") + "\n\n_read = Encoder.read_floats\nEncoder.read_floats = "
                       f"lambda self, q: [v + {ENCODER_OFFSET_RAD} for v in _read(self, q)]\n", encoding="utf-8")
    out_dir = tmp_path / "patched"
    proc = run_in_copy(copy, ["-c", _BUILD_PLANT, str(copy), str(out_dir)])
    assert proc.returncode == 0, proc.stderr
    patched = out_dir / f"{PLANT}.fmu"
    current = built_fmus[PLANT]
    assert vendor_name(patched) != vendor_name(current), "different sources must ship differently named packages"

    seq = plant_inputs(params, "A465", 3, h)
    run = lambda id_: {"op": "run", "id": id_, "h": h, "inputs": seq}  # noqa: E731
    out = drive([{"op": "load", "id": "current", "fmu": str(current)}, {"op": "init", "id": "current"},
                 {"op": "load", "id": "patched", "fmu": str(patched)}, {"op": "init", "id": "patched"},
                 {"op": "load", "id": "current2", "fmu": str(current)}, {"op": "init", "id": "current2"},
                 run("current"), run("patched"), run("current2"), {"op": "modules"}])
    names, cur = rows(out, "current")
    _, pat = rows(out, "patched")
    assert np.array_equal(rows(out, "current2")[1], cur), "the current FMU picked up the patched code"
    assert_rows_close(cur, pure_plant_rows(params, "A465", q_start(params, "A465"), seq, h, names),
                      names, "current plant")
    for c, name in enumerate(names):
        expected = cur[:, c] + ENCODER_OFFSET_RAD if re.fullmatch(r"q\[\d\]", name) else cur[:, c]
        np.testing.assert_allclose(pat[:, c], expected, rtol=0, atol=1e-12, err_msg=name)
    assert {vendor_name(patched), vendor_name(current)} <= set(result_of(out, "modules")["modules"])


# =============================================================================================================
# 6. Bad input
# =============================================================================================================
def test_corrupt_fmu_archives_are_reported(built_fmus, tmp_path):
    good = tmp_path / "Good.fmu"
    shutil.copy(built_fmus[OBSERVER], good)
    data = built_fmus[PLANT].read_bytes()
    truncated = tmp_path / "Truncated.fmu"
    truncated.write_bytes(data[: len(data) // 2])
    bad_xml = tmp_path / "BadXml.fmu"
    with zipfile.ZipFile(built_fmus[PLANT]) as src, zipfile.ZipFile(bad_xml, "w") as dst:
        for item in src.infolist():
            content = src.read(item.filename)
            dst.writestr(item, content[: len(content) // 3] if item.filename == "modelDescription.xml" else content)

    proc = subprocess.run([sys.executable, "-m", "coopfmu.cli", "validate", str(tmp_path)], capture_output=True,
                          text=True, timeout=120, encoding="utf-8")
    assert proc.returncode != 0
    assert re.search(r"^ok\s+.*Good\.fmu$", proc.stdout, re.M), proc.stdout
    for name in ("Truncated", "BadXml"):
        assert re.search(rf"^PROBLEM\s+.*{name}\.fmu$", proc.stdout, re.M), proc.stdout
        assert re.search(rf"{name}\.fmu: cannot be read as an FMI 2.0 FMU", proc.stdout), proc.stdout
    # one corrupt FMU alone also fails
    alone = subprocess.run([sys.executable, "-m", "coopfmu.cli", "validate", str(truncated)], capture_output=True,
                           text=True, timeout=120, encoding="utf-8")
    assert alone.returncode != 0 and "Truncated.fmu" in alone.stdout

    with pytest.raises(zipfile.BadZipFile, match="not a zip file"):
        read_model_description(str(truncated))
    with pytest.raises(zipfile.BadZipFile):
        extract(str(truncated))
    # and loading it in the driver fails cleanly, naming the problem
    out = drive([{"op": "load", "id": "t", "fmu": str(truncated)}], expect_ok=False)
    assert "BadZipFile" in result_of(out, "load")["error"]


def test_a_broken_source_fails_the_build_naming_the_file(tmp_path):
    copy = copy_sources(tmp_path / "src")
    adapter = copy / "fmus" / "observer_fmu.py"
    lines = adapter.read_text(encoding="utf-8").splitlines()
    broken_line = len(lines) + 2
    adapter.write_text("\n".join(lines) + "\n\ndef broken(:\n    pass\n", encoding="utf-8")
    out_dir = tmp_path / "out"
    proc = run_in_copy(copy, ["-m", "coopfmu.cli", "build", "--out", str(out_dir), "--force"])
    assert proc.returncode != 0, proc.stdout
    assert str(adapter) in proc.stderr, proc.stderr
    assert f"line {broken_line}" in proc.stderr and "SyntaxError" in proc.stderr, proc.stderr
    assert not (out_dir.exists() and list(out_dir.glob("*.fmu"))), "no FMU may be built from broken sources"


def _expect_failure(out: dict[str, Any], op: str) -> tuple[dict[str, Any], str]:
    last = out["results"][-1]
    assert not last["ok"] and last["op"] == op, out["results"]
    # our binary: a Python exception of the model is fmi2Error for its instance (fmi2Fatal only for an unusable
    # interpreter, tests/test_fmi_binary.py)
    assert last["status"] == FMI_ERROR, last
    errors = [m["message"] for msgs in out["logs"].values() for m in msgs if m["status"] >= FMI_ERROR]
    assert errors, f"the FMU logged nothing: {out['logs']}"
    return last, "\n".join(errors)


@pytest.mark.parametrize("call, pattern", [
    ({"op": "get_vr", "kind": "Real", "vrs": [100000]}, r"fmi2GetReal .*no variable has value reference 100000"),
    ({"op": "set_vr", "kind": "Real", "vrs": [100000], "values": [1.0]},
     r"fmi2SetReal .*no variable has value reference 100000"),
    ({"op": "get_vr", "kind": "Integer", "vrs": ["d1"]}, r"fmi2GetInteger .*'robot\.d1_m', a Real variable, not Integer"),
])
def test_a_wrong_value_reference_is_an_error(built_fmus, call, pattern):
    md = read_model_description(str(built_fmus[PLANT]))
    d1 = next(v.valueReference for v in md.modelVariables if v.name == "robot.d1_m")
    call = dict(call, id="p", vrs=[d1 if vr == "d1" else vr for vr in call["vrs"]])
    out = drive([{"op": "load", "id": "p", "fmu": str(built_fmus[PLANT])}, {"op": "init", "id": "p"}, call],
                expect_ok=False)
    _, log = _expect_failure(out, call["op"])
    assert re.search(pattern, log), log


@pytest.mark.parametrize("model, values, name, valid", [
    (PLANT, {"robot.m2_kg": -1.0}, "robot.m2_kg", "expected > 0 kg"),
    (PLANT, {"internal_step_s": 0.0}, "internal_step_s", "expected > 0 s"),
    (PLANT, {"motor.gear_efficiency": 50.0}, "motor.gear_efficiency", "expected (0, 1]"),
    # a choice outside its documented values
    (PLANT, {"amp_mode": 3}, "amp_mode", "is not one of its documented values (1 = C, 2 = V)"),
    (CONTACT, {"object.mass_kg": -0.4}, "object.mass_kg", "expected > 0 kg"),
    (CONTACT, {"internal_step_s": 0.0}, "internal_step_s", "expected > 0 s"),
    (OBSERVER, {"k_d_per_s": 0.0}, "k_d_per_s", "expected > 0"),
    (CONTROLLER, {"gains.K_R_N_m_s_per_rad[2]": -1.0}, "gains.K_R_N_m_s_per_rad", "expected > 0"),
    (CONTROLLER, {"law.variant": 0}, "law.variant", "is not one of its documented values (1 = baseline, 2 = proposed)"),
    (CONTROLLER, {"robot.m2_kg": -1.0}, "robot.m2_kg", "expected > 0 kg"),
    # a value letting an output leave the min/max its modelDescription declares (a narrower one is fine)
    (CONTROLLER, {"motor.command_max_V": 12.0}, "u[1]", "wider than the [-10.0, 10.0]"),
])
def test_a_parameter_out_of_range_fails_initialization(built_fmus, model, values, name, valid):
    out = drive([{"op": "load", "id": "x", "fmu": str(built_fmus[model])}, {"op": "setup", "id": "x"},
                 {"op": "enter", "id": "x"}, {"op": "set", "id": "x", "values": values}, {"op": "exit", "id": "x"}],
                expect_ok=False)
    _, log = _expect_failure(out, "exit")
    assert "fmi2ExitInitializationMode" in log and name in log and valid in log, log


@pytest.mark.parametrize("model", ALL)
@pytest.mark.parametrize("step", [0.0, -0.009])
def test_a_non_positive_communication_step_is_an_error(built_fmus, model, step):
    out = drive([{"op": "load", "id": "x", "fmu": str(built_fmus[model])},
                 {"op": "init", "id": "x", "start": start_time(model)},
                 {"op": "step", "id": "x", "t": start_time(model), "h": step}], expect_ok=False)
    _, log = _expect_failure(out, "step")
    assert "fmi2DoStep" in log and "communication step size must be > 0 s" in log and repr(step) in log, log


# =============================================================================================================
# Sampled blocks keep their own clock (fmus/sampled.py), whatever the master's communication step
# =============================================================================================================
EH_CTRL = "EH_Ctrl"
SAMPLED = (OBSERVER, CONTROLLER, EH_CTRL)


def sampled_inputs(model: str, params, n: int, step_s: float) -> list[dict[str, float]]:
    """Inputs changing at every communication point of a master stepping ``step_s``."""
    if model == EH_CTRL:  # the object angle (oracle sensing) swinging by 10 mrad; forces at their start values
        return [{"eh_phio": 0.01 * math.sin(2 * math.pi * k * step_s / 0.05)} for k in range(n)]
    if model == OBSERVER:
        return observer_inputs(params, n, step_s)
    return controller_inputs(params, n, start_time(model), step_s)


def sampled_run(built_fmus, model: str, step_s: float, inputs: list[dict[str, float]], key: str) -> dict:
    return [{"op": "load", "id": key, "fmu": str(built_fmus[model])},
            {"op": "init", "id": key, "start": start_time(model)},
            {"op": "run", "id": key, "t0": start_time(model), "h": step_s, "inputs": inputs}]


@pytest.mark.parametrize("model", SAMPLED)
def test_a_sampled_block_updates_at_its_instants_and_holds_between_them(built_fmus, params, h, model):
    """A 1 ms master (nine steps per sample, inputs changing at every step) sees at each sample instant exactly
    what a master stepping at the sample sees, and in between the outputs of the last instant however its
    inputs change; a step of two samples samples both instants it covers with the inputs held over it."""
    samples, fine = 4, 9
    fast = sampled_inputs(model, params, samples * fine, h / fine)
    at_instants = fast[::fine]
    held = [step for step in at_instants[::2] for _ in range(2)]  # what a 2 h step holds: its start value, twice
    out = drive(sampled_run(built_fmus, model, h / fine, fast, "fine") + sampled_run(built_fmus, model, h, at_instants, "h")
                + sampled_run(built_fmus, model, 2 * h, at_instants[::2], "2h")
                + sampled_run(built_fmus, model, h, held, "h_held"))
    names, fine_rows = rows(out, "fine")
    _, sample_rows = rows(out, "h")
    for k in range(samples):  # (the last rows differ: each run keeps its own last inputs)
        assert np.allclose(fine_rows[fine * k], sample_rows[k], rtol=1e-12, atol=1e-12), (model, k)
        for m in range(fine * k + 1, fine * k + fine):
            assert np.array_equal(fine_rows[m], fine_rows[fine * k]), f"{model}: outputs changed between instants"
    assert np.ptp(sample_rows, axis=0).max() > 0.0, f"{model}: the run tested nothing"
    _, long_rows = rows(out, "2h")
    _, held_rows = rows(out, "h_held")
    assert np.allclose(long_rows, held_rows[::2], rtol=1e-12, atol=1e-12), model


def test_a_restored_state_between_instants_continues_identically(built_fmus, params, h):
    """getFMUstate between two instants keeps the sample clock and the held outputs."""
    fast = sampled_inputs(CONTROLLER, params, 30, h / 9)
    t0 = start_time(CONTROLLER)
    calls = [{"op": "load", "id": "k", "fmu": str(built_fmus[CONTROLLER])}, {"op": "init", "id": "k", "start": t0},
             {"op": "run", "id": "k", "t0": t0, "h": h / 9, "inputs": fast[:13]}, {"op": "get_state", "id": "k", "key": "s"},
             {"op": "run", "id": "k", "t0": t0, "h": h / 9, "k0": 13, "inputs": fast[13:]},
             {"op": "set_state", "id": "k", "key": "s"},
             {"op": "run", "id": "k", "t0": t0, "h": h / 9, "k0": 13, "inputs": fast[13:]}]
    out = drive(calls)
    _, first = rows(out, "k", 1)
    _, again = rows(out, "k", 2)
    assert np.array_equal(first, again)


def test_a_rollback_from_between_instants_to_the_start_or_an_instant_continues_identically(built_fmus, params, h):
    """A state without a clock (saved before the first step) or without held outputs (saved on an instant) restores
    into the instance while it holds outputs between two instants: our binary checks a restored state against the
    instance's own, and those parts are there only at times."""
    fast = sampled_inputs(CONTROLLER, params, 30, h / 9)
    t0 = start_time(CONTROLLER)
    calls = []
    for saved in (0, 9):  # 9 steps of h/9: on the second instant
        key = f"k{saved}"
        rest = dict(op="run", id=key, t0=t0, h=h / 9, k0=saved, inputs=fast[saved:])
        calls += [{"op": "load", "id": key, "fmu": str(built_fmus[CONTROLLER])},
                  {"op": "init", "id": key, "start": t0},
                  {"op": "run", "id": key, "t0": t0, "h": h / 9, "inputs": fast[:saved]},
                  {"op": "get_state", "id": key, "key": "s"}, rest,  # ends between instants (30 ms)
                  {"op": "set_state", "id": key, "key": "s"}, rest]
    out = drive(calls)
    for saved in (0, 9):
        _, first = rows(out, f"k{saved}", 1)
        _, again = rows(out, f"k{saved}", 2)
        assert np.array_equal(first, again), saved
        assert np.ptp(first, axis=0).max() > 0.0, "the run after the saved point should change the outputs"


def test_capability_flags_and_variabilities_say_the_truth(built_fmus):
    """Every FMU takes any communication step; the sampled blocks' outputs change only at sample instants."""
    for model, path in built_fmus.items():
        md = read_model_description(str(path))
        assert md.coSimulation.canHandleVariableCommunicationStepSize, model
        outputs = [v for v in md.modelVariables if v.causality == "output"]
        expected = "discrete" if model in SAMPLED else "continuous"
        assert {v.variability for v in outputs} == {expected}, model
