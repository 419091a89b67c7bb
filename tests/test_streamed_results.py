"""Issue 17, memory bounded for scenario runs: the summaries are accumulated over chunks of ``results.csv``
(their numbers checked here against the whole file computed independently with numpy), the plots read a
bounded, evenly spaced part of it, the reachability check visits only the samples where the path moves, and
the references refuse more steps than the master takes before time zero. (Peak RSS is measured by
benchmarks/bench_memory.py, never here.)"""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from controller.trajectory import InverseKinematicsError
from coopfmu.results import CsvRecorder, column_chunks, read_csv, read_csv_chunks, read_csv_decimated
from coopfmu.scenarios import get_scenario
from foundation.signals import circle as sig
from foundation.signals import column
from foundation.signals.uncertain_length import CTRL, OBJECT, ROBOTS


def _whole_file(path) -> dict[str, np.ndarray]:
    """Every column of a results CSV in one numpy read, independent of the chunked reader."""
    with open(path, encoding="utf-8") as f:
        header = f.readline().rstrip("\n").split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {name: data[:, k] for k, name in enumerate(header)}


def _stack(c, component, variables):
    return np.column_stack([c[sig.column(component, v)] for v in variables])


def _circle_figures_numpy(params, c) -> dict[str, dict[str, float]]:
    """The §6 figures of every robot over all rows of ``c`` (a multi-rate run: every row is a sample)."""
    t = c["time"]
    window = (t >= params.task.start_time_s) & (t <= params.task.end_time_s)
    out = {}
    for r in params.robot_names:
        i = params.robot(r).index
        p, o, k = sig.plant_component(r), sig.observer_component(r), sig.controller_component(r)
        e = _stack(c, p, sig.axes("ee")) - _stack(c, k, sig.axes("xd"))
        lam = c[sig.column(sig.CONTACT_COMPONENT, sig.contact_port(i, "lambda"))]
        f = lam - c[sig.column(k, "lambda_d")]
        u = _stack(c, k, sig.joints("u"))
        v = _stack(c, p, sig.joints("qdot_true")) - _stack(c, o, sig.joints("qhatdot"))
        out[r] = {"position_index_m": np.sqrt(np.mean(np.sum(e ** 2, axis=1))),
                  "force_index_n": np.sqrt(np.mean(f ** 2)),
                  "position_index_motion_m": np.sqrt(np.mean(np.sum(e[window] ** 2, axis=1))),
                  "force_index_motion_n": np.sqrt(np.mean(f[window] ** 2)),
                  "max_position_error_m": np.max(np.sqrt(np.sum(e ** 2, axis=1))),
                  "max_force_error_n": np.max(np.abs(f)), "min_normal_force_n": np.min(lam),
                  "slip_samples": int(np.sum(c[sig.column(sig.CONTACT_COMPONENT, sig.contact_port(i, "slip"))] > 0.5)),
                  "saturated_samples": int(np.sum(np.any(_stack(c, k, sig.joints("usat")) > 0.5, axis=1))),
                  "rms_command_v": np.max(np.sqrt(np.mean(u ** 2, axis=0))), "max_command_v": np.max(np.abs(u)),
                  "observer_rms_velocity_error_rad_s": np.sqrt(np.mean(np.sum(v ** 2, axis=1))),
                  "observer_max_velocity_error_rad_s": np.max(np.abs(v))}
    return out


@pytest.fixture(scope="module")
def circle_reference_run(tmp_path_factory):
    """A 2.007 s circle reference (the motion starts at 1 s) written to results.csv and not kept in memory."""
    sc = get_scenario("circle")
    params = sc.load_params()
    out = tmp_path_factory.mktemp("circle_ref")
    result = sc.run_reference(params, out, 2.007, keep_series=False)
    return sc, params, out, result


def test_circle_figures_streamed_from_the_file_equal_numpy_over_the_whole_file(circle_reference_run):
    sc, params, out, result = circle_reference_run
    assert result.series == {}, "keep_series=False keeps no columns"
    expected = _circle_figures_numpy(params, _whole_file(out / "results.csv"))
    for chunk_rows in (1, 37, 4096):  # one row, uneven chunks, one chunk
        streamed = sc.summarize_chunks(params, read_csv_chunks(out / "results.csv", chunk_rows))
        for r, figures in expected.items():
            for name, value in figures.items():
                assert streamed["robots"][r][name] == pytest.approx(value, rel=1e-12, abs=0.0), (chunk_rows, r, name)
    assert result.summary["robots"] == sc.summarize_file(params, out / "results.csv")["robots"]
    assert result.summary["robots"]["A465"]["force_index_motion_n"] > 0.0  # the window holds samples


def test_uncertain_length_figures_streamed_equal_numpy_over_the_whole_file(tmp_path):
    sc = get_scenario("uncertain-length")
    params = sc.load_params()
    sc.run_reference(params, tmp_path, 20.007, keep_series=False)
    c = _whole_file(tmp_path / "results.csv")
    d_hat = c[column(CTRL, "eh_dhat")]
    eps = np.concatenate([c[column(CTRL, f"eh_eps{i}")] for i in ROBOTS])
    h = params.run.sample_time_s
    for chunk_rows in (1, 500, 4096):
        s = sc.summarize_chunks(params, read_csv_chunks(tmp_path / "results.csv", chunk_rows))
        assert s["length_estimate_final_m"] == d_hat[-1]
        assert s["length_estimate_at_s"]["10"] == d_hat[int(round(10.0 / h))]
        assert s["length_estimate_at_s"]["20"] == d_hat[int(round(20.0 / h))]
        assert s["length_estimate_at_s"]["40"] is None  # past the end
        assert s["max_angle_error_deg"] == pytest.approx(np.degrees(np.max(np.abs(eps))), rel=1e-15)
        assert s["max_internal_force_n"] == np.max(np.abs(c[column(OBJECT, "eh_fint")]))
        assert s["final_grasp_distance_m"] == c[column(OBJECT, "eh_dist")][-1]


def test_chunked_and_decimated_reads_give_the_file_s_values(tmp_path):
    path = tmp_path / "results.csv"
    rng = np.random.default_rng(17)
    values = rng.normal(size=(1001, 3)) * 10.0 ** rng.integers(-200, 200, size=(1001, 3))
    recorder = CsvRecorder(path, ["a", "b,c", "d"])  # a quoted header name
    for k, row in enumerate(values):
        recorder.write(k * 0.1, row)
    recorder.close()
    whole = read_csv(path)
    assert list(whole) == ["time", "a", "b,c", "d"]
    np.testing.assert_array_equal(np.column_stack([whole[n] for n in ("a", "b,c", "d")]), values)  # exact
    joined = {n: np.concatenate([c[n] for c in read_csv_chunks(path, 64)]) for n in whole}
    for n in whole:
        np.testing.assert_array_equal(joined[n], whole[n])
    for max_rows, stride in ((5000, 1), (100, 11), (1001, 1), (1000, 2)):
        kept = read_csv_decimated(path, max_rows, keep=lambda name: name != "d")
        assert list(kept) == ["time", "a", "b,c"]
        rows = sorted(set(range(0, 1001, stride)) | {1000})  # every stride-th row and the last one
        assert len(kept["time"]) <= max_rows + 1
        np.testing.assert_array_equal(kept["a"], whole["a"][rows])
        np.testing.assert_array_equal(kept["time"], whole["time"][rows])
    in_memory = list(column_chunks(whole, 300))
    assert [len(c["time"]) for c in in_memory] == [300, 300, 300, 101]


def test_reachability_visits_a_bounded_number_of_samples_as_strictly_as_every_sample():
    sc = get_scenario("circle")
    params = sc.load_params()
    task = params.circle_task()
    h = params.run.sample_time_s
    window_samples = (task.end_time_s - task.start_time_s) / h
    for n in (1445, 10 ** 6, 10 ** 9):
        times = list(task.sample_times(h, n))
        assert times[0] == 0.0 and times[-1] == n * h
        assert len(times) <= window_samples + 6
        # every sample left out lies where the path stands still (before t_i or after t_f)
        gaps = [(a, b) for a, b in zip(times, times[1:]) if b - a > 1.5 * h]
        assert all(b <= task.start_time_s or a >= task.end_time_s for a, b in gaps)
    big = sc.load_params(["task.circle_radius_m=1.0"]).circle_task()
    every = [k * h for k in range(1446)]
    with pytest.raises(InverseKinematicsError) as all_samples:
        big.check_reachable(every)
    with pytest.raises(InverseKinematicsError) as bounded:
        big.check_reachable(big.sample_times(h, 1445))
    assert str(bounded.value) == str(all_samples.value)


def test_reference_after_the_motion_uses_the_path_it_checked():
    """The memo of the check serves every time after t_f (the path stands still there, bit for bit)."""
    params = get_scenario("circle").load_params()
    task = params.circle_task()
    h = params.run.sample_time_s
    fresh = params.circle_task()
    task.check_reachable(task.sample_times(h, 10 ** 6))
    for t in (0.0, 0.5, 5.0, task.end_time_s + 100 * h, 9000.0):
        a, b = task.robot_reference_floats("A465", t), fresh.robot_reference_floats("A465", t)
        for x, y in zip(a, b):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


@pytest.mark.parametrize("scenario, step", [("circle", "cell.sample_time_s"),
                                            ("uncertain-length", "simulation.sample_time_s")])
def test_reference_refuses_more_steps_than_the_master_before_time_zero(tmp_path, scenario, step):
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "coopfmu", "reference", scenario, "--stop-time", "1e300",
                           "--out", str(out)], capture_output=True, text=True, encoding="utf-8", timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert "more than the 1e+10 steps a run may take" in proc.stderr
    assert f"give a shorter --stop-time or a longer {step} (--set)" in proc.stderr, proc.stderr
    assert not out.exists() or not any(out.iterdir())


def test_a_scenario_with_only_summarize_is_summarized_from_the_file(tmp_path):
    """The protocol before summarize_chunks: a registered scenario that implements summarize still works."""
    from coopfmu.scenarios import Scenario

    class Whole(Scenario):
        name = "whole"

        def summarize(self, params, columns):
            return {"rows": len(columns["time"]), "last_a": float(columns["a"][-1])}

    recorder = CsvRecorder(tmp_path / "results.csv", ["a"])
    for k in range(5000):
        recorder.write(k * 0.5, [float(k) ** 2])
    recorder.close()
    assert Whole().summarize_file({}, tmp_path / "results.csv") == {"rows": 5000, "last_a": 4999.0 ** 2}
    with pytest.raises(NotImplementedError, match="neither summarize_chunks nor summarize"):
        Scenario().summarize_file({}, tmp_path / "results.csv")
