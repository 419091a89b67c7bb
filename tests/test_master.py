"""Tests of the generic co-simulation master (``master/``) with the tests' own FMUs.

The FMUs (sources in ``tests/master_fmus/``) are built once per session with
pythonfmu (plus one C FMU compiled with gcc, for a genuine ``fmi2Error``) and run
through fmpy.  Assertions are derived from the physics / the documented
semantics (delay table in ``master/run.py``), never copied from a run.
"""

from __future__ import annotations

import csv
import json
import math
import re
import shutil
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

sys.path.insert(0, str(Path(__file__).resolve().parent / "master_fmus"))
import master_test_support as support  # noqa: E402

from master import (  # noqa: E402
    ComponentSpec,
    ConnectionSpec,
    MasterError,
    ParameterValue,
    SystemCheckError,
    SystemSpec,
    inspect,
    read_ssp,
    run_system,
    write_ssp,
)
from master.ssp import NS  # noqa: E402
from fmus.model_description import patch_model_description  # noqa: E402


@pytest.fixture(scope="session")
def fmus(tmp_path_factory):
    return support.build_all(tmp_path_factory.mktemp("master_fmus"))


def comp(fmus, name, fmu, step=None, use_start=None, **params):
    return ComponentSpec(
        name,
        str(fmus[fmu]),
        parameters=[ParameterValue(k, "", v) for k, v in params.items()],
        step_size=step,
        use_start_values=use_start,
    )


def conn(a: str, b: str, **kw) -> ConnectionSpec:
    (ae, ac), (be, bc) = a.split(".", 1), b.split(".", 1)
    return ConnectionSpec(ae, ac, be, bc, **kw)


def read_csv(path: Path) -> tuple[list[str], list[list[str]]]:
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    return rows[0], rows[1:]


def ssd_folder(tmp: Path, body: str, fmus: dict[str, Path], experiment: str = "") -> Path:
    """A system folder with a hand-written SystemStructure.ssd and FMUs in resources/."""
    tmp.mkdir(parents=True, exist_ok=True)
    (tmp / "resources").mkdir(exist_ok=True)
    for name, path in fmus.items():
        shutil.copy(path, tmp / "resources" / name)
    (tmp / "SystemStructure.ssd").write_text(
        f"""<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription version="1.0" name="test"
    xmlns:ssd="{NS['ssd']}" xmlns:ssc="{NS['ssc']}" xmlns:ssv="{NS['ssv']}"
    xmlns:osp="{NS['osp']}" xmlns:cf="{NS['cf']}">
  <ssd:System name="test">
{body}
  </ssd:System>
  {experiment}
</ssd:SystemStructureDescription>
""", encoding="utf-8"
    )
    return tmp


def experiment(start=0.0, stop=1.0, step=0.1) -> str:
    return f"""<ssd:DefaultExperiment startTime="{start}" stopTime="{stop}">
    <ssd:Annotations><ssc:Annotation type="com.opensimulationplatform">
      <osp:Algorithm><osp:FixedStepAlgorithm baseStepSize="{step}"/></osp:Algorithm>
    </ssc:Annotation></ssd:Annotations>
  </ssd:DefaultExperiment>"""


# ----------------------------------------------------------------------------
# delays (documented table in master/run.py)
# ----------------------------------------------------------------------------


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_feedthrough_chain_delays(fmus, tmp_path, algorithm):
    """ramp -> gain(2) -> gain(3) -> hold: direct feedthrough passes a value within
    the same communication point under both algorithms; the hold (state, no
    feedthrough) sees its input with 0 steps delay under Gauss-Seidel (source
    stepped first) and 1 step under Jacobi."""
    offset, slope, y0 = 1.0, 2.0, -1.0
    spec = SystemSpec(
        name="chain",
        components=[comp(fmus, "src", "ramp", offset=offset, slope=slope), comp(fmus, "g1", "gain", k=2.0),
                    comp(fmus, "g2", "gain", k=3.0), comp(fmus, "hold", "hold", y0=y0)],
        connections=[conn("src.y", "g1.u"), conn("g1.y", "g2.u"), conn("g2.y", "hold.u")],
        stop_time=1.0, step_size=0.1,
    )
    res = run_system(write_ssp(tmp_path / "chain.ssp", spec), tmp_path / "out", algorithm=algorithm)
    t = res.time
    n = round(1.0 / 0.1)
    assert len(t) == n + 1
    np.testing.assert_array_equal(t, 0.0 + np.arange(n + 1) * 0.1)  # t0 + k*h, not accumulated
    np.testing.assert_allclose(res["src.y"], offset + slope * t, rtol=1e-15)
    np.testing.assert_array_equal(res["g1.y"], 2.0 * res["src.y"])
    np.testing.assert_array_equal(res["g2.y"], 3.0 * res["g1.y"])
    hold, g2 = res["hold.y"], res["g2.y"]
    assert hold[0] == y0  # no feedthrough: the initial output is the FMU's own
    if algorithm == "gauss-seidel":
        np.testing.assert_array_equal(hold[1:], g2[1:])  # 0 steps
        assert res.summary["order"] == ["src", "g1", "g2", "hold"]
        assert all(d["delay_steps"] == 0 for d in res.summary["delays"])
    else:
        np.testing.assert_array_equal(hold[1:], g2[:-1])  # 1 step
        assert all(d["delay_steps"] == 1 for d in res.summary["delays"])


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_feedback_ring_delays(fmus, tmp_path, algorithm):
    """Two holds in a ring, each adding 1 per step: a(k+1) = b(k)+1 always (b is
    later in the Gauss-Seidel order / Jacobi); b(k+1) = a(k+1)+1 under
    Gauss-Seidel (0 delay), a(k)+1 under Jacobi (1 step)."""
    spec = SystemSpec(
        components=[comp(fmus, "a", "hold", offset=1.0), comp(fmus, "b", "hold", offset=1.0)],
        connections=[conn("a.y", "b.u"), conn("b.y", "a.u")],
        stop_time=0.8, step_size=0.1,
    )
    res = run_system(spec, None, algorithm=algorithm)
    k = np.arange(len(res.time))
    a, b = res["a.y"], res["b.y"]
    if algorithm == "gauss-seidel":
        assert res.summary["order"] == ["a", "b"]
        np.testing.assert_array_equal(b, 2.0 * k)
        np.testing.assert_array_equal(a[1:], 2.0 * k[1:] - 1)
        delays = {d["connection"]: d["delay_steps"] for d in res.summary["delays"]}
        assert delays == {"a.y -> b.u": 0, "b.y -> a.u": 1}
    else:
        np.testing.assert_array_equal(a, k * 1.0)
        np.testing.assert_array_equal(b, k * 1.0)


def ramp_gain_hold(fmus, **kw) -> SystemSpec:
    """ramp r(t) = 1 + 2t -> gain (y = 3u, direct feedthrough) -> hold (y(t_k+1) = u held over the step)."""
    return SystemSpec(
        components=[comp(fmus, "src", "ramp", offset=1.0, slope=2.0), comp(fmus, "g", "gain", k=3.0),
                    comp(fmus, "hold", "hold", y0=-1.0)],
        connections=[conn("src.y", "g.u"), conn("g.y", "hold.u")], stop_time=1.0, step_size=0.1, **kw)


def test_delayed_feedthrough_reads_outputs_after_dostep_only(fmus, tmp_path):
    """--feedthrough delay (libcosim's semantics), exactly per step under Jacobi: the gain's output is read
    after its doStep, computed from the input it held during that step, g(t_k+1) = 3 r(t_k) (g(t0) = 3 r(t0):
    initialization is resolved); the hold receives that value at t_k+1 and shows it one step later,
    hold(t_k+1) = g(t_k). With ``resolve`` the gain is re-evaluated at t_k+1: g(t_k) = 3 r(t_k).
    Without the master honouring the mode the two runs are the same (only tests/test_libcosim.py caught it)."""
    delayed = run_system(ramp_gain_hold(fmus), tmp_path / "delay", algorithm="jacobi", feedthrough="delay")
    resolved = run_system(ramp_gain_hold(fmus), None, algorithm="jacobi", feedthrough="resolve")
    t = delayed.time
    r = 1.0 + 2.0 * t
    np.testing.assert_array_equal(t, np.arange(11) * 0.1)
    np.testing.assert_allclose(delayed["g.y"], 3.0 * np.concatenate([r[:1], r[:-1]]), rtol=1e-15)
    np.testing.assert_array_equal(delayed["hold.y"][1:], delayed["g.y"][:-1])
    assert delayed["hold.y"][0] == -1.0
    np.testing.assert_allclose(resolved["g.y"], 3.0 * r, rtol=1e-15)
    np.testing.assert_array_equal(resolved["hold.y"][1:], resolved["g.y"][:-1])
    table = {d["connection"]: (d["delay_steps"], d["feedthrough_delayed"]) for d in delayed.summary["delays"]}
    assert table == {"src.y -> g.u": (1, False), "g.y -> hold.u": (1, True)}  # the ramp has no feedthrough
    assert {d["connection"]: d["feedthrough_delayed"] for d in resolved.summary["delays"]} == {
        "src.y -> g.u": False, "g.y -> hold.u": False}
    s = json.loads((tmp_path / "delay" / "summary.json").read_text(encoding="utf-8"))
    assert s["feedthrough"] == "delay" and s["delays"] == delayed.summary["delays"]


def test_delayed_feedthrough_under_gauss_seidel_sets_inputs_before_each_step(fmus):
    """Under Gauss-Seidel every component's inputs are set from the components stepped before it, so the gain
    steps with r(t_k+1) and its output read after the step is 3 r(t_k+1): the same values as ``resolve``, the
    delay table still saying which outputs are read after doStep only."""
    delayed = run_system(ramp_gain_hold(fmus), None, algorithm="gauss-seidel", feedthrough="delay")
    r = 1.0 + 2.0 * delayed.time
    np.testing.assert_allclose(delayed["g.y"], 3.0 * r, rtol=1e-15)
    np.testing.assert_array_equal(delayed["hold.y"][1:], delayed["g.y"][1:])
    table = {d["connection"]: (d["delay_steps"], d["feedthrough_delayed"]) for d in delayed.summary["delays"]}
    assert table == {"src.y -> g.u": (0, False), "g.y -> hold.u": (0, True)}


def test_the_ssp_start_time_is_the_first_communication_point(fmus, tmp_path):
    """ssd:DefaultExperiment startTime = 0.5 s: rows from 0.5 s, and the FMUs set up at 0.5 s (the ramp
    computes r(t) = 1 + 2t from the start time it is given)."""
    body = """<ssd:Elements>
      <ssd:Component name="src" source="resources/ramp.fmu">
        <ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues>
          <ssv:ParameterSet version="1.0" name="p"><ssv:Parameters>
            <ssv:Parameter name="offset"><ssv:Real value="1"/></ssv:Parameter>
            <ssv:Parameter name="slope"><ssv:Real value="2"/></ssv:Parameter>
          </ssv:Parameters></ssv:ParameterSet>
        </ssd:ParameterValues></ssd:ParameterBinding></ssd:ParameterBindings>
      </ssd:Component>
    </ssd:Elements>"""
    folder = ssd_folder(tmp_path / "sys", body, {"ramp.fmu": fmus["ramp"]}, experiment(0.5, 1.5, 0.1))
    res = run_system(folder, None)
    np.testing.assert_array_equal(res.time, 0.5 + np.arange(11) * 0.1)  # t0 + k*h from the integer k
    np.testing.assert_allclose(res["src.y"], 1.0 + 2.0 * res.time, rtol=1e-15)
    assert (res.summary["start_time"], res.summary["steps"], res.summary["simulated_time_s"]) == (0.5, 10, 1.0)


def test_gauss_seidel_breaks_a_ring_at_the_component_without_feedthrough(fmus):
    """A mass (outputs x, v: states) and a spring-damper with a second mass (output F depends directly on
    x_in, v_in) in a ring, the spring declared first. The loop must be broken at the mass, whose outputs are
    final after its step: order [mass, spring], the spring stepping with the mass's end-of-step x, v.
    Reference: the same exchange computed here with both FMUs' documented integrators."""
    p = dict(m1=1.0, m2=2.0, k=50.0, c=2.0, x10=0.1, n_sub=10)
    spec = SystemSpec(
        components=[comp(fmus, "spring", "springmass", m=p["m2"], k=p["k"], c=p["c"], n_sub=p["n_sub"]),
                    comp(fmus, "mass", "mass", m=p["m1"], x0=p["x10"], F1=0.0)],
        connections=[conn("mass.x", "spring.x_in"), conn("mass.v", "spring.v_in"), conn("spring.F", "mass.F2")],
        stop_time=1.0, step_size=0.01)
    res = run_system(spec, None, algorithm="gauss-seidel")
    assert res.summary["order"] == ["mass", "spring"]
    assert {d["connection"]: d["delay_steps"] for d in res.summary["delays"]} == {
        "mass.x -> spring.x_in": 0, "mass.v -> spring.v_in": 0, "spring.F -> mass.F2": 1}
    x1, v1, x2, v2 = p["x10"], 0.0, 0.0, 0.0
    h, expected = 0.01, [(x1, v1, x2, v2)]
    for _ in range(100):
        a1 = (p["k"] * (x2 - x1) + p["c"] * (v2 - v1)) / p["m1"]  # F at t_k, consistent with x1(t_k)
        x1, v1 = x1 + v1 * h + 0.5 * a1 * h * h, v1 + a1 * h
        x2, v2 = _rk4_spring(x2, v2, x1, v1, h, p)  # the mass's end-of-step values, held over the step
        expected.append((x1, v1, x2, v2))
    expected = np.array(expected)
    for j, name in enumerate(("mass.x", "mass.v", "spring.x", "spring.v")):
        np.testing.assert_allclose(res[name], expected[:, j], rtol=1e-12, atol=1e-15, err_msg=name)


def _rk4_spring(x: float, v: float, x_in: float, v_in: float, h: float, p: dict) -> tuple[float, float]:
    """tests/master_fmus/coopfmu_test_springmass.py's integrator: RK4 on n_sub sub-steps, inputs held."""
    def acc(x_: float, v_: float) -> float:
        return (p["k"] * (x_in - x_) + p["c"] * (v_in - v_)) / p["m2"]

    dt = h / p["n_sub"]
    for _ in range(p["n_sub"]):
        k1x, k1v = v, acc(x, v)
        k2x, k2v = v + 0.5 * dt * k1v, acc(x + 0.5 * dt * k1x, v + 0.5 * dt * k1v)
        k3x, k3v = v + 0.5 * dt * k2v, acc(x + 0.5 * dt * k2x, v + 0.5 * dt * k2v)
        k4x, k4v = v + dt * k3v, acc(x + dt * k3x, v + dt * k3v)
        x += dt / 6.0 * (k1x + 2 * k2x + 2 * k3x + k4x)
        v += dt / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
    return x, v


def test_initialization_uses_initial_unknowns(fmus):
    """Initial outputs are propagated in Initialization Mode in dependency order,
    using ModelStructure/InitialUnknowns: latch1 passes the source value (5)
    through to latch2 before both latch it.  Without InitialUnknowns the master
    (correctly, by the declared Outputs dependencies) reads latch1.y before
    setting its input, so latch2 latches latch1's start value 0."""
    def system(fmu):
        return SystemSpec(
            components=[comp(fmus, "src", "ramp", offset=5.0, slope=1.0), comp(fmus, "l1", fmu),
                        comp(fmus, "l2", fmu)],
            connections=[conn("src.y", "l1.u"), conn("l1.y", "l2.u")],
            stop_time=0.3, step_size=0.1,
        )

    res = run_system(system("latch"), None)
    np.testing.assert_array_equal(res["l1.y"], 5.0)
    np.testing.assert_array_equal(res["l2.y"], 5.0)
    res = run_system(system("latch_noinit"), None)
    np.testing.assert_array_equal(res["l1.y"], 5.0)
    np.testing.assert_array_equal(res["l2.y"], 0.0)


def test_undeclared_dependencies_mean_all_inputs(fmus, tmp_path):
    """Without a dependencies attribute an output depends on all inputs (FMI 2.0):
    the hold ring becomes an algebraic loop.  It is solved by iteration (the holds
    really have no feedthrough, so it converges at once), gives the same values as
    with declared dependencies, and the master warns how to remove the loop."""
    undeclared = tmp_path / "hold_nodeps.fmu"
    with zipfile.ZipFile(fmus["hold"]) as src, zipfile.ZipFile(undeclared, "w") as dst:
        for item in src.infolist():
            blob = src.read(item.filename)
            dst.writestr(item, blob.replace(b' dependencies=""', b"") if item.filename == "modelDescription.xml" else blob)
    spec = SystemSpec(
        components=[ComponentSpec("a", str(undeclared), parameters=[ParameterValue("offset", "Real", 1.0)]),
                    ComponentSpec("b", str(undeclared), parameters=[ParameterValue("offset", "Real", 1.0)])],
        connections=[conn("a.y", "b.u"), conn("b.y", "a.u")],
        stop_time=0.8, step_size=0.1,
    )
    with pytest.warns(UserWarning, match="declare no ModelStructure dependencies"):
        res = run_system(spec, None)
    k = np.arange(len(res.time))
    np.testing.assert_array_equal(res["b.y"], 2.0 * k)
    assert [lp["mode"] for lp in res.summary["algebraic_loops"]] == ["init", "step"]


# ----------------------------------------------------------------------------
# physics
# ----------------------------------------------------------------------------


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_first_order_lag_matches_analytic(fmus, tmp_path, algorithm):
    """x' = (u - x)/T with u = U from a constant source.  The lag integrates exactly
    for a held input, and the source's value reaches it already at t0 (initial
    outputs propagated, not zeros), so x(t) = U + (x0 - U) exp(-t/T) up to
    rounding (~N*eps, N = 200 steps)."""
    U, T, x0 = 3.0, 0.5, 0.2
    (tmp_path / "sys").mkdir()
    (tmp_path / "sys" / "source.ssv").write_text(
        f"""<?xml version="1.0" encoding="UTF-8"?>
<ssv:ParameterSet version="1.0" name="source" xmlns:ssv="{NS['ssv']}">
  <ssv:Parameters>
    <ssv:Parameter name="offset"><ssv:Real value="{U}"/></ssv:Parameter>
  </ssv:Parameters>
</ssv:ParameterSet>""", encoding="utf-8"
    )
    body = f"""
    <ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues>
      <ssv:ParameterSet version="1.0" name="sys"><ssv:Parameters>
        <ssv:Parameter name="lag.x0"><ssv:Real value="{x0}"/></ssv:Parameter>
      </ssv:Parameters></ssv:ParameterSet>
    </ssd:ParameterValues></ssd:ParameterBinding></ssd:ParameterBindings>
    <ssd:Elements>
      <ssd:Component name="src" source="resources/ramp.fmu">
        <ssd:ParameterBindings><ssd:ParameterBinding source="source.ssv"/></ssd:ParameterBindings>
      </ssd:Component>
      <ssd:Component name="lag" source="resources/lag.fmu">
        <ssd:Connectors>
          <ssd:Connector name="u" kind="input"><ssc:Real unit="m"/></ssd:Connector>
          <ssd:Connector name="x" kind="output"><ssc:Real unit="m"/></ssd:Connector>
        </ssd:Connectors>
        <ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues>
          <ssv:ParameterSet version="1.0" name="lag"><ssv:Parameters>
            <ssv:Parameter name="T"><ssv:Real value="{T}"/></ssv:Parameter>
          </ssv:Parameters></ssv:ParameterSet>
        </ssd:ParameterValues></ssd:ParameterBinding></ssd:ParameterBindings>
      </ssd:Component>
    </ssd:Elements>
    <ssd:Connections>
      <ssd:Connection startElement="src" startConnector="y" endElement="lag" endConnector="u"/>
    </ssd:Connections>"""
    folder = ssd_folder(tmp_path / "sys", body, {"ramp.fmu": fmus["ramp"], "lag.fmu": fmus["lag"]},
                        experiment(0.0, 2.0, 0.01))
    with pytest.warns(UserWarning, match="declares no unit"):  # ramp.y has no unit, lag.u is in m
        res = run_system(folder, tmp_path / "out", algorithm=algorithm, record=["lag.*", "src.y"])
    t = res.time
    np.testing.assert_allclose(res["lag.x"], U + (x0 - U) * np.exp(-t / T), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(res["lag.u"], np.full_like(t, U))  # the input had U from t0 on
    assert res["lag.T"][0] == T
    assert res.summary["status"] == "completed" and res.summary["steps"] == 200


def two_mass(fmus, base, fast_step=None, ctrl_step=None, stop=1.998):
    p = dict(m1=1.0, m2=1.0, k=100.0, c=1.0, kp=50.0, kd=5.0, r=0.1)
    spec = SystemSpec(
        name="twomass",
        components=[
            comp(fmus, "mass1", "mass", step=fast_step, m=p["m1"]),
            comp(fmus, "spring", "springmass", step=fast_step, m=p["m2"], k=p["k"], c=p["c"], n_sub=10),
            comp(fmus, "ctrl", "pd", step=ctrl_step, kp=p["kp"], kd=p["kd"], r=p["r"]),
        ],
        connections=[conn("mass1.x", "spring.x_in"), conn("mass1.v", "spring.v_in"), conn("spring.F", "mass1.F2"),
                     conn("ctrl.F", "mass1.F1"), conn("mass1.x", "ctrl.x"), conn("mass1.v", "ctrl.v")],
        stop_time=stop, step_size=base,
    )
    return spec, p


def two_mass_reference(p, H, n):
    """Unsplit plant (both masses, spring-damper) under the same PD controller
    sampled every H with zero-order hold: exact discretization by expm."""
    m1, m2, k, c = p["m1"], p["m2"], p["k"], p["c"]
    A = np.array([[0, 1, 0, 0], [-k / m1, -c / m1, k / m1, c / m1], [0, 0, 0, 1], [k / m2, c / m2, -k / m2, -c / m2]])
    B = np.array([0, 1 / m1, 0, 0])
    M = np.zeros((5, 5))
    M[:4, :4], M[:4, 4] = A, B
    E = scipy.linalg.expm(M * H)
    X = np.zeros((n + 1, 4))
    for i in range(n):
        F = p["kp"] * (p["r"] - X[i, 0]) - p["kd"] * X[i, 1]
        X[i + 1] = E[:4, :4] @ X[i] + E[:4, 4] * F
    return X, A


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_split_two_mass_matches_unsplit_and_multirate_helps(fmus, algorithm):
    """Mass 1 (force in, x/v out) and spring-damper + mass 2 (x/v in, force out) in
    two FMUs, a PD controller at H = 9 ms.  Reference: the unsplit system with the
    same sampled controller.  Splitting holds the coupling force (or position)
    over the exchange step h, a first-order error: per step the velocity of mass 1
    is off by at most max|dF/dt| h^2 / (2 m1), which over the run T builds up to
    max|dF/dt| h T / (2 m1), i.e. a position error of that over omega_n.  Single
    rate exchanges every h = H; multi-rate exchanges the masses every h = H/9
    (controller still at H), which must cut the error by about 9 (first order):
    we require at least 4."""
    H = 0.009
    single, p = two_mass(fmus, base=H)
    multi, _ = two_mass(fmus, base=H / 9, fast_step=H / 9, ctrl_step=H)
    r1 = run_system(single, None, algorithm=algorithm)
    r9 = run_system(multi, None, algorithm=algorithm)
    n = round(1.998 / H)
    assert r1.summary["steps"] == r9.summary["steps"] == n
    assert r9.summary["fmu_calls"]["mass1"]["doStep"] == 9 * n
    assert r9.summary["fmu_calls"]["ctrl"]["doStep"] == n
    X, A = two_mass_reference(p, H, n)
    np.testing.assert_allclose(r1.time, r9.time, rtol=0, atol=1e-12)

    acc = X @ A.T
    dF = np.max(np.abs(p["k"] * (X[:, 3] - X[:, 1]) + p["c"] * (acc[:, 3] - acc[:, 1])))
    omega = math.sqrt(p["k"] * (1 / p["m1"] + 1 / p["m2"]))
    T = 1.998

    def tol(h):
        return dF * h * T / (2 * p["m1"] * omega)

    err = {}
    for label, r in (("single", r1), ("multi", r9)):
        err[label] = max(np.max(np.abs(r["mass1.x"] - X[:, 0])), np.max(np.abs(r["spring.x"] - X[:, 2])))
    assert err["single"] < tol(H)
    assert err["multi"] < tol(H / 9)
    assert err["multi"] < err["single"] / 4
    # the controlled mass reaches the set point region (physics sanity)
    assert abs(r9["mass1.x"][-1] - p["r"]) < 0.05


def test_integer_boolean_string_ports(fmus, tmp_path):
    spec = SystemSpec(
        components=[comp(fmus, "count", "counter"), comp(fmus, "sel", "select")],
        connections=[conn("count.n", "sel.i"), conn("count.odd", "sel.b"), conn("count.label", "sel.s")],
        stop_time=0.7, step_size=0.1,
    )
    res = run_system(spec, tmp_path / "out")
    k = np.arange(8)
    assert res["count.n"].dtype == np.int64 and res["count.odd"].dtype == np.bool_
    np.testing.assert_array_equal(res["count.n"], k)
    np.testing.assert_array_equal(res["count.odd"], k % 2 == 1)
    np.testing.assert_array_equal(res["sel.n_out"], k)
    np.testing.assert_array_equal(res["sel.y"], np.where(k % 2 == 1, k, -k).astype(float))
    assert list(res["sel.s_out"]) == [f"n={i}!" for i in k]
    header, rows = read_csv(tmp_path / "out" / "results.csv")
    assert header[0] == "time"
    col = header.index("count.odd")
    assert [r[col] for r in rows] == [str(int(i % 2)) for i in k]


def test_algebraic_loop_fixed_point(fmus, tmp_path):
    """sum.y = src.y + 0.5*sum.y (loop through two feedthrough FMUs) => sum.y = 2*src.y."""
    spec = SystemSpec(
        components=[comp(fmus, "src", "ramp", offset=1.0, slope=1.0), comp(fmus, "sum", "sum"),
                    comp(fmus, "g", "gain", k=0.5)],
        connections=[conn("src.y", "sum.u1"), conn("sum.y", "g.u"), conn("g.y", "sum.u2")],
        stop_time=0.5, step_size=0.1,
    )
    with pytest.warns(UserWarning, match="algebraic loop through"):
        res = run_system(spec, None)
    np.testing.assert_allclose(res["sum.y"], 2 * res["src.y"], rtol=1e-8)
    loops = res.summary["algebraic_loops"]
    assert loops and {"sum.y", "g.y"} <= set(loops[-1]["variables"])

    spec.components[2].parameters = [ParameterValue("k", "Real", 2.0)]  # y = s + 2y: diverges
    with pytest.raises(MasterError, match="algebraic loop did not converge") as ei, pytest.warns(UserWarning):
        run_system(spec, tmp_path / "out")
    assert "sum.y" in str(ei.value) and "g.y" in str(ei.value)


def test_multirate_cross_rate_hold(fmus):
    """A slow ramp (3 base steps) feeding a fast hold: the fast side holds the slow
    value between the slow component's steps; the slow side sees the fast output at
    its own boundaries only."""
    spec = SystemSpec(
        components=[comp(fmus, "slow", "ramp", step=0.3, slope=1.0), comp(fmus, "fast", "hold", step=0.1)],
        connections=[conn("slow.y", "fast.u")],
        stop_time=1.2, step_size=0.1,
    )
    res = run_system(spec, None)
    assert res.summary["step_size"] == pytest.approx(0.3)
    np.testing.assert_allclose(res.time, np.arange(5) * 0.3, atol=1e-15)
    # at T_K the fast hold has held slow.y(T_{K-1}) over its last sub-step
    np.testing.assert_allclose(res["fast.y"][1:], res["slow.y"][:-1], rtol=1e-15)


# ----------------------------------------------------------------------------
# checks before time zero
# ----------------------------------------------------------------------------


def check_problems(excinfo) -> list[str]:
    return [str(p) for p in excinfo.value.problems]


def test_malformed_xml(tmp_path):
    (tmp_path / "SystemStructure.ssd").write_text("<ssd:SystemStructureDescription version='1.0'>\n<oops",
                                                  encoding="utf-8")
    with pytest.raises(SystemCheckError) as ei:
        run_system(tmp_path, tmp_path / "out")
    (p,) = check_problems(ei)
    assert "SystemStructure.ssd" in p and "malformed XML" in p
    assert json.loads((tmp_path / "out" / "summary.json").read_text(encoding="utf-8"))["status"] == "failed"


def test_missing_and_corrupt_fmu(fmus, tmp_path):
    body = """<ssd:Elements>
      <ssd:Component name="a" source="resources/missing.fmu"/>
      <ssd:Component name="b" source="resources/broken.fmu"/>
      <ssd:Component name="c" source="resources/notco.fmu"/>
      <ssd:Component name="d" source="resources/badxml.fmu"/>
    </ssd:Elements>"""
    folder = ssd_folder(tmp_path / "sys", body, {}, experiment())
    data = Path(fmus["gain"]).read_bytes()
    (folder / "resources" / "broken.fmu").write_bytes(data[: len(data) // 2])  # truncated download
    # a zip whose modelDescription has no <CoSimulation> (Model Exchange only)
    with zipfile.ZipFile(fmus["gain"]) as src, zipfile.ZipFile(folder / "resources" / "notco.fmu", "w") as dst:
        for item in src.infolist():
            blob = src.read(item.filename)
            if item.filename == "modelDescription.xml":
                blob = re.sub(rb"<CoSimulation [^>]*/>", b'<ModelExchange modelIdentifier="CoopfmuTestGain"/>', blob)
            dst.writestr(item, blob)
    with zipfile.ZipFile(fmus["gain"]) as src, zipfile.ZipFile(folder / "resources" / "badxml.fmu", "w") as dst:
        for item in src.infolist():
            blob = src.read(item.filename)
            dst.writestr(item, blob.replace(b"</ModelVariables>", b"") if item.filename == "modelDescription.xml" else blob)
    with pytest.raises(SystemCheckError) as ei:
        run_system(folder, None)
    probs = check_problems(ei)
    assert len(probs) == 4
    assert any("missing.fmu" in p and "a:" in p and "not found" in p for p in probs)
    assert any("broken.fmu" in p and "b:" in p and "truncated or corrupt archive" in p for p in probs)
    assert any("notco.fmu" in p and "c:" in p and "not a co-simulation FMU" in p for p in probs)
    assert any("badxml.fmu" in p and "d:" in p and "invalid modelDescription.xml" in p for p in probs)


def base_spec(fmus, connections, components=None, **kw):
    components = components or [comp(fmus, "src", "ramp"), comp(fmus, "g", "gain"), comp(fmus, "sel", "select")]
    return SystemSpec(components=components, connections=connections, stop_time=1.0, step_size=0.1, **kw)


@pytest.mark.parametrize(
    "connection, expected",
    [
        (conn("g.y", "sel.no_such"), ["sel.no_such", "has no variable 'no_such'", "inputs ['i', 'b', 's']"]),
        (conn("nobody.y", "g.u"), ["no component named 'nobody'"]),
        (conn("src.y", "g.y"), ["must connect an output to an input", "'output'"]),
        (conn("src.y", "sel.b"), ["type mismatch", "src.y is Real", "sel.b is Boolean"]),
    ],
)
def test_bad_connections(fmus, connection, expected):
    spec = base_spec(fmus, [connection], components=[comp(fmus, "src", "ramp"), comp(fmus, "g", "gain", use_start="all"),
                                                     comp(fmus, "sel", "select", use_start="all")])
    with pytest.raises(SystemCheckError) as ei:
        run_system(spec, None)
    (p,) = check_problems(ei)
    for e in expected:
        assert e in p, p


def test_unit_mismatch_and_missing_unit_warning(fmus):
    spec = base_spec(fmus, [conn("a.y", "b.u")],
                     components=[comp(fmus, "a", "gain_m", use_start="all"), comp(fmus, "b", "gain_s")])
    with pytest.raises(SystemCheckError) as ei:
        run_system(spec, None)
    (p,) = check_problems(ei)
    assert "unit mismatch" in p and "'m'" in p and "'s'" in p and "a.y" in p and "b.u" in p
    # a linear transformation is the declared conversion: accepted
    spec.connections = [conn("a.y", "b.u", factor=1.0, offset=0.0)]
    assert run_system(spec, None).summary["status"] == "completed"


def test_unconnected_input_rule(fmus):
    spec = base_spec(fmus, [], components=[comp(fmus, "g", "gain")])
    with pytest.raises(SystemCheckError) as ei:
        run_system(spec, None)
    (p,) = check_problems(ei)
    assert "g.u" in p and "not connected and has no value" in p and "UseStartValues" in p
    # bound in the SSP: fine, and the value is used
    spec.components[0].parameters = [ParameterValue("u", "Real", 2.0), ParameterValue("k", "Real", 3.0)]
    assert run_system(spec, None)["g.y"][-1] == 6.0
    # annotated to keep the FMU's start value
    spec.components[0] = comp(fmus, "g", "gain", use_start={"u"}, k=3.0)
    res = run_system(spec, None)
    assert res["g.y"][0] == 0.0 and res.summary["components"]["g"]["defaulted_inputs"] == ["u"]


def test_bad_parameter_bindings(fmus):
    spec = base_spec(fmus, [conn("src.y", "g.u")], components=[
        comp(fmus, "src", "ramp"), ComponentSpec("g", str(fmus["gain"]), parameters=[
            ParameterValue("kk", "Real", 1.0), ParameterValue("k", "Integer", 1), ParameterValue("y", "Real", 1.0)])])
    with pytest.raises(SystemCheckError) as ei:
        run_system(spec, None, parameter_overrides={"g.nope": 1.0, "src.slope": "fast"})
    probs = check_problems(ei)
    assert len(probs) == 5
    assert any("g.kk" in p and "did you mean 'k'" in p for p in probs)
    assert any("g.k" in p and "ssv:Integer but the variable is Real" in p for p in probs)
    assert any("g.y" in p and "causality 'output'" in p for p in probs)
    assert any("g.nope" in p for p in probs)
    assert any("src.slope" in p and "expected a number" in p for p in probs)


def test_step_size_must_divide_stop_time(fmus):
    spec = base_spec(fmus, [conn("src.y", "g.u")], components=[comp(fmus, "src", "ramp"), comp(fmus, "g", "gain")])
    spec.step_size = 0.3
    with pytest.raises(SystemCheckError) as ei:
        run_system(spec, None)
    (p,) = check_problems(ei)
    assert "0.3" in p and "does not divide" in p and "0.9" in p and "1.2" in p
    # and a component step that is not a multiple of the base step
    spec.step_size, spec.components[1].step_size = 0.1, 0.25
    with pytest.raises(SystemCheckError, match="not an integer multiple of the base step"):
        run_system(spec, None)
    # overrides are checked the same way; 0.25 s divides 1 s
    spec.components[1].step_size = None
    assert run_system(spec, None, step_size=0.25).summary["steps"] == 4


def test_all_problems_reported_at_once(fmus, tmp_path):
    spec = SystemSpec(
        components=[comp(fmus, "src", "ramp"), comp(fmus, "g", "gain"), comp(fmus, "m", "gain_m"),
                    comp(fmus, "s", "gain_s"), ComponentSpec("x", str(tmp_path / "nope.fmu"))],
        connections=[conn("src.y", "g.nope"), conn("src.y", "src.y"), conn("m.y", "s.u")],
        stop_time=1.0, step_size=0.3,
    )
    with pytest.raises(SystemCheckError) as ei:
        run_system(spec, None)
    text = str(ei.value)
    for needle in ("nope.fmu", "has no variable 'nope'", "must connect an output to an input", "unit mismatch",
                   "g.u: input is not connected", "m.u: input is not connected", "does not divide"):
        assert needle in text
    assert len(ei.value.problems) == 7


# ----------------------------------------------------------------------------
# errors mid-run
# ----------------------------------------------------------------------------


def assert_partial_output(out: Path, completed_steps: int, h: float):
    header, rows = read_csv(out / "results.csv")
    assert header[0] == "time"
    assert len(rows) == completed_steps + 1  # t0 plus every completed step
    assert float(rows[-1][0]) == pytest.approx(completed_steps * h)
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert summary["status"] == "failed" and summary["steps"] == completed_steps
    return summary


def faulty_system(fmus, fmu, **params):
    return SystemSpec(
        components=[comp(fmus, "src", "ramp", slope=1.0), comp(fmus, "bad", fmu, **params)],
        connections=[], stop_time=1.0, step_size=0.1,
    )


def test_fmu_returning_fmi2error(fmus, c_fmus, tmp_path):
    with pytest.raises(MasterError) as ei:
        run_system(faulty_system({**fmus, **c_fmus}, "cfault", mode=3, fail_at=0.35), tmp_path)
    e = ei.value
    assert (e.component, e.call, e.status) == ("bad", "fmi2DoStep", "fmi2Error")
    assert e.time == pytest.approx(0.4)
    msg = str(e)
    assert "'bad'" in msg and "fmi2DoStep" in msg and "t=0.4" in msg
    assert "simulated solver failure at t=0.4 s (fail_at=0.35 s)" in msg  # the FMU's own log message
    summary = assert_partial_output(tmp_path, 4, 0.1)
    assert "simulated solver failure" in summary["error"]
    assert e.result.summary["status"] == "failed" and len(e.result.time) == 5


def test_fmu_raising_is_fmi2fatal_with_python_message(fmus, tmp_path):
    with pytest.raises(MasterError) as ei:
        run_system(faulty_system(fmus, "faulty", mode=4, fail_at=0.35), tmp_path)
    e = ei.value
    assert (e.component, e.call, e.status) == ("bad", "fmi2DoStep", "fmi2Fatal")
    assert "t=0.4" in str(e) and "RuntimeError" in str(e) and "solver diverged at t=0.4" in str(e)
    assert_partial_output(tmp_path, 4, 0.1)


def test_python_fmu_returning_false_ends_the_run(fmus, tmp_path):
    """pythonfmu answers a do_step that returns False with fmi2Discard and fmi2Terminated = true: the FMU ended
    the simulation (status "terminated", not a failure), rows up to the last whole step."""
    res = run_system(faulty_system(fmus, "faulty", mode=2, fail_at=0.55), tmp_path)
    assert res.summary["status"] == "terminated" and res.summary["error"] is None
    assert res.summary["stopped_by"]["component"] == "bad" and res.summary["stopped_by"]["time_s"] == pytest.approx(0.6)
    assert "cannot complete step at t=0.6" in " ".join(res.summary["fmu_messages"]["bad"])
    header, rows = read_csv(tmp_path / "results.csv")
    assert len(rows) == 7 and float(rows[-1][0]) == pytest.approx(0.6)


def test_nan_output(fmus, tmp_path):
    with pytest.raises(MasterError) as ei:
        run_system(faulty_system(fmus, "faulty", mode=5, fail_at=0.35), tmp_path)
    e = ei.value
    assert (e.component, e.variable) == ("bad", "y") and e.time == pytest.approx(0.5)
    assert "'y' is nan at t=0.5" in str(e)
    assert_partial_output(tmp_path, 4, 0.1)


def test_interrupt_leaves_valid_files(fmus, tmp_path):
    def progress(step, n, t):
        if step == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt) as ei:
        run_system(faulty_system(fmus, "faulty"), tmp_path, progress=progress)
    header, rows = read_csv(tmp_path / "results.csv")
    assert len(rows) == 4
    summary = json.loads((tmp_path / "summary.json").read_text(encoding="utf-8"))
    assert summary["status"] == "interrupted" and summary["steps"] == 3
    assert ei.value.result.summary["status"] == "interrupted"


# ----------------------------------------------------------------------------
# files, summary, SSP writing, inspect, XML patching
# ----------------------------------------------------------------------------


def test_summary_and_csv(fmus, tmp_path):
    spec, _ = two_mass(fmus, base=0.001, fast_step=0.001, ctrl_step=0.009, stop=0.18)
    res = run_system(spec, tmp_path, real_time=50.0, progress=True)
    s = json.loads((tmp_path / "summary.json").read_text(encoding="utf-8"))
    assert s == json.loads(json.dumps(res.summary))
    assert s["status"] == "completed" and s["error"] is None and s["algorithm"] == "gauss-seidel"
    assert s["steps"] == 20 and s["simulated_time_s"] == pytest.approx(0.18)
    assert s["real_time_factor"] == pytest.approx(s["simulated_time_s"] / s["wall_time_s"])
    assert s["real_time"]["enabled"] and isinstance(s["real_time"]["overruns"], int)
    assert set(s["fmu_calls"]["mass1"]) == {"doStep", "get", "set", "other"}
    header, rows = read_csv(tmp_path / "results.csv")
    assert header == ["time"] + [f"{c}.{v}" for c, v in
                                 [("mass1", "x"), ("mass1", "v"), ("spring", "F"), ("spring", "x"), ("spring", "v"),
                                  ("ctrl", "F")]]
    assert len(rows) == 21 and all(len(r) == len(header) for r in rows)
    np.testing.assert_array_equal(np.array(rows, dtype=float)[:, 1], res["mass1.x"])  # full precision
    # the caller adds its own keys and rewrites the summary atomically
    res.summary["robot_metric"] = 1.5
    res.write_summary()
    assert json.loads((tmp_path / "summary.json").read_text(encoding="utf-8"))["robot_metric"] == 1.5
    assert res.to_structured()["mass1.x"][-1] == res["mass1.x"][-1]


def test_write_ssp_roundtrip_libcosim_annotations_and_schema(fmus, tmp_path):
    from lxml import etree
    import fmpy

    spec, _ = two_mass(fmus, base=0.001, fast_step=0.001, ctrl_step=0.009)
    spec.components[1].use_start_values = {"v_in"}
    spec.algorithm = "jacobi"
    path = write_ssp(tmp_path / "twomass.ssp", spec)
    with zipfile.ZipFile(path) as zf:
        names = zf.namelist()
        ssd = zf.read("SystemStructure.ssd")
    assert {"SystemStructure.ssd", "resources/CoopfmuTestMass.fmu", "resources/CoopfmuTestPd.fmu"} <= set(names)
    # libcosim matches literal prefixes: check the text, not only the XML tree
    assert b'<osp:FixedStepAlgorithm baseStepSize="0.001"/>' in ssd
    assert b'<osp:StepSizeHint value="0.009"/>' in ssd
    assert f'xmlns:osp="{NS["osp"]}"'.encode() in ssd
    schema_dir = Path(fmpy.__file__).parent / "ssp" / "schema"
    schema = etree.XMLSchema(etree.parse(str(schema_dir / "SystemStructureDescription.xsd")))
    assert schema.validate(etree.fromstring(ssd)), schema.error_log
    assert run_system(path, None, stop_time=0.018, progress=False).summary["algorithm"] == "jacobi"

    back = read_ssp(path)
    try:
        assert back.step_size == 0.001 and back.stop_time == 1.998
        assert back.algorithm == "jacobi"  # the system's own algorithm, used when the caller names none
        assert [c.name for c in back.components] == ["mass1", "spring", "ctrl"]
        assert back.component("ctrl").step_size == 0.009
        assert back.component("spring").use_start_values == {"v_in"}
        assert {p.name: p.value for p in back.component("spring").parameters}["n_sub"] == 10
        kinds = {c.name: (c.kind, c.type, c.unit) for c in back.component("mass1").connectors}
        assert kinds["x"] == ("output", "Real", "m") and kinds["F1"] == ("input", "Real", "N")
        assert [c.label for c in back.connections] == [c.label for c in spec.connections]
    finally:
        back.cleanup()
    assert back.extracted_dir is None


def test_inspect(fmus, tmp_path, capsys):
    info = inspect(fmus["springmass"], show=True)
    v = {x["name"]: x for x in info["variables"]}
    assert v["F"]["causality"] == "output" and v["F"]["unit"] == "N"
    assert v["F"]["depends_on"] == ["x_in", "v_in"] and v["x"]["depends_on"] == []
    assert "x_in" in capsys.readouterr().out
    spec, _ = two_mass(fmus, base=0.009)
    sysinfo = inspect(write_ssp(tmp_path / "s.ssp", spec))
    assert set(sysinfo["components"]) == {"mass1", "spring", "ctrl"}
    assert "ctrl.F -> mass1.F1" in sysinfo["connections"]


def test_patch_model_description(fmus, tmp_path):
    import fmpy
    from fmpy.validation import validate_fmu

    target = patch_model_description(fmus["sum"], dependencies={"y": ["u1"]}, units={"u1": "rad"},
                                     descriptions={"y": "sum"}, output_path=tmp_path / "sum2.fmu")
    md = fmpy.read_model_description(str(target))
    (out,) = md.outputs
    assert [d.name for d in out.dependencies] == ["u1"]
    assert {u.name for u in md.unitDefinitions} == {"rad"}
    assert validate_fmu(str(target)) == []
    with pytest.raises(KeyError, match="u3"):
        patch_model_description(fmus["sum"], dependencies={"y": ["u3"]}, output_path=tmp_path / "x.fmu")
    with pytest.raises(ValueError, match="Real variables only"):
        patch_model_description(fmus["counter"], units={"n": "1"}, output_path=tmp_path / "y.fmu")
