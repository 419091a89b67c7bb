"""Every row of the master's FMI status -> run outcome table (master/README.md), with the fault-injection FMUs
(tests/master_fmus/coopfmu_test_cfault.c, coopfmu_test_faulty.py); the step rule; ``run MODEL.fmu``; and
SIGINT/SIGTERM sent to a real ``coopfmu run`` process while an FMU's Python code runs.

Each ending is checked the same way: the documented status in the returned/attached result and in
summary.json, the FMU and time named, and results.csv holding exactly the whole rows up to the last
completed macro step (t0 + k*h), each with every column.
"""
from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent / "master_fmus"))
import master_test_support as support  # noqa: E402

from master import (  # noqa: E402
    ComponentSpec, FmuTerminated, MasterError, ParameterValue, StepDiscarded, SystemCheckError, SystemSpec,
    run_system, write_ssp,
)
from master.algorithm import MAX_STEP_HALVINGS  # noqa: E402
from master.system import STEP_FROM_CALLER, STEP_FROM_FMUS, STEP_FROM_SSP  # noqa: E402

H = 0.1
MODES = support.C_FAULT_MODES


@pytest.fixture(scope="module")
def fmus(tmp_path_factory, c_fmus):
    """The test FMUs; ``faulty_ours``: the Python faults behind coopfmu's FMI binary, as our block FMUs have it."""
    ours = support.build_with_our_binary("coopfmu_test_faulty", tmp_path_factory.mktemp("outcome_fmus_ours"))
    return {**support.build_all(tmp_path_factory.mktemp("outcome_fmus")), **c_fmus, "faulty_ours": ours}


def system(fmus, fmu, stop=1.0, step=H, **params) -> SystemSpec:
    """A ramp (a well-behaved neighbour that must be stepped and freed normally) and the faulty FMU 'bad'."""
    bad = ComponentSpec("bad", str(fmus[fmu]), parameters=[ParameterValue(k, "", v) for k, v in params.items()])
    ramp = ComponentSpec("src", str(fmus["ramp"]), parameters=[ParameterValue("slope", "", 1.0)])
    return SystemSpec(components=[ramp, bad], stop_time=stop, step_size=step)


def whole_rows(out: Path, steps: int, h: float = H) -> np.ndarray:
    """results.csv has the header and exactly steps + 1 complete rows at t0 + k h."""
    lines = (out / "results.csv").read_text(encoding="utf-8").split("\n")
    assert lines[-1] == "", "the file ends with a complete line"
    header, rows = lines[0].split(","), [line.split(",") for line in lines[1:-1]]
    assert len(rows) == steps + 1 and all(len(r) == len(header) for r in rows)
    data = np.array(rows, dtype=float)
    np.testing.assert_allclose(data[:, 0], np.arange(steps + 1) * h, rtol=0, atol=1e-12)
    return data


def summary_of(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text(encoding="utf-8"))


# ---- fmi2OK / fmi2Warning ------------------------------------------------------------------------------------

def test_warning_continues_and_is_reported(fmus, tmp_path):
    res = run_system(system(fmus, "cfault", mode=MODES["warning"], fail_at=0.55), tmp_path)
    s = summary_of(tmp_path)
    assert s["status"] == res.summary["status"] == "completed" and s["stopped_by"] is None
    assert any("inaccurate" in m for m in s["fmu_messages"]["bad"])
    data = whole_rows(tmp_path, 10)
    np.testing.assert_allclose(data[:, 2], data[:, 0], atol=1e-12)  # y = time reached
    assert s["teardown"] == {"src": "terminated and freed", "bad": "terminated and freed"}


# ---- fmi2Discard ----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("fmu,params,ended_at", [
    ("cfault", dict(mode=MODES["terminate"], fail_at=0.35), 0.35),  # fmi2LastSuccessfulTime inside the step
    ("faulty", dict(mode=2, fail_at=0.35), 0.4),  # pythonfmu: do_step False -> discard + terminated
])
def test_fmu_requested_termination_ends_the_run_normally(fmus, tmp_path, fmu, params, ended_at):
    res = run_system(system(fmus, fmu, **params), tmp_path)  # no exception: the model ended
    s = summary_of(tmp_path)
    assert s["status"] == res.summary["status"] == "terminated" and s["error"] is None
    assert s["stopped_by"]["component"] == "bad" and s["stopped_by"]["time_s"] == pytest.approx(ended_at)
    assert f"ended the simulation at t={ended_at:g} s" in s["stopped_by"]["message"]
    whole_rows(tmp_path, 4 if fmu == "faulty" else 3)  # the last macro step that every FMU completed
    assert len(res.time) == s["steps"] + 1
    assert s["teardown"]["bad"] == "terminated and freed"


def test_discard_is_retried_in_halves_where_the_fmu_allows_variable_steps(fmus, tmp_path):
    """Steps longer than max_step_s = 0.03 s are discarded from t >= 0.35 s: each 0.1 s step then takes two
    halvings (0.05 s still too long), i.e. 4 pieces of 0.025 s, and still ends on the grid."""
    res = run_system(system(fmus, "cfault", mode=MODES["discard"], fail_at=0.35, max_step_s=0.03), tmp_path)
    s = summary_of(tmp_path)
    assert s["status"] == "completed"
    data = whole_rows(tmp_path, 10)
    y, steps = data[:, 2], data[:, 3]
    np.testing.assert_allclose(y, data[:, 0], atol=1e-12)
    pieces = 2 ** int(np.ceil(np.log2(H / 0.03)))
    expected = [k if k <= 4 else 4 + (k - 4) * pieces for k in range(11)]  # steps from t = 0.4 s are split
    np.testing.assert_array_equal(steps, expected)
    assert s["retried_steps"] == {"bad": 6 * (1 + 2)}  # per step: the step, then each of its two halves
    assert res.summary["fmu_calls"]["bad"]["doStep"] == 4 + 6 * (1 + 2 + 4)


@pytest.mark.parametrize("fmu,params,why", [
    ("cfault_fixed", dict(mode=MODES["discard"], fail_at=0.35), "does not declare canHandleVariableCommunicationStepSize"),
    ("cfault", dict(mode=MODES["discard"], fail_at=0.35), f"still discarding after {MAX_STEP_HALVINGS} halvings"),
])
def test_discard_that_cannot_be_retried_ends_discarded(fmus, tmp_path, fmu, params, why):
    with pytest.raises(StepDiscarded) as info:
        run_system(system(fmus, fmu, **params), tmp_path)
    e, s = info.value, summary_of(tmp_path)
    assert s["status"] == e.result.summary["status"] == "discarded"
    assert (e.component, e.time) == ("bad", pytest.approx(0.4)) and why in str(e)
    assert "'bad'" in s["error"] and "t=0.4 s" in s["error"] and s["stopped_by"]["component"] == "bad"
    whole_rows(tmp_path, 4)


# ---- fmi2Error / fmi2Fatal / NaN ------------------------------------------------------------------------------

@pytest.mark.parametrize("fmu,params,status,teardown", [
    ("cfault", dict(mode=MODES["error"], fail_at=0.35), "fmi2Error", "freed after fmi2Error"),
    ("cfault", dict(mode=MODES["fatal"], fail_at=0.35), "fmi2Fatal", "left loaded after fmi2Fatal"),
    ("faulty", dict(mode=4, fail_at=0.35), "fmi2Fatal", "left loaded after fmi2Fatal"),
    # a Python exception behind our binary is fmi2Error for that instance (pythonfmu's binary: fmi2Fatal)
    ("faulty_ours", dict(mode=4, fail_at=0.35), "fmi2Error", "freed after fmi2Error"),
])
def test_error_and_fatal_fail_the_run(fmus, tmp_path, fmu, params, status, teardown):
    with pytest.raises(MasterError) as info:
        run_system(system(fmus, fmu, **params), tmp_path)
    e, s = info.value, summary_of(tmp_path)
    assert not isinstance(e, (StepDiscarded, FmuTerminated))
    assert s["status"] == "failed" and (e.component, e.status) == ("bad", status)
    assert s["stopped_by"]["status"] == status and s["stopped_by"]["time_s"] == pytest.approx(0.4)
    assert s["teardown"] == {"src": "terminated and freed", "bad": teardown}
    whole_rows(tmp_path, 4)


@pytest.mark.parametrize("fmu,mode", [("cfault", MODES["nan"]), ("faulty", 5)])
def test_nan_output_fails_the_run(fmus, tmp_path, fmu, mode):
    with pytest.raises(MasterError, match=r"'y' is nan at t=0.5 s"):
        run_system(system(fmus, fmu, mode=mode, fail_at=0.35), tmp_path)
    assert summary_of(tmp_path)["status"] == "failed"
    whole_rows(tmp_path, 4)


@pytest.mark.parametrize("fmu,mode", [("cfault", MODES["sleep"]), ("faulty", 6)])
def test_sleeping_fmu_overruns_real_time(fmus, tmp_path, fmu, mode):
    """Steps from t = 0.3 s sleep 0.2 s of wall time for 0.1 s simulated: at real-time speed each of the two
    ends late, by 0.1 s and 0.2 s (the lag accumulates)."""
    res = run_system(system(fmus, fmu, stop=0.5, mode=mode, fail_at=0.25, sleep_s=0.2), tmp_path, real_time=True)
    rt = summary_of(tmp_path)["real_time"]
    assert res.summary["status"] == "completed" and rt["overruns"] >= 2 and rt["max_lag_s"] >= 0.19
    whole_rows(tmp_path, 5)


# ---- step sizes and one FMU ---------------------------------------------------------------------------------

def test_step_rule(fmus, tmp_path):
    """--step-size beats the SSP, the SSP beats the FMUs' DefaultExperiment (cfault: 0.1 s), and without any
    the error names --step-size."""
    spec = system(fmus, "cfault", stop=1.0, step=0.05)
    assert run_system(spec, None, step_size=0.25).summary["step_size_source"] == STEP_FROM_CALLER
    s = run_system(spec, None).summary
    assert (s["step_size_source"], s["base_step_size"]) == (STEP_FROM_SSP, 0.05)
    spec.step_size = None
    s = run_system(spec, None).summary  # the ramp declares no DefaultExperiment step: it steps at the base
    assert (s["step_size_source"], s["base_step_size"], s["steps"]) == (STEP_FROM_FMUS, 0.1, 10)
    ramp_only = SystemSpec(components=[spec.components[0]], stop_time=1.0)
    with pytest.raises(SystemCheckError, match="--step-size"):
        run_system(ramp_only, None)


def test_fmus_default_steps_give_the_components_their_own_steps(fmus, tmp_path):
    """Two FMUs with DefaultExperiment steps 0.1 s and 0.3 s: base 0.1 s, the second steps every 3 ticks, one
    row per lcm = 0.3 s; a 0.25 s default is no multiple of 0.1 s and is refused naming --step-size."""
    slow = support.with_default_step(fmus["cfault"], 0.3, tmp_path / "slow.fmu")
    odd = support.with_default_step(fmus["cfault"], 0.25, tmp_path / "odd.fmu")
    spec = SystemSpec(components=[ComponentSpec("fast", str(fmus["cfault"])), ComponentSpec("slow", str(slow))],
                      stop_time=0.9)
    res = run_system(spec, tmp_path / "run")
    s = res.summary
    assert s["components"]["slow"]["decimation"] == 3 and s["step_size"] == pytest.approx(0.3)
    np.testing.assert_array_equal(res["slow.steps"], [0, 1, 2, 3]) and np.testing.assert_array_equal(
        res["fast.steps"], [0, 3, 6, 9])
    spec.components[1] = ComponentSpec("slow", str(odd))
    with pytest.raises(SystemCheckError, match=r"not an integer multiple of the base step 0.1 s.*--step-size"):
        run_system(spec, None)


def test_run_one_fmu_from_the_command_line_matches_fmpy(fmus, tmp_path):
    """``coopfmu run MODEL.fmu`` records every output; against fmpy's simulate_fmu (another engine) on the same
    grid, with a parameter set, until the FMU ends itself."""
    import fmpy

    fmu = fmus["cfault"]
    proc = subprocess.run([sys.executable, "-m", "coopfmu", "run", str(fmu), "--out", str(tmp_path), "--step-size",
                           "0.05", "--stop-time", "2", "--param", "mode=1", "--param", "fail_at=1.23"],
                          capture_output=True, text=True, encoding="utf-8", timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "ended the simulation at t=1.23 s" in proc.stdout
    s = summary_of(tmp_path)
    assert s["status"] == "terminated" and s["columns"] == ["time", "cfault.y", "cfault.steps"]
    data = whole_rows(tmp_path, 24, 0.05)
    ref = fmpy.simulate_fmu(str(fmu), stop_time=2.0, output_interval=0.05, start_values={"mode": 1, "fail_at": 1.23})
    np.testing.assert_allclose(data[:, 1], ref["y"][:25], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(data[:, 2], ref["steps"][:25])


def test_both_command_lines_mean_the_same_for_one_fmu(fmus, tmp_path):
    """``--param VAR=VALUE`` names a variable of a single FMU in ``python -m master run`` as in ``coopfmu run``."""
    fmu = fmus["cfault"]
    args = [str(fmu), "--step-size", "0.05", "--stop-time", "2", "--param", "mode=1", "--param", "fail_at=1.23"]
    for out, command in (("c", ["coopfmu", "run"]), ("m", ["master", "run"])):
        proc = subprocess.run([sys.executable, "-m", *command, *args, "--out", str(tmp_path / out)],
                              capture_output=True, text=True, encoding="utf-8", timeout=120)
        assert proc.returncode == 0, proc.stderr
    assert summary_of(tmp_path / "m")["status"] == "terminated"  # fail_at reached the FMU: it ended at 1.23 s
    assert (tmp_path / "m" / "results.csv").read_bytes() == (tmp_path / "c" / "results.csv").read_bytes()


@pytest.mark.parametrize("argv,message", [
    (["--real-time", "0"], "--real-time: must be a finite number > 0"),
    (["--step-size", "-0.1"], "--step-size: must be a finite number > 0"),
    (["--stop-time", "0"], "--stop-time: must be a finite number > 0"),
])
def test_non_positive_times_are_rejected(fmus, tmp_path, argv, message):
    proc = subprocess.run([sys.executable, "-m", "coopfmu", "run", str(fmus["cfault"]), "--out", str(tmp_path), *argv],
                          capture_output=True, text=True, encoding="utf-8", timeout=60)
    assert proc.returncode == 2 and message in proc.stderr
    assert not (tmp_path / "results.csv").exists()



def test_the_command_process_exits_with_the_commands_status_its_objects_frozen(monkeypatch):
    """``process_main`` (the console script, ``python -m coopfmu``) exits with what the command returned, and leaves
    the objects the command made frozen, so that the interpreter's exit does not run the cycle collector over them
    once more."""
    import gc

    from coopfmu import cli
    monkeypatch.setattr(cli, "main", lambda: 3)
    try:
        gc.unfreeze()
        with pytest.raises(SystemExit) as stop:
            cli.process_main()
        assert stop.value.code == 3 and gc.get_freeze_count() > 0
    finally:
        gc.unfreeze()  # this test process goes on: its objects are collected again

# ---- signals -------------------------------------------------------------------------------------------------

def _blocking_run(fmus, tmp_path, fmu="faulty"):
    """``coopfmu run`` of a system whose FMU blocks inside its Python do_step from t = 0.3 s until released,
    in a child that handles SIGINT/SIGTERM whatever the test process ignores."""
    marker = tmp_path / "blocked"
    ssp = write_ssp(tmp_path / "blocking.ssp", system(fmus, fmu, mode=7, fail_at=0.25, marker=str(marker)))
    proc, lines = support.start([sys.executable, "-m", "coopfmu", "run", str(ssp), "--out", str(tmp_path / "out")])
    return proc, marker, lines


_wait_for, _wait_for_line = support.wait_for, support.wait_for_line


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_signal_while_an_fmu_runs_stops_after_that_step(fmus, tmp_path, signum):
    proc, marker, lines = _blocking_run(fmus, tmp_path)
    try:
        _wait_for(marker.exists, "the FMU to block")  # now inside the FMU's do_step (t = 0.3 s)
        proc.send_signal(signum)
        _wait_for_line(lines, "received: stopping after the current step")  # the handler ran, FMU still blocked
        Path(f"{marker}.release").touch()
        proc.wait(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 128 + signum
    out = tmp_path / "out"
    s = summary_of(out)
    assert s["status"] == "interrupted" and signal.Signals(signum).name in s["error"]
    assert s["steps"] == 4 and "bad" not in s.get("fmu_messages", {})  # the step in progress completed cleanly
    assert s["teardown"] == {"src": "terminated and freed", "bad": "terminated and freed"}
    whole_rows(out, 4)


#: what is left of the FMU whose step the second signal aborted: pythonfmu's binary answers fmi2Fatal (left
#: loaded); ours answers fmi2Error (refusing fmi2Terminate then) and raises the interrupt again in the master
ABORTED_TEARDOWN = {"faulty": "left loaded after fmi2Fatal", "faulty_ours": "freed after a failed fmi2Terminate"}


@pytest.mark.parametrize("fmu,signum", [("faulty", signal.SIGINT), ("faulty_ours", signal.SIGINT),
                                        ("faulty_ours", signal.SIGTERM)])
def test_second_signal_aborts_inside_the_fmu(fmus, tmp_path, fmu, signum):
    proc, marker, lines = _blocking_run(fmus, tmp_path, fmu)
    try:
        _wait_for(marker.exists, "the FMU to block")
        proc.send_signal(signum)
        _wait_for_line(lines, "received: stopping after the current step")
        proc.send_signal(signum)  # never released: only the abort can end the step
        proc.wait(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 128 + signum, "the exit status names the signal that aborted the run"
    out = tmp_path / "out"
    s = summary_of(out)
    name = signal.Signals(signum).name
    assert s["status"] == "interrupted" and f"aborted at once by a second {name}" in s["error"], s["error"]
    assert s["steps"] == 3 and s["teardown"] == {"src": "terminated and freed", "bad": ABORTED_TEARDOWN[fmu]}
    whole_rows(out, 3)


# ---- messages name the component and the block's own label ----------------------------------------------

def test_plant_failure_names_the_component_and_its_robot(built_fmus, tmp_path):
    """The second robot's plant instance is the A465-default FMU bound to the A255, with a contact force of
    1e308 N (finite: a NaN is refused before time zero) that makes its state non-finite: its own message names
    the robot by its bound robot.index (``robot 2``: an FMU knows no scenario's robot names), the master's
    names the SSP component."""
    spec = SystemSpec(components=[ComponentSpec(
        "plant_A255", str(built_fmus["CoopfmuPlant"]), use_start_values="all",
        parameters=[ParameterValue("robot.index", "Integer", 2), ParameterValue("Fc_x", "Real", 1e308)])],
        stop_time=0.009, step_size=0.001)
    ssp = write_ssp(tmp_path / "plant.ssp", spec)
    proc = subprocess.run([sys.executable, "-m", "coopfmu", "run", str(ssp), "--out", str(tmp_path / "out")],
                          capture_output=True, text=True, encoding="utf-8", timeout=120)
    assert proc.returncode == 1
    s = summary_of(tmp_path / "out")
    assert s["status"] == "failed" and s["stopped_by"]["component"] == "plant_A255"
    # our binary: the block's exception is fmi2Error of that instance, which is then only freed
    assert s["stopped_by"]["status"] == "fmi2Error" and s["teardown"] == {"plant_A255": "freed after fmi2Error"}
    assert "component 'plant_A255'" in s["error"] and "plant robot 2: state became non-finite" in s["error"]
    assert "robot 1" not in s["error"]
