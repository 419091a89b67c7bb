"""Figures of a circle run and of a comparison of runs (headless PNGs).

Every figure is drawn from data passed in (the columns of ``results.csv`` as read by
:func:`coopfmu.results.read_csv`, the parameters, the summaries), never from global state, and every
figure is closed after it is saved. Column names are those of :mod:`foundation.signals.circle`.

Example::

    from coopfmu.scenarios.circle.plots import plot_circle_run
    plot_circle_run(Path("runs/proposed"))   # paths_yz.png, normal_force.png, ... in that folder
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Collection, Mapping, Sequence

import numpy as np

from controller import performance as perf
from controller.trajectory import CircleTask
from foundation.signals import circle as sig

from ...plotting import DPI, place_panels, plt, save_figure as _save
from ...results import decimation_stride, read_csv_decimated
from ..base import PlotError
from .metrics import RUN_PLOTS
from .parameters import CircleParameters

ROBOT_COLOURS = {"A465": "tab:blue", "A255": "tab:orange"}
AXIS_COLOURS = {"x": "tab:red", "y": "tab:green", "z": "tab:blue"}
_MOTION_SHADE = dict(color="0.92", zorder=0)

# file names written by plot_circle_run, in order
CIRCLE_FIGURES = RUN_PLOTS
#: the most rows of ``results.csv`` the figures of a run read (every k-th row of a longer run): the four figures
#: draw about 40 lines, whose drawing takes memory in proportion to their points; 2048 holds a 13 s run of
#: 9 ms samples (1446 rows) whole
CIRCLE_PLOT_MAX_ROWS = 2048
#: margins and gaps of each figure [in] (:func:`coopfmu.plotting.place_panels`): the widest tight_layout chose for
#: the runs of both controllers and for synthetic runs with the longest tick labels (an error drawn flat at +-0.01
#: is labelled "-0.010"), plus ~0.05 in
_PATHS_PANELS = dict(left_in=0.78, right_in=0.15, top_in=0.88, bottom_in=0.62, wgap_in=1.12)
_FORCE_PANELS = dict(left_in=0.94, right_in=0.15, top_in=0.90, bottom_in=0.62, wgap_in=0.94, hgap_in=0.42)
_POSITION_PANELS = dict(left_in=0.94, right_in=0.15, top_in=0.90, bottom_in=0.62, wgap_in=0.22)
_VELOCITY_PANELS = dict(left_in=1.00, right_in=0.15, top_in=0.90, bottom_in=0.62, wgap_in=1.00, hgap_in=0.22)


# --- helpers ---------------------------------------------------------------------------------------
def _colour(robot: str, k: int) -> str:
    return ROBOT_COLOURS.get(robot, f"C{k}")


def _col(series: Mapping[str, np.ndarray], component: str, variable: str, source: str = "results") -> np.ndarray:
    name = sig.column(component, variable)
    try:
        return np.asarray(series[name], float)
    except KeyError:
        raise PlotError(f"{source}: no column {name!r}") from None


def _vec(series, component: str, variables: Sequence[str], source: str = "results") -> np.ndarray:
    return np.column_stack([_col(series, component, v, source) for v in variables])


def _time(series: Mapping[str, np.ndarray], source: str = "results") -> np.ndarray:
    if "time" not in series:
        raise PlotError(f"{source}: no column 'time'")
    t = np.asarray(series["time"], float)
    if t.size == 0:
        raise PlotError(f"{source}: no samples (header only)")
    return t


def _shade_motion(ax, params: CircleParameters, t: np.ndarray) -> None:
    t_i, t_f = params.task.start_time_s, params.task.end_time_s
    if t_i < t[-1]:
        ax.axvspan(t_i, min(t_f, t[-1]), **_MOTION_SHADE)


def _motion_note(params: CircleParameters) -> str:
    return f"grey band: circle motion {params.task.start_time_s:g}–{params.task.end_time_s:g} s"


def _min_span(ax, half_span: float, centre: float = 0.0) -> None:
    """Show at least centre +- half_span, so an error of round-off size is drawn flat, not magnified."""
    lo, hi = ax.get_ylim()
    ax.set_ylim(min(lo, centre - half_span), max(hi, centre + half_span))
    ax.ticklabel_format(axis="y", useOffset=False)


def _error_axes(ax, params: CircleParameters, t: np.ndarray, min_half_span: float) -> None:
    """The frame of an error-against-time axes: zero line, at least +- ``min_half_span``, the motion band,
    time label and grid."""
    ax.axhline(0.0, color="k", lw=0.8)
    _min_span(ax, min_half_span)
    _shade_motion(ax, params, t)
    ax.set_xlabel("time [s]")
    ax.grid(True, alpha=0.3)


def _save_time_figure(fig, out_path: Path, run_title: str | None, what: str, params: CircleParameters,
                      panels: Mapping[str, float]) -> Path:
    """Title a figure drawn against time (with the motion band's note), place its panels at the margins and gaps
    ``panels`` [in] and save it."""
    fig.suptitle(_title(run_title, what) + "\n" + _motion_note(params), fontsize=11)
    place_panels(fig, **panels)
    return _save(fig, out_path)


def _title(run_title: str | None, what: str) -> str:
    return f"{what} — {run_title}" if run_title else what


# --- figures of one circle run ----------------------------------------------------------------------
def plot_paths_yz(series: Mapping[str, np.ndarray], params: CircleParameters, out_path: Path,
                  run_title: str | None = None) -> Path:
    """Object centre and both tool-tip paths in the world y–z plane against the desired circle."""
    t = _time(series)
    task = params.circle_task()
    robots = params.robot_names
    t_ref = np.linspace(task.start_time_s, task.end_time_s, 721)
    x_ref = np.array([task.object_reference(tk).x_o for tk in t_ref])
    obj = _vec(series, sig.CONTACT_COMPONENT, sig.axes("obj"))
    mm = 1e3

    fig, (ax, ax_r) = plt.subplots(1, 2, figsize=(12.5, 6.0), gridspec_kw=dict(width_ratios=[1.0, 1.15]))
    ax.plot(x_ref[:, 1] * mm, x_ref[:, 2] * mm, "k--", lw=1.4,
            label=f"desired object centre (circle r = {task.circle_radius_m * mm:g} mm)")
    for k, r in enumerate(robots):
        ee = _vec(series, sig.plant_component(r), sig.axes("ee"))
        ax.plot(ee[:, 1] * mm, ee[:, 2] * mm, color=_colour(r, k), lw=1.2,
                label=f"{r} tool tip (x = {np.median(ee[:, 0]) * mm:.0f} mm, projected)")
    ax.plot(obj[:, 1] * mm, obj[:, 2] * mm, color="tab:green", lw=1.0, ls=":", label="object centre (actual)")
    c = task.object_centre_initial_m * mm
    ax.plot(c[1], c[2], "ko", ms=5, label="start / end point")
    # direction of motion: the path angle omega grows from 0, counter-clockwise in (y, z)
    cc, rr = task.circle_centre_m * mm, task.circle_radius_m * mm * 1.12
    w0, w1 = 0.20 * np.pi, 0.30 * np.pi
    ax.annotate("motion", xy=(cc[1] + rr * np.cos(w1), cc[2] + rr * np.sin(w1)),
                xytext=(cc[1] + rr * np.cos(w0), cc[2] + rr * np.sin(w0)), fontsize=8, ha="left",
                arrowprops=dict(arrowstyle="-|>", color="k", lw=1.2, connectionstyle="arc3,rad=0.15"))
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("world y [mm]")
    ax.set_ylabel("world z [mm]")
    ax.set_title("paths in the y–z plane\n(tool tips lie ±L_g/2 from the object centre in x: projected)",
                 fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="center", framealpha=0.9)

    # the paths overlap at this scale: the deviation from the circle shows the tracking quality
    for k, r in enumerate(robots):
        ee = _vec(series, sig.plant_component(r), sig.axes("ee"))
        ax_r.plot(t, _radial_deviation(ee, task) * mm, color=_colour(r, k), lw=1.2, label=f"{r} tool tip")
    ax_r.plot(t, _radial_deviation(obj, task) * mm, color="tab:green", lw=1.0, ls=":", label="object centre")
    _error_axes(ax_r, params, t, 0.01)
    ax_r.set_ylabel("distance from the circle centre − r [mm]")
    ax_r.set_title("radial deviation from the desired circle (y–z plane; + = outside)\n"
                   + _motion_note(params), fontsize=10)
    ax_r.legend(fontsize=8)
    fig.suptitle(_title(run_title, "Circle task: object and tool-tip paths"))
    place_panels(fig, **_PATHS_PANELS)
    return _save(fig, out_path)


def _radial_deviation(x_m: np.ndarray, task: CircleTask) -> np.ndarray:
    """Distance of each point from the circle centre in the y–z plane minus the radius [m]."""
    d = x_m[:, 1:3] - task.circle_centre_m[1:3]
    return np.hypot(d[:, 0], d[:, 1]) - task.circle_radius_m


def _robot_columns(series: Mapping[str, np.ndarray], params: CircleParameters, rows: int, height_in: float,
                   **share: bool):
    """(time, robots, figure, axes[row, robot]): one column of ``rows`` panels per robot."""
    robots = params.robot_names
    fig, axes = plt.subplots(rows, len(robots), figsize=(6.2 * len(robots), height_in), squeeze=False, **share)
    return _time(series), robots, fig, axes


def plot_normal_force(series: Mapping[str, np.ndarray], params: CircleParameters, out_path: Path,
                      run_title: str | None = None) -> Path:
    """Per robot: desired and actual normal (squeeze) force, and the force error lambda - lambda_d."""
    t, robots, fig, axes = _robot_columns(series, params, 2, 6.5, sharex=True)
    for k, r in enumerate(robots):
        index = params.robot(r).index
        lam = _col(series, sig.CONTACT_COMPONENT, sig.contact_port(index, "lambda"))
        lam_d = _col(series, sig.controller_component(r), "lambda_d")
        err = lam - lam_d
        top, bottom = axes[0, k], axes[1, k]
        top.plot(t, lam_d, "k--", lw=1.2, label=r"desired $\lambda_d$")
        top.plot(t, lam, color=_colour(r, k), lw=1.2, label=r"actual $\lambda$ (contact force)")
        top.set_ylabel("normal force [N]")
        _min_span(top, 0.05, float(np.median(lam_d)))
        top.set_title(f"{r} (robot {index})", fontsize=11)
        top.legend(fontsize=8, loc="lower right")
        bottom.plot(t, err, color=_colour(r, k), lw=1.2)
        _error_axes(bottom, params, t, 0.01)
        bottom.set_ylabel(r"force error $\lambda - \lambda_d$ [N]")
        bottom.set_title(f"force index (RMS error) {perf.l2_index(err):.3f} N, max |error| {np.max(np.abs(err)):.3f} N",
                         fontsize=9)
        _shade_motion(top, params, t)
        top.grid(True, alpha=0.3)
    return _save_time_figure(fig, out_path, run_title, "Normal force at the grasp faces", params,
                             _FORCE_PANELS)


def plot_position_error(series: Mapping[str, np.ndarray], params: CircleParameters, out_path: Path,
                        run_title: str | None = None) -> Path:
    """Per robot: tool-tip position error x - x_d along world x, y, z in mm."""
    t, robots, fig, axes = _robot_columns(series, params, 1, 4.6, sharey=True)
    for k, r in enumerate(robots):
        ee = _vec(series, sig.plant_component(r), sig.axes("ee"))
        xd = _vec(series, sig.controller_component(r), sig.axes("xd"))
        e_mm = (ee - xd) * 1e3
        ax = axes[0, k]
        for j, a in enumerate(sig.AXES):
            note = " (grasp normal)" if a == "x" else ""
            ax.plot(t, e_mm[:, j], color=AXIS_COLOURS[a], lw=1.2, label=rf"${a} - {a}_d${note}")
        _error_axes(ax, params, t, 0.01)
        if k == 0:
            ax.set_ylabel("tool-tip position error [mm]")
        ax.set_title(rf"{r}: RMS $\|x - x_d\|$ = {perf.l2_index(e_mm):.3f} mm", fontsize=10)
        ax.legend(fontsize=8)
    return _save_time_figure(fig, out_path, run_title, r"Tool-tip position error $x - x_d$ (world frame)", params,
                             _POSITION_PANELS)


def plot_joint_velocity(series: Mapping[str, np.ndarray], params: CircleParameters, out_path: Path,
                        run_title: str | None = None) -> Path:
    """Per robot and joint: true and observed joint velocity; last row: the observer error."""
    t, robots, fig, axes = _robot_columns(series, params, 4, 9.0, sharex=True)
    for k, r in enumerate(robots):
        qdot = _vec(series, sig.plant_component(r), sig.joints("qdot_true"))
        qhatdot = _vec(series, sig.observer_component(r), sig.joints("qhatdot"))
        for j in range(3):
            ax = axes[j, k]
            ax.plot(t, qdot[:, j], color=_colour(r, k), lw=1.6, label=r"true $\dot q$")
            ax.plot(t, qhatdot[:, j], "k--", lw=1.0, label=r"observed $\hat{\dot q}$")
            ax.set_ylabel(f"joint {j + 1} [rad/s]")
            if j == 0:
                ax.set_title(f"{r}", fontsize=11)
                ax.legend(fontsize=8, loc="best")
        ax = axes[3, k]
        for j in range(3):
            ax.plot(t, (qhatdot[:, j] - qdot[:, j]) * 1e3, lw=1.0, label=f"joint {j + 1}")
        ax.axhline(0.0, color="k", lw=0.8)
        _min_span(ax, 0.01)
        _clip_initial_transient(ax, t, (qhatdot - qdot) * 1e3, "mrad/s")
        ax.set_ylabel(r"$\hat{\dot q} - \dot q$ [mrad/s]")
        ax.set_xlabel("time [s]")
        ax.legend(fontsize=8, ncol=3, loc="upper right")
        for j in range(4):
            _shade_motion(axes[j, k], params, t)
            axes[j, k].grid(True, alpha=0.3)
    return _save_time_figure(fig, out_path, run_title, "Joint velocity: true vs observer estimate", params,
                             _VELOCITY_PANELS)


def _clip_initial_transient(ax, t: np.ndarray, values: np.ndarray, unit: str, settle_s: float = 0.5) -> None:
    """Scale the y axis to the samples after ``settle_s`` when the start-up peak would flatten them,
    and say so on the axes."""
    late = t >= t[0] + settle_s
    if not late.any() or late.all():
        return
    peak_all, peak_late = np.max(np.abs(values)), np.max(np.abs(values[late]))
    if not peak_late > 0.0 or peak_all <= 3.0 * peak_late:
        return
    ax.set_ylim(-1.3 * peak_late, 1.3 * peak_late)
    ax.text(0.01, 0.04, f"start-up peak {peak_all:.3g} {unit} (t < {settle_s:g} s) off scale",
            transform=ax.transAxes, fontsize=7, color="0.3")


def plot_circle_series(series: Mapping[str, np.ndarray], params: CircleParameters, out_dir: Path,
                       run_title: str | None = None, only: Collection[str] | None = None) -> list[Path]:
    """The figures of a circle run (all, or those of :data:`CIRCLE_FIGURES` named in ``only``) from its columns,
    written into ``out_dir``."""
    out_dir = Path(out_dir)
    figures = (plot_paths_yz, plot_normal_force, plot_position_error, plot_joint_velocity)
    return [f(series, params, out_dir / name, run_title) for f, name in zip(figures, CIRCLE_FIGURES)
            if only is None or name in only]


def plot_circle_run(run_dir: Path, params: CircleParameters | None = None,
                    columns: Mapping[str, np.ndarray] | None = None,
                    only: Collection[str] | None = None) -> list[Path]:
    """Write ``paths_yz.png``, ``normal_force.png``, ``position_error.png`` and ``joint_velocity.png`` (or those
    named in ``only``) into ``run_dir`` from ``columns`` or its ``results.csv``.

    Args:
        run_dir: a run folder holding ``results.csv`` (and optionally ``summary.json``, whose
            controller names the figures).
        params: the run's parameters; the default circle parameters when omitted (a run's
            ``--set`` overrides are not stored with it yet).
        columns: the run's recorded columns; when None, read from ``results.csv`` (at most
            :data:`CIRCLE_PLOT_MAX_ROWS` evenly spaced rows: a longer run is drawn, and the figures' titles
            computed, from every k-th sample, which the title then says).

    Returns:
        The written PNG paths.

    Raises:
        PlotError: naming the file when ``results.csv`` is missing, empty or lacks a column.
    """
    run_dir = Path(run_dir)
    csv_path = run_dir / "results.csv"
    from .mechanics import member_columns  # a container run records mechanics.<component>__<variable>
    if params is None:
        from . import SCENARIO
        params = SCENARIO.load_params()
    series, stride = _read_results(csv_path, params) if columns is None else (columns, 1)
    series = member_columns(series)
    title = _run_title(run_dir) + (f"; one sample in {stride} drawn" if stride > 1 else "")
    try:
        return plot_circle_series(series, params, run_dir, title, only)
    except PlotError as exc:
        raise PlotError(str(exc).replace("results:", f"{csv_path}:", 1)) from None


def _run_title(run_dir: Path) -> str:
    """``"proposed controller, co-simulation (runs/rp)"`` from summary.json when it is readable, else the
    folder; the folder is left out when it only repeats the controller's name."""
    try:
        summary = json.loads((run_dir / "summary.json").read_text(encoding="utf-8"))
        controller, kind = summary.get("controller"), summary.get("kind")
    except (OSError, ValueError, AttributeError):
        controller, kind = None, None
    if not controller:
        return run_dir.name
    title = f"{controller} controller" + (f", {kind}" if kind else "")
    return title if run_dir.name == controller else f"{title} ({run_dir.name})"


# --- comparison of runs -----------------------------------------------------------------------------
def plot_comparison(summaries: Mapping[str, Mapping[str, Any]], out_path: Path) -> Path:
    """Bar chart of the circle performance indices (RMS position error [mm], RMS force error [N]) of
    each robot, one bar per run (``{label: summary}``, e.g. baseline vs proposed)."""
    if not summaries:
        raise ValueError("plot_comparison: no summaries given")
    labels = list(summaries)
    robots = list(next(iter(summaries.values()))["robots"])
    panels = (("position_index_m", 1e3, "position index [mm]", r"RMS $\|x - x_d\|$ of the tool tip"),
              ("force_index_n", 1.0, "force index [N]", r"RMS $|\lambda - \lambda_d|$"))
    fig, axes = plt.subplots(1, 2, figsize=(11.0, 4.6))
    width = 0.8 / len(labels)
    x = np.arange(len(robots))
    for ax, (key, scale, ylabel, what) in zip(axes, panels):
        for n, label in enumerate(labels):
            values = [summaries[label]["robots"][r][key] for r in robots]
            heights = [np.nan if v is None else v * scale for v in values]
            bars = ax.bar(x + (n - (len(labels) - 1) / 2) * width, heights, width, label=label, color=f"C{n}")
            first = [summaries[labels[0]]["robots"][r][key] for r in robots]
            texts = []
            for h, v, v0 in zip(heights, values, first):
                text = "" if np.isnan(h) else f"{h:.3g}"
                if n > 0 and text and v0:
                    text += f"\n({100.0 * (v - v0) / v0:+.0f} %)"
                texts.append(text)
            ax.bar_label(bars, labels=texts, fontsize=8, padding=2)
        ax.set_xticks(x, robots)
        ax.set_ylabel(ylabel)
        ax.set_title(what, fontsize=10)
        ax.margins(y=0.2)
        ax.grid(True, axis="y", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"Performance indices over the whole run (lower is better; % vs {labels[0]})", fontsize=11)
    fig.tight_layout()
    return _save(fig, out_path)


def plotted_columns(params: CircleParameters) -> set[str]:
    """The columns the figures of one run draw (``component.variable``)."""
    names = {sig.column(sig.CONTACT_COMPONENT, v) for v in sig.axes("obj")}
    for r in params.robot_names:
        p, o, c = sig.plant_component(r), sig.observer_component(r), sig.controller_component(r)
        names |= {sig.column(p, v) for v in (*sig.axes("ee"), *sig.joints("qdot_true"))}
        names |= {sig.column(c, v) for v in (*sig.axes("xd"), "lambda_d")}
        names |= {sig.column(o, v) for v in sig.joints("qhatdot")}
        names.add(sig.column(sig.CONTACT_COMPONENT, sig.contact_port(params.robot(r).index, "lambda")))
    return names


def _read_results(csv_path: Path, params: CircleParameters) -> tuple[dict[str, np.ndarray], int]:
    """(the plotted columns of at most CIRCLE_PLOT_MAX_ROWS evenly spaced rows of ``csv_path``, the stride they were
    taken at): a bounded read whatever the run's length."""
    from .mechanics import member_name
    if not csv_path.is_file():
        raise PlotError(f"{csv_path}: no such file (a run folder holds results.csv)")
    wanted = plotted_columns(params) | {"time"}
    keep = lambda name: name in wanted or member_name(name) in wanted  # noqa: E731
    try:
        return (read_csv_decimated(csv_path, CIRCLE_PLOT_MAX_ROWS, keep),
                decimation_stride(csv_path, CIRCLE_PLOT_MAX_ROWS))
    except (ValueError, StopIteration) as exc:
        raise PlotError(f"{csv_path}: not a readable results CSV: {exc}") from exc
