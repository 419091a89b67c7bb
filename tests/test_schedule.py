"""The compiled exchange schedule (master/schedule.py, its ticks in Python or in C: master/native_schedule.py)
against the generic exchange it replaces in the step loop.

The schedule promises the generic exchange's calls, in its order, with its arguments: so every recorded value is
equal to the bit, every call count equal, and every FMI status ends the run as the generic path ends it (the
README's outcome table, tested row by row on the generic path in tests/test_run_outcomes.py).  Each system runs
three times in one process, once per path (``FixedStepAlgorithm.compiled`` and ``.native``).  The C step loop is
compiled with the machine's C compiler, which the tests require: without one the C path's checks fail.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent / "master_fmus"))
import master_test_support as support  # noqa: E402

from master import ComponentSpec, ConnectionSpec, MasterError, ParameterValue, SystemSpec, run_system  # noqa: E402
from master.algorithm import FixedStepAlgorithm, make_algorithm  # noqa: E402
from master.system import load_system  # noqa: E402

MODES = support.C_FAULT_MODES
#: what a summary says that depends on the wall clock, not on the run
_WALL = {"wall_time_s", "init_wall_time_s", "real_time_factor", "exchange"}


@pytest.fixture(scope="module")
def fmus(tmp_path_factory, c_fmus):
    return {**support.build_all(tmp_path_factory.mktemp("schedule_fmus")), **c_fmus}


def comp(fmus, name, fmu, step=None, **params) -> ComponentSpec:
    return ComponentSpec(name, str(fmus[fmu]), parameters=[ParameterValue(k, "", v) for k, v in params.items()],
                         step_size=step)


def conn(a: str, b: str, **kw) -> ConnectionSpec:
    (ae, ac), (be, bc) = a.split(".", 1), b.split(".", 1)
    return ConnectionSpec(ae, ac, be, bc, **kw)


def two_mass(fmus) -> SystemSpec:
    """Multi-rate (masses at 1 ms, the PD controller at 3 ms), a feedback cycle, direct feedthrough, a scaled
    connection (factor and offset)."""
    return SystemSpec(components=[comp(fmus, "mass1", "mass", step=0.001, m=1.0),
                                  comp(fmus, "spring", "springmass", step=0.001, m=1.0, k=100.0, c=1.0, n_sub=10),
                                  comp(fmus, "ctrl", "pd", step=0.003, kp=50.0, kd=5.0, r=0.1)],
                      connections=[conn("mass1.x", "spring.x_in"), conn("mass1.v", "spring.v_in"),
                                   conn("spring.F", "mass1.F2", factor=0.5, offset=0.25), conn("ctrl.F", "mass1.F1"),
                                   conn("mass1.x", "ctrl.x"), conn("mass1.v", "ctrl.v")],
                      stop_time=0.3, step_size=0.001)


def chain(fmus) -> SystemSpec:
    """A feedthrough chain into a hold, and a ramp that holds still (slope 0): its value never changes, so the
    input it feeds is set once and the gain's output read once."""
    return SystemSpec(components=[comp(fmus, "src", "ramp", offset=1.0, slope=2.0), comp(fmus, "g1", "gain", k=2.0),
                                  comp(fmus, "still", "ramp", offset=3.0, slope=0.0), comp(fmus, "g2", "gain", k=3.0),
                                  comp(fmus, "hold", "hold", y0=-1.0)],
                      connections=[conn("src.y", "g1.u"), conn("g1.y", "hold.u"), conn("still.y", "g2.u")],
                      stop_time=1.0, step_size=0.1)


def typed_ports(fmus) -> SystemSpec:
    return SystemSpec(components=[comp(fmus, "count", "counter"), comp(fmus, "sel", "select")],
                      connections=[conn("count.n", "sel.i"), conn("count.odd", "sel.b"), conn("count.label", "sel.s")],
                      stop_time=0.7, step_size=0.1)


#: the step loop's paths: name -> (FixedStepAlgorithm.compiled, .native)
PATHS = {"generic": (False, False), "python": (True, False), "c": (True, True)}


def all_paths(monkeypatch, run) -> dict[str, object]:
    """``run()`` on the generic exchange, then on the compiled schedule in Python, then in C."""
    out = {}
    for name, (compiled, native) in PATHS.items():
        monkeypatch.setattr(FixedStepAlgorithm, "compiled", compiled)
        monkeypatch.setattr(FixedStepAlgorithm, "native", native)
        out[name] = run()
    return out


def same_runs(runs: dict[str, object], real_only: bool = True) -> None:
    """The compiled paths' runs equal the generic one's; the C path stepped in C when every value is Real."""
    assert runs["generic"].summary["exchange"].startswith("generic")
    assert runs["python"].summary["exchange"] == "compiled, in Python: the C step loop is switched off"
    if real_only:
        assert runs["c"].summary["exchange"] == "compiled, in C"
    else:
        assert runs["c"].summary["exchange"].startswith("compiled, in Python: ")
        assert "is String (the C step loop exchanges Real, Integer and Boolean values)" in runs["c"].summary["exchange"]
    for name in ("python", "c"):
        same_run(runs["generic"], runs[name])


def same_run(generic, compiled) -> None:
    assert list(generic.columns) == list(compiled.columns)
    for name, column in generic.columns.items():
        np.testing.assert_array_equal(compiled.columns[name], column, err_msg=name)
    assert {k: v for k, v in generic.summary.items() if k not in _WALL} == \
        {k: v for k, v in compiled.summary.items() if k not in _WALL}


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("feedthrough", ["resolve", "delay"])
@pytest.mark.parametrize("build", [two_mass, chain, typed_ports])
def test_compiled_schedule_gives_the_generic_values_and_calls(fmus, monkeypatch, algorithm, feedthrough, build):
    runs = all_paths(monkeypatch, lambda: run_system(build(fmus), None, algorithm=algorithm,
                                                     feedthrough=feedthrough))
    same_runs(runs, real_only=build is not typed_ports)


def test_unchanged_inputs_are_not_set_again(fmus, monkeypatch):
    """The still ramp's output never changes: g2's input is set at t0 only, g2 is read once after its steps."""
    res = run_system(chain(fmus), None)
    assert res.summary["exchange"] == "compiled, in C"
    steps = res.summary["steps"]
    assert res.summary["fmu_calls"]["g2"]["set"] <= 3  # start values, Initialization Mode, nothing while stepping
    assert res.summary["fmu_calls"]["g2"]["doStep"] == steps
    np.testing.assert_array_equal(res["g2.y"], 9.0)


def fault_system(fmus, fmu: str, **params) -> SystemSpec:
    bad = ComponentSpec("bad", str(fmus[fmu]), parameters=[ParameterValue(k, "", v) for k, v in params.items()])
    ramp = ComponentSpec("src", str(fmus["ramp"]), parameters=[ParameterValue("slope", "", 1.0)])
    return SystemSpec(components=[ramp, bad], stop_time=1.0, step_size=0.1)


@pytest.mark.parametrize("fmu,params,status", [
    ("cfault", dict(mode=MODES["warning"], fail_at=0.55), "completed"),
    ("cfault", dict(mode=MODES["terminate"], fail_at=0.35), "terminated"),
    ("cfault", dict(mode=MODES["discard"], fail_at=0.35, max_step_s=0.03), "completed"),  # retried in halves
    ("cfault_fixed", dict(mode=MODES["discard"], fail_at=0.35), "discarded"),
    ("cfault", dict(mode=MODES["error"], fail_at=0.35), "failed"),
    ("cfault", dict(mode=MODES["fatal"], fail_at=0.35), "failed"),
    ("cfault", dict(mode=MODES["nan"], fail_at=0.35), "failed"),
    ("faulty", dict(mode=4, fail_at=0.35), "failed"),  # a Python exception: fmi2Fatal
])
def test_fmi_statuses_end_the_run_as_on_the_generic_path(fmus, monkeypatch, tmp_path, fmu, params, status):
    def run():
        out = tmp_path / f"run{len(list(tmp_path.iterdir()))}"
        try:
            res = run_system(fault_system(fmus, fmu, **params), out)
        except MasterError as e:
            res = e.result
        return res, (out / "results.csv").read_bytes()

    runs = all_paths(monkeypatch, run)
    for name in ("python", "c"):
        assert runs[name][0].summary["status"] == status, name
        assert runs[name][1] == runs["generic"][1], name
    same_runs({name: res for name, (res, _) in runs.items()})


def test_recording_only_outputs_are_read_after_every_input_is_set(fmus, monkeypatch):
    """spring.x and spring.v feed nothing (recorded only) and the spring has direct feedthrough (F): they are
    read in the exchange's last stage, after all inputs; the masses' state outputs, which others read, early."""
    monkeypatch.setattr(FixedStepAlgorithm, "compiled", False)  # the plan alone: no FMU is loaded
    spec = two_mass(fmus)
    system = load_system(spec)
    try:
        alg = make_algorithm("gauss-seidel", system)
        alg.setup({name: _NoFmu() for name in system.components})
        plan = alg.plans["step"]
        last = {o.key for g in plan[-1].get_groups for o in g.nodes}
        assert last == {"spring.x", "spring.v"}
        assert not plan[-1].set_groups and all(not st.set_groups for st in plan[:1])
        first_read = next(st for st in plan if st.get_groups)
        assert {"mass1.x", "mass1.v"} <= {o.key for g in first_read.get_groups for o in g.nodes}
    finally:
        spec.cleanup()


class _NoFmu:
    """An instance stand-in for planning only (no call is made)."""

    def batch(self, type_, vrs):
        return None
