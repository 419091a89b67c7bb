"""Figures of a circle run and the comparison of runs, on small synthetic runs (no simulation)."""
from __future__ import annotations

import json
import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.image as mpimg  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from foundation.signals import circle as sig  # noqa: E402
from coopfmu.scenarios.circle import plots  # noqa: E402
from coopfmu.compare import ComparisonError, compare_runs, relative_change_pct  # noqa: E402
from coopfmu.results import CsvRecorder, read_csv  # noqa: E402
from figure_layout import assert_laid_out  # noqa: E402

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
# (width, height) in pixels of each figure: figure size [in] x DPI
EXPECTED_SIZE = {
    "paths_yz.png": (12.5, 6.0),
    "normal_force.png": (12.4, 6.5),
    "position_error.png": (12.4, 4.6),
    "joint_velocity.png": (12.4, 9.0),
}


def synthetic_series(params, offset_m=(0.0, 0.0, 0.0), force_offset_n=0.0, step_s=0.09):
    """Columns of a circle run that tracks its references exactly, plus a constant position and force
    offset on every robot (tool tip and object centre)."""
    task = params.circle_task()
    t = np.arange(0.0, params.run.stop_time_s + 1e-9, step_s)
    obj = np.array([task.object_reference(tk).x_o for tk in t]) + np.asarray(offset_m)
    cols: dict[str, np.ndarray] = {"time": t}
    for a, k in zip(sig.AXES, range(3)):
        cols[sig.column(sig.CONTACT_COMPONENT, f"obj_{a}")] = obj[:, k]
    for r in params.robot_names:
        index = params["robots"][r]["index"]
        p, o, c = sig.plant_component(r), sig.observer_component(r), sig.controller_component(r)
        xd = np.array([task.tool_tip_path(r, tk)[0] for tk in t])
        for k, a in enumerate(sig.AXES):
            cols[sig.column(c, f"xd_{a}")] = xd[:, k]
            cols[sig.column(p, f"ee_{a}")] = xd[:, k] + offset_m[k]
        for j in range(3):
            qdot = 0.1 * np.sin(2 * np.pi * t / 10.0 + j)
            cols[sig.column(p, sig.joint("qdot_true", j))] = qdot
            cols[sig.column(o, sig.joint("qhatdot", j))] = qdot
        lam_d = np.full_like(t, task.squeeze_force_N)
        cols[sig.column(c, "lambda_d")] = lam_d
        cols[sig.column(sig.CONTACT_COMPONENT, sig.contact_port(index, "lambda"))] = lam_d + force_offset_n
    return cols


def write_run(folder, series, summary=None):
    folder.mkdir(parents=True, exist_ok=True)
    names = [n for n in series if n != "time"]
    with CsvRecorder(folder / "results.csv", names) as rec:
        for k, tk in enumerate(series["time"]):
            rec.write(tk, [series[n][k] for n in names])
    if summary is not None:
        (folder / "summary.json").write_text(json.dumps(summary), encoding="utf-8")
    return folder


def circle_summary(controller, position_m, force_n, scenario="circle"):
    robot = {"position_index_m": position_m, "force_index_n": force_n, "position_index_motion_m": position_m,
             "force_index_motion_n": force_n, "max_position_error_m": 2 * position_m,
             "max_force_error_n": 2 * force_n, "slip_samples": 0}
    return {"scenario": scenario, "controller": controller, "status": "completed", "simulated_time_s": 13.005,
            "robots": {"A465": dict(robot), "A255": dict(robot)}}


def assert_png(path, size_in=None):
    assert path.is_file() and path.stat().st_size > 1000
    assert path.read_bytes()[:8] == PNG_SIGNATURE
    image = mpimg.imread(path)
    if size_in is not None:
        w, h = (round(v * plots.DPI) for v in size_in)
        assert image.shape[:2] == (h, w)
    assert image.std() > 0.01  # not a blank canvas


# --- figures ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("offset_m, force_offset_n", [((0.0, 0.0, 0.0), 0.0), ((0.0, 0.002, -0.001), 0.5)],
                         ids=["perfect", "constant-offset"])
def test_plot_circle_run_writes_valid_pngs(tmp_path, params, offset_m, force_offset_n):
    run = write_run(tmp_path / "run", synthetic_series(params, offset_m, force_offset_n),
                    circle_summary("proposed", 0.002, 0.2))
    paths = plots.plot_circle_run(run, params)
    assert [p.name for p in paths] == list(plots.CIRCLE_FIGURES)
    for p in paths:
        assert p.parent == run
        assert_png(p, EXPECTED_SIZE[p.name])


def test_synthetic_errors_are_the_known_offsets(tmp_path, params):
    """The quantities the figures draw: zero for exact tracking, the offset for a constant offset."""
    task = params.circle_task()
    offset = np.array([0.0, 0.002, -0.001])
    for off, df in ((np.zeros(3), 0.0), (offset, 0.5)):
        series = read_csv(write_run(tmp_path / f"run{df}", synthetic_series(params, off, df)) / "results.csv")
        for r in params.robot_names:
            ee = plots._vec(series, sig.plant_component(r), sig.axes("ee"))
            xd = plots._vec(series, sig.controller_component(r), sig.axes("xd"))
            np.testing.assert_allclose(ee - xd, np.broadcast_to(off, ee.shape), atol=1e-12)
            lam = series[sig.column(sig.CONTACT_COMPONENT, sig.contact_port(params["robots"][r]["index"], "lambda"))]
            np.testing.assert_allclose(lam - series[sig.column(sig.controller_component(r), "lambda_d")], df)
        obj = plots._vec(series, sig.CONTACT_COMPONENT, sig.axes("obj"))
        radial = plots._radial_deviation(obj - off, task)
        np.testing.assert_allclose(radial, 0.0, atol=1e-12)


def test_plot_circle_run_errors_name_the_file(tmp_path, params):
    with pytest.raises(plots.PlotError, match="results.csv"):
        plots.plot_circle_run(tmp_path / "empty", params)
    series = synthetic_series(params)
    missing = sig.column(sig.CONTACT_COMPONENT, "r2_lambda")
    del series[missing]
    run = write_run(tmp_path / "run", series)
    with pytest.raises(plots.PlotError, match=r"results\.csv.*r2_lambda"):
        plots.plot_circle_run(run, params)


#: what one unit of each axis label's unit is in SI (the series are in m, N, rad/s)
UNIT_SCALE = {"mm": 1e3, "N": 1.0, "rad/s": 1.0, "mrad/s": 1e3, "s": 1.0}


def _unit(label: str) -> str:
    import re
    (unit,) = re.findall(r"\[([^\]]+)\]\s*$", label)
    return unit


def _drawn_figures(monkeypatch, params, series, tmp_path) -> dict:
    """The figures of a circle run as drawn, before they are saved: {file name: figure}."""
    drawn = {}
    save = plots._save
    monkeypatch.setattr(plots, "_save", lambda fig, path: (drawn.setdefault(path.name, fig), save(fig, path))[1])
    plots.plot_circle_series(series, params, tmp_path)
    return drawn


def test_the_plotted_data_read_back_are_the_series_in_their_labels_units(tmp_path, params, monkeypatch):
    """A plot drawing the position error in cm under an mm label passed every test. Known offsets -- the tool
    tips off by (0, 2, -1) mm, the force by 0.5 N, the observer by 1 mrad/s on joint 2 -- are read back from
    the drawn lines, scaled by the unit each axis label names."""
    offset_m = np.array([0.0, 0.002, -0.001])
    series = synthetic_series(params, tuple(offset_m), 0.5)
    for r in params.robot_names:  # a new array: the synthetic observer shares the true velocity's
        key = sig.column(sig.observer_component(r), sig.joint("qhatdot", 1))
        series[key] = series[key] + 1e-3
    drawn = _drawn_figures(monkeypatch, params, series, tmp_path)
    t = series["time"]
    for ax in drawn["position_error.png"].axes:
        scale = UNIT_SCALE[_unit(drawn["position_error.png"].axes[0].get_ylabel())]
        errors = [line for line in ax.get_lines() if line.get_label().startswith("$")]
        assert len(errors) == 3
        for line, off in zip(errors, offset_m):
            np.testing.assert_allclose(line.get_xdata(), t)
            np.testing.assert_allclose(line.get_ydata(), off * scale, atol=1e-9)
    force_axes = drawn["normal_force.png"].axes
    for ax in force_axes[len(force_axes) // 2:]:  # the bottom row: the force errors
        (line,) = [ln for ln in ax.get_lines() if np.asarray(ln.get_xdata()).size == t.size]
        np.testing.assert_allclose(line.get_ydata(), 0.5 * UNIT_SCALE[_unit(ax.get_ylabel())], atol=1e-12)
    velocity_axes = drawn["joint_velocity.png"].axes
    for ax in velocity_axes[-len(params.robot_names):]:  # the bottom row: observer errors
        lines = [ln for ln in ax.get_lines() if ln.get_label().startswith("joint")]
        scale = UNIT_SCALE[_unit(ax.get_ylabel())]
        for j, line in enumerate(lines):
            np.testing.assert_allclose(line.get_ydata(), (1e-3 if j == 1 else 0.0) * scale, atol=1e-9)
    path_ax = drawn["paths_yz.png"].axes[0]
    scale = UNIT_SCALE[_unit(path_ax.get_ylabel())]
    assert _unit(path_ax.get_xlabel()) == _unit(path_ax.get_ylabel())
    for k, r in enumerate(params.robot_names):
        (line,) = [ln for ln in path_ax.get_lines() if ln.get_label().startswith(f"{r} tool tip")]
        ee = plots._vec(series, sig.plant_component(r), sig.axes("ee"))
        np.testing.assert_allclose(line.get_xdata(), ee[:, 1] * scale)
        np.testing.assert_allclose(line.get_ydata(), ee[:, 2] * scale)


def test_plot_comparison_draws_the_indices_and_their_changes(tmp_path, monkeypatch):
    """The bars are the summaries' indices (position in mm, force in N), labelled with the change from the
    first run; read back from the figure before it is saved."""
    drawn = {}
    save = plots._save
    monkeypatch.setattr(plots, "_save", lambda fig, path: (drawn.setdefault("fig", fig), save(fig, path))[1])
    out = plots.plot_comparison({"baseline": circle_summary("baseline", 0.003, 0.4),
                                 "proposed": circle_summary("proposed", 0.002, 0.2)}, tmp_path / "c.png")
    assert_png(out)
    position_ax, force_ax = drawn["fig"].axes
    for ax, (base, prop) in ((position_ax, (3.0, 2.0)), (force_ax, (0.4, 0.2))):
        heights = [bar.get_height() for bar in ax.patches]
        assert heights == pytest.approx([base, base, prop, prop], rel=1e-12)   # two robots per run
        labels = [t.get_text() for t in ax.texts]
        change = f"({100.0 * (prop - base) / base:+.0f} %)"
        assert labels.count(f"{prop:.3g}\n{change}") == 2 and labels.count(f"{base:.3g}") == 2, labels


# --- comparison ---------------------------------------------------------------------------------------
def test_compare_runs_relative_changes(tmp_path, capsys):
    a = write_summary(tmp_path / "runs" / "rb", circle_summary("baseline", 0.003, 0.4))
    b = write_summary(tmp_path / "runs" / "rp", circle_summary("proposed", 0.0015, 0.2))
    cmp_ = compare_runs([a, b], None)
    assert cmp_["reference"] == "baseline" and [r["label"] for r in cmp_["runs"]] == ["baseline", "proposed"]
    for robot in ("A465", "A255"):
        change = cmp_["relative_change_pct"][robot]
        assert change["force_index_n"]["proposed"] == pytest.approx(-50.0)
        assert change["position_index_m"]["proposed"] == pytest.approx(-50.0)
        assert cmp_["indices"][robot]["force_index_n"] == {"baseline": 0.4, "proposed": 0.2}
    # default output folder: the parent of the first run
    written = json.loads((tmp_path / "runs" / "comparison.json").read_text(encoding="utf-8"))
    assert written["relative_change_pct"]["A255"]["force_index_n"]["proposed"] == pytest.approx(-50.0)
    assert_png(tmp_path / "runs" / "comparison.png")
    table = capsys.readouterr().out
    assert "proposed vs baseline" in table and "-50.0 %" in table and "3.0000" in table  # position in mm


def test_compare_runs_labels_and_out(tmp_path):
    a = write_summary(tmp_path / "one", circle_summary("proposed", 0.002, 0.2))
    b = write_summary(tmp_path / "two", circle_summary("proposed", 0.002, 0.3))
    cmp_ = compare_runs([a, b], tmp_path / "cmp", print_table=False)
    assert [r["label"] for r in cmp_["runs"]] == ["one", "two"]  # same controller: folder names
    assert cmp_["relative_change_pct"]["A465"]["force_index_n"]["two"] == pytest.approx(50.0)
    assert (tmp_path / "cmp" / "comparison.json").is_file() and (tmp_path / "cmp" / "comparison.png").is_file()


def test_relative_change_undefined():
    assert relative_change_pct(0.2, 0.4) == pytest.approx(-50.0)
    assert relative_change_pct(0.2, 0.0) is None
    assert relative_change_pct(None, 0.4) is None


def write_summary(folder, summary):
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "summary.json").write_text(json.dumps(summary), encoding="utf-8")
    return folder


def test_compare_runs_missing_and_malformed_summary(tmp_path):
    good = write_summary(tmp_path / "good", circle_summary("baseline", 0.002, 0.2))
    with pytest.raises(ComparisonError, match=r"absent[/\\]summary\.json: no such file"):
        compare_runs([good, tmp_path / "absent"], tmp_path, print_table=False)
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "summary.json").write_text("{not json", encoding="utf-8")
    with pytest.raises(ComparisonError, match=r"bad[/\\]summary\.json: malformed"):
        compare_runs([good, bad], tmp_path, print_table=False)
    incomplete = circle_summary("proposed", 0.002, 0.2)
    del incomplete["robots"]["A255"]["force_index_n"]
    inc = write_summary(tmp_path / "inc", incomplete)
    with pytest.raises(ComparisonError, match=r"inc[/\\]summary\.json.*A255\.force_index_n"):
        compare_runs([good, inc], tmp_path, print_table=False)
    with pytest.raises(ComparisonError, match="no run folders"):
        compare_runs([], tmp_path, print_table=False)


def test_compare_runs_mixed_or_unsupported_scenarios(tmp_path):
    circle = write_summary(tmp_path / "c", circle_summary("baseline", 0.002, 0.2))
    other = write_summary(tmp_path / "u", {"scenario": "uncertain-length", "controller": "adaptive",
                                           "length_estimate_final_m": 0.31})
    with pytest.raises(ComparisonError, match="different scenarios"):
        compare_runs([circle, other], tmp_path, print_table=False)
    unknown = write_summary(tmp_path / "x", {"scenario": "juggling", "controller": "none"})
    with pytest.raises(ComparisonError, match="juggling.*not supported yet"):
        compare_runs([unknown], tmp_path, print_table=False)
    # an uncertain-length summary without its required figure is malformed, named by file and key
    with pytest.raises(ComparisonError, match="initial_length_m"):
        compare_runs([other], tmp_path, print_table=False)
    assert not (tmp_path / "comparison.json").exists()


def test_compare_runs_warns_on_partial_run(tmp_path):
    a = write_summary(tmp_path / "a", circle_summary("baseline", 0.002, 0.2))
    partial = circle_summary("proposed", 0.002, 0.1)
    partial.update(status="failed", simulated_time_s=4.5)
    b = write_summary(tmp_path / "b", partial)
    cmp_ = compare_runs([a, b], tmp_path, print_table=False)
    assert any("failed" in w for w in cmp_["warnings"])
    assert any("different simulated times" in w for w in cmp_["warnings"])
    assert math.isclose(cmp_["relative_change_pct"]["A465"]["force_index_n"]["proposed"], -50.0)


@pytest.mark.parametrize("offset_m, force_offset_n", [((0.0, 0.0, 0.0), 0.0), ((0.0, 0.0123, -0.0457), -2.5)],
                         ids=["perfect", "large-offset"])
def test_every_text_of_a_figure_is_inside_it_and_clear_of_the_other_panels(tmp_path, params, monkeypatch,
                                                                           offset_m, force_offset_n):
    """The figures are placed at fixed margins (plotting.place_panels), not measured by tight_layout: no title,
    label, tick label or legend leaves its figure, no panel's labels run into another panel's plotting area and
    none into the figure's title -- also with the six-character tick labels of an error drawn flat at +-0.01
    ("perfect") and the labels of large offsets."""
    drawn = _drawn_figures(monkeypatch, params, synthetic_series(params, offset_m, force_offset_n), tmp_path)
    assert set(drawn) == set(plots.CIRCLE_FIGURES) and all(fig.get_suptitle() for fig in drawn.values())
    for name, fig in drawn.items():
        assert_laid_out(fig, name)
