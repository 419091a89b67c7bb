"""Every scenario's summary figures, recomputed here from the recorded columns of results.csv.

Each run goes through the command line (``python -m coopfmu``) into a temporary folder; the test reads
only ``results.csv`` and ``summary.json`` and computes each figure again from its definition in the spec,
in plain Python (``math.fsum``), without the code that wrote the summary:

* circle (spec §6): per robot the L2 index sqrt(1/N sum_k ||e(t_k)||^2) over all samples of the position
  error e = x_i - x_di (world frame, all three axes) and of the force error lambda_i - lambda_di, the same
  over the motion window [t_i, t_f] = [1, 11] s (§4), the largest ||x_i - x_di|| and |lambda_i - lambda_di|,
  the smallest normal force, the samples with a slip flag (§3.4) and those with a saturated command (§5.8);
* uncertain length (spec §7): d_hat = 1/delta_hat (§7.1) at the samples nearest the summary times and at
  the end, the largest |eps_i| = |wrap(phi_hat_i - phi_o)| (§7.3) with phi_o as the controller senses it
  (§7.5: the simulator's in oracle mode, the force directions in force mode) and the largest internal force
  |c_o^T (f_2 - f_1)| / 2 with c_o = (cos phi_o, sin phi_o) (§7.2: f_1 = -f_2 = -f c_o).

results.csv holds every value as Python's repr of a float64 (exact), so a recomputed figure differs from
the summary's only by the order of a float64 sum: FIGURE_RTOL bounds that (N < 10^4 terms of one sign).
"""
from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FIGURE_RTOL = 1e-12
SAMPLE_TIME_S = 0.009                    # the communication grid of both scenarios (spec §5.8, §7.6)
ROBOT_CONTACT = {"A465": "r1", "A255": "r2"}   # spec §3.2: contact 1 is the A465 side
MOTION_WINDOW_S = (1.0, 11.0)            # [t_i, t_f] of spec §4
CIRCLE_STOP_S = 3.006                    # rest, grasp settling and two seconds of the circle
SLIP_FRICTION = 0.25                     # mu: 0.95 mu lambda_d = 2.4 N, near the 1.96 N the weight needs
COMMAND_LIMIT_V = {"A465": 1.8, "A255": 2.6}   # below each robot's peak command on the circle (2.1 V, 2.8 V)
UL_STOP_S = 21.006                       # covers the 10 s and 20 s summary times of spec §7.6
UL_FORCE_STOP_S = 3.006


def run_cli(out: Path, *args: str) -> tuple[dict[str, list[float]], dict]:
    """Run ``python -m coopfmu <args> --out <out>`` from the project root; (columns, summary)."""
    proc = subprocess.run([sys.executable, "-m", "coopfmu", *args, "--out", str(out)], cwd=ROOT,
                          capture_output=True, text=True, encoding="utf-8", timeout=600)
    assert proc.returncode == 0, f"coopfmu {' '.join(args)} failed:\n{proc.stdout}\n{proc.stderr}"
    with open(out / "results.csv", encoding="utf-8", newline="") as f:
        rows = list(csv.reader(f))
    columns = {name: [float(row[k]) for row in rows[1:]] for k, name in enumerate(rows[0])}
    with open(out / "summary.json", encoding="utf-8") as f:
        return columns, json.load(f)


def rms_norm(vectors: list[tuple[float, ...]]) -> float:
    """sqrt(1/N sum_k ||e_k||^2): the L2 index of spec §6 on samples."""
    return math.sqrt(math.fsum(math.fsum(c * c for c in e) for e in vectors) / len(vectors))


def wrap_rad(angle: float) -> float:
    """The angle in [-pi, pi)."""
    return angle - 2.0 * math.pi * math.floor((angle + math.pi) / (2.0 * math.pi))


def approx(value: float):
    return pytest.approx(value, rel=FIGURE_RTOL, abs=0.0)


# --- circle -----------------------------------------------------------------------------------------
def circle_figures(columns: dict[str, list[float]], robot: str) -> dict[str, float]:
    """The figures of one robot from its recorded columns (spec §6)."""
    plant, ctrl, contact = f"plant_{robot}", f"controller_{robot}", f"contact.{ROBOT_CONTACT[robot]}"
    t = columns["time"]
    position_error = [tuple(columns[f"{plant}.ee_{a}"][k] - columns[f"{ctrl}.xd_{a}"][k] for a in "xyz")
                      for k in range(len(t))]
    lam = columns[f"{contact}_lambda"]
    force_error = [(lam[k] - columns[f"{ctrl}.lambda_d"][k],) for k in range(len(t))]
    window = [k for k, tk in enumerate(t) if MOTION_WINDOW_S[0] <= tk <= MOTION_WINDOW_S[1]]
    commands = [[columns[f"{ctrl}.u[{j}]"][k] for j in (1, 2, 3)] for k in range(len(t))]
    flags = [[columns[f"{ctrl}.usat[{j}]"][k] for j in (1, 2, 3)] for k in range(len(t))]
    return {
        "position_index_m": rms_norm(position_error),
        "force_index_n": rms_norm(force_error),
        "position_index_motion_m": rms_norm([position_error[k] for k in window]),
        "force_index_motion_n": rms_norm([force_error[k] for k in window]),
        "max_position_error_m": max(math.sqrt(math.fsum(c * c for c in e)) for e in position_error),
        "max_force_error_n": max(abs(e[0]) for e in force_error),
        "min_normal_force_n": min(lam),
        "slip_samples": sum(1 for s in columns[f"{contact}_slip"] if s == 1.0),
        "saturated_samples": sum(1 for f in flags if any(v == 1.0 for v in f)),
        "commands": commands,
        "flags": flags,
    }


CIRCLE_RUNS = {
    "proposed": ("--controller", "proposed"),
    "baseline-slipping": ("--controller", "baseline", "--set", f"object.friction_coefficient={SLIP_FRICTION}"),
    "proposed-saturating": ("--controller", "proposed",
                            "--set", f"robots.A465.motor.command_max_V={COMMAND_LIMIT_V['A465']}",
                            "--set", f"robots.A255.motor.command_max_V={COMMAND_LIMIT_V['A255']}"),
}


@pytest.fixture(scope="module")
def circle_runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("circle_figures")
    return {name: run_cli(out / name, "reference", "circle", "--stop-time", str(CIRCLE_STOP_S), *args)
            for name, args in CIRCLE_RUNS.items()}


@pytest.mark.parametrize("run", list(CIRCLE_RUNS))
def test_circle_summary_figures_are_the_spec_figures_of_the_recorded_columns(circle_runs, run):
    columns, summary = circle_runs[run]
    assert len(columns["time"]) == round(CIRCLE_STOP_S / SAMPLE_TIME_S) + 1    # t = 0 .. T_end, all recorded
    assert set(summary["robots"]) == set(ROBOT_CONTACT)
    for robot, reported in summary["robots"].items():
        figures = circle_figures(columns, robot)
        for key in ("position_index_m", "force_index_n", "position_index_motion_m", "force_index_motion_n",
                    "max_position_error_m", "max_force_error_n", "min_normal_force_n"):
            assert reported[key] == approx(figures[key]), (run, robot, key)
        for key in ("slip_samples", "saturated_samples"):
            assert reported[key] == figures[key], (run, robot, key)


def test_the_position_index_is_sensitive_to_every_axis(circle_runs):
    """The x error (the normal direction, where the contact compliance sits) is small next to the y-z error,
    but it moves the 3-D index by far more than FIGURE_RTOL, so an index over fewer axes cannot pass."""
    columns, _ = circle_runs["proposed"]
    for robot in ROBOT_CONTACT:
        plant, ctrl = f"plant_{robot}", f"controller_{robot}"
        for axis in "xyz":
            others = [a for a in "xyz" if a != axis]
            partial = rms_norm([tuple(columns[f"{plant}.ee_{a}"][k] - columns[f"{ctrl}.xd_{a}"][k] for a in others)
                                for k in range(len(columns["time"]))])
            full = circle_figures(columns, robot)["position_index_m"]
            assert abs(full - partial) > 1e3 * FIGURE_RTOL * full, (robot, axis)


def test_the_slipping_run_counts_some_but_not_all_samples_as_slipping(circle_runs):
    """With mu = 0.25 the grip carries the weight (0.95 mu lambda_d = 2.4 N > m_o g0 / 2 = 1.96 N) only
    while lambda stays near lambda_d: slip occurs in part of the run, so a count of none or of all is wrong."""
    columns, summary = circle_runs["baseline-slipping"]
    n = len(columns["time"])
    counts = {r: circle_figures(columns, r)["slip_samples"] for r in ROBOT_CONTACT}
    assert any(0 < c < n for c in counts.values()), counts
    assert {r: summary["robots"][r]["slip_samples"] for r in ROBOT_CONTACT} == counts
    nominal, _ = circle_runs["proposed"]                      # mu = 0.5: the nominal grip never slips
    assert all(circle_figures(nominal, r)["slip_samples"] == 0 for r in ROBOT_CONTACT)


def test_saturated_samples_are_the_samples_with_a_command_at_its_limit(circle_runs):
    """A sample is saturated when some |u_j| reached the command limit (spec §5.8 step 6): counted from the
    commands and the limits the run was given, independently of the recorded saturation flags."""
    columns, summary = circle_runs["proposed-saturating"]
    n = len(columns["time"])
    for robot, limit in COMMAND_LIMIT_V.items():
        figures = circle_figures(columns, robot)
        at_limit = [[abs(u) >= limit for u in row] for row in figures["commands"]]
        assert all(abs(u) <= limit for row in figures["commands"] for u in row), robot
        assert [[v == 1.0 for v in row] for row in figures["flags"]] == at_limit, robot
        count = sum(1 for row in at_limit if any(row))
        assert 0 < count < n, (robot, count)
        assert summary["robots"][robot]["saturated_samples"] == count


# --- uncertain length ------------------------------------------------------------------------------
def nearest_sample(t: list[float], t_s: float) -> int:
    return min(range(len(t)), key=lambda k: abs(t[k] - t_s))


def sensed_object_angle_rad(columns: dict[str, list[float]], sensing: str, robot: int, k: int) -> float:
    """Robot ``robot``'s measurement of phi_o at sample k (spec §7.5): the simulator's phi_o (``oracle``) or the
    direction of -f_1 / |f_1| and f_2 / |f_2|, the forces on the end effectors (``force``)."""
    if sensing == "oracle":
        return columns["eh_object.eh_phio"][k]
    sign = -1.0 if robot == 1 else 1.0
    return math.atan2(sign * columns[f"eh_object.eh_f{robot}_y"][k], sign * columns[f"eh_object.eh_f{robot}_x"][k])


@pytest.fixture(scope="module")
def uncertain_length_runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("uncertain_length_figures")
    fmus = ["--fmu-dir", str(out / "fmus")]
    return {"oracle": run_cli(out / "oracle", "run", "uncertain-length", "--stop-time", str(UL_STOP_S), *fmus),
            "force": run_cli(out / "force", "run", "uncertain-length", "--sensing", "force", "--initial-length",
                             "0.2", "--stop-time", str(UL_FORCE_STOP_S), *fmus)}


@pytest.mark.parametrize("run", ["oracle", "force"])
def test_uncertain_length_summary_figures_are_the_spec_figures_of_the_recorded_columns(uncertain_length_runs, run):
    columns, summary = uncertain_length_runs[run]
    t = columns["time"]
    d_hat = [1.0 / v for v in columns["eh_ctrl.eh_delta_hat"]]          # d_hat = 1 / delta_hat (§7.1)
    assert summary["length_estimate_final_m"] == approx(d_hat[-1])
    reported_at = summary["length_estimate_at_s"]
    covered = [ts for ts in (10.0, 20.0) if ts <= t[-1]]                 # §7.6 times inside this run
    assert all(f"{ts:g}" in reported_at for ts in covered), reported_at
    for key, value in reported_at.items():
        if float(key) > t[-1] + 0.5 * SAMPLE_TIME_S:
            assert value is None, key
        else:
            assert value == approx(d_hat[nearest_sample(t, float(key))]), key
    assert summary["sensing"] == run
    eps = [wrap_rad(columns[f"eh_ctrl.eh_phihat{i}"][k] - sensed_object_angle_rad(columns, run, i, k))
           for i in (1, 2) for k in range(len(t))]
    assert summary["max_angle_error_deg"] == pytest.approx(math.degrees(max(abs(e) for e in eps)),
                                                           rel=FIGURE_RTOL, abs=math.degrees(1e-15))
    phi_o = columns["eh_object.eh_phio"]
    f = [0.5 * (math.cos(phi_o[k]) * (columns["eh_object.eh_f2_x"][k] - columns["eh_object.eh_f1_x"][k])
                + math.sin(phi_o[k]) * (columns["eh_object.eh_f2_y"][k] - columns["eh_object.eh_f1_y"][k]))
         for k in range(len(t))]
    assert summary["max_internal_force_n"] == approx(max(abs(v) for v in f))


def test_force_sensing_squeezes_and_the_oracle_run_does_not(uncertain_length_runs):
    """The internal-force figure is meaningful in both runs: with force sensing the object is squeezed with
    F_sq = 5 N (f^d = -F_sq, §7.2), with oracle sensing and f^d = 0 the internal force stays small."""
    _, oracle = uncertain_length_runs["oracle"]
    _, force = uncertain_length_runs["force"]
    assert oracle["max_internal_force_n"] < 0.5
    assert force["max_internal_force_n"] > 4.0
