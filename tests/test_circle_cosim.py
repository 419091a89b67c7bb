"""The circle task co-simulated from our FMUs by the generic master, against the monolithic reference.

The reference couples plant and object exactly at every RK4 stage; the co-simulation exchanges them every
1 ms through FMI with the contact FMU extrapolating the tool tips. Both use the same models and
parameters, so their difference is the coupling error only. Acceptance (issue 4): normal-force RMS
difference <= 0.05 N, tool-tip position RMS difference <= 0.1 mm, for both robots and controllers, and the
§9.2 ordering of the indices holds on the co-simulation.

The master is pinned much closer (issue 17: master errors up to 0.05 N passed the acceptance), near the
agreement measured on the full 13.005 s runs of this module: normal force RMS 0.49-1.0 mN
(tolerance 5 mN), tool-tip position RMS of |x - x_ref| 6-12.6 um (tolerance 20 um: the z component drifts to
18 um at the end of the baseline run, so 10 um would fail on the measured coupling error), and 2.0 um along
the grasp normal x (tolerance 5 um).
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from foundation.signals import circle as sig
from conftest import load_circle
from coopfmu.cosim import run_cosim
from coopfmu.scenarios import get_scenario
from coopfmu.scenarios.circle.reference import run_reference
from coopfmu.results import read_csv

ACCEPTANCE_FORCE_RMS_N = 0.05      # issue 4
ACCEPTANCE_POSITION_RMS_M = 1e-4
FORCE_RMS_TOL_N = 5e-3             # near the measured agreement (module docstring)
POSITION_RMS_TOL_M = 2e-5
NORMAL_POSITION_RMS_TOL_M = 5e-6   # along the grasp normal, world x
ROBOTS = ("A465", "A255")


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory):
    from fmus.build import build_all
    out = tmp_path_factory.mktemp("fmus")
    build_all(out)
    return out


@pytest.fixture(scope="module")
def runs(fmu_dir, tmp_path_factory, circle_reference):
    """Full 13.005 s co-simulation and reference of both controllers, once per module (the references
    once per session: tests/test_libcosim.py compares with them too)."""
    result = {}
    for controller in ("baseline", "proposed"):
        params = load_circle({"controller.variant": controller})
        out = tmp_path_factory.mktemp(f"cosim_{controller}")
        cosim = run_cosim(get_scenario("circle"), params, out, fmu_dir, progress=False, plots=False,
                          keep_columns=True)
        reference = circle_reference([f"controller.variant={controller}"])
        result[controller] = (cosim, reference, out)
    return result


def _rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(a))))


def _differences(runs, controller) -> dict[str, tuple[float, float, float]]:
    """Per robot: (normal-force RMS [N], tool-tip |x - x_ref| RMS [m], RMS along the grasp normal x [m])
    of the co-simulation from the reference, on the same 9 ms samples."""
    cosim, reference, _ = runs[controller]
    assert cosim.summary["status"] == "completed"
    c, r = cosim.columns, reference.series
    # both record every 9 ms sample (the master counts 1 ms ticks, the reference 9 ms samples)
    assert c["time"].shape == r["time"].shape and np.allclose(c["time"], r["time"], rtol=0, atol=1e-12)
    out = {}
    for robot in ROBOTS:
        i = load_circle().robot(robot).index
        lam = sig.column(sig.CONTACT_COMPONENT, sig.contact_port(i, "lambda"))
        tip = [sig.column(sig.plant_component(robot), v) for v in sig.axes("ee")]
        d = np.column_stack([c[n] - r[n] for n in tip])
        out[robot] = (_rms(c[lam] - r[lam]), _rms(np.linalg.norm(d, axis=1)), _rms(d[:, 0]))
    return out


@pytest.mark.parametrize("controller", ["baseline", "proposed"])
def test_cosimulation_matches_reference(runs, controller):
    for robot, (force, position, normal) in _differences(runs, controller).items():
        assert force <= FORCE_RMS_TOL_N, (robot, force)
        assert position <= POSITION_RMS_TOL_M, (robot, position)
        assert normal <= NORMAL_POSITION_RMS_TOL_M, (robot, normal)


@pytest.mark.parametrize("controller", ["baseline", "proposed"])
def test_cosimulation_meets_the_acceptance_of_issue_4(runs, controller):
    for robot, (force, position, _) in _differences(runs, controller).items():
        assert force <= ACCEPTANCE_FORCE_RMS_N and position <= ACCEPTANCE_POSITION_RMS_M, robot


def test_proposed_beats_baseline_on_the_cosimulation(runs):
    """Spec §9.2 on the co-simulated runs: force index >= 30 % lower, position index within ±5 %."""
    base, prop = runs["baseline"][0].summary["robots"], runs["proposed"][0].summary["robots"]
    for robot in ROBOTS:
        assert prop[robot]["force_index_n"] <= 0.7 * base[robot]["force_index_n"]
        ratio = prop[robot]["position_index_m"] / base[robot]["position_index_m"]
        assert 0.95 <= ratio <= 1.05
        assert prop[robot]["slip_samples"] == 0 and base[robot]["slip_samples"] == 0
        assert prop[robot]["min_normal_force_n"] > 0.0


def test_cosimulation_files_describe_the_run(runs):
    """results.csv holds every recorded sample; summary.json has the reference's keys plus the master's."""
    cosim, _, out = runs["proposed"]
    data = read_csv(out / "results.csv")
    n = round(13.005 / 0.009) + 1
    assert data["time"].size == n
    assert np.allclose(data["time"], np.arange(n) * 0.009, rtol=0, atol=1e-12)
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    for key in ("scenario", "controller", "simulated_time_s", "wall_time_s", "robots", "algorithm", "steps",
                "fmu_calls", "real_time_factor"):
        assert key in summary
    for robot in ROBOTS:
        for key in ("position_index_m", "force_index_n", "max_force_error_n", "slip_samples"):
            assert key in summary["robots"][robot]
    # the exported system is a complete SSP: its FMUs and bindings are inside the archive
    assert (out / "circle.ssp").is_file()


def test_stiff_contact_stays_stable_and_accurate(fmu_dir, tmp_path):
    """k_n = k_t = 1e5 N/m: the object mode (707 rad/s) is far above the 9 ms Nyquist frequency; the 1 ms
    multi-rate exchange stays stable and matches the reference."""
    stiff = {"object.normal_stiffness_N_per_m": 1e5, "object.tangential_stiffness_N_per_m": 1e5}
    params = load_circle(stiff)
    stop = 3.006
    cosim = run_cosim(get_scenario("circle"), params, tmp_path, fmu_dir, stop_time_s=stop, progress=False, plots=False,
                      keep_columns=True)
    reference = run_reference(params, stop_time_s=stop)
    for i in (1, 2):
        lam = sig.column(sig.CONTACT_COMPONENT, sig.contact_port(i, "lambda"))
        assert np.all(np.isfinite(cosim.columns[lam]))
        assert _rms(cosim.columns[lam] - reference.series[lam]) <= FORCE_RMS_TOL_N  # measured 4.1-4.4 mN
        assert np.min(cosim.columns[lam]) > 0.0
