"""Figures of an uncertain-length run and the overlay of several runs' length estimates (headless PNGs)."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable, Collection, Mapping, Sequence

import numpy as np

from foundation.signals import column
from foundation.signals.uncertain_length import CTRL, OBJECT, ROBOTS

from ...plotting import place_panels, plt, save_figure as _save
from ...results import read_csv
from ..base import PLOT_MAX_ROWS
from .metrics import NAME, RUN_PLOTS, compressed_grasp_length_m

#: PNG files written by :func:`plot_uncertain_length_run`, in order
FIGURES = RUN_PLOTS
#: margins of each of them [in] (:func:`coopfmu.plotting.place_panels`): the widest tight_layout chose for the runs of
#: both sensing modes from both initial lengths (0.88 in on the left, for the internal force's tick labels), plus
#: ~0.05 in
_RUN_PANELS = dict(left_in=0.92, right_in=0.15, top_in=0.40, bottom_in=0.62)


def _label(params_or_summary: Mapping[str, Any]) -> str:
    s = params_or_summary
    if "initial_length_m" in s:
        return f"d_hat(0) = {s['initial_length_m']:g} m, {s.get('sensing', '?')} sensing"
    return f"d_hat(0) = {s.controller.initial_length_m:g} m, {s.controller.sensing_mode} sensing"


def _finish(fig, ax, ylabel: str, title: str, path: Path) -> Path:
    """Label a time plot of one run, draw its grid and legend, place it at the run figures' margins and save it."""
    ax.set_xlabel("time [s]")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    place_panels(fig, **_RUN_PANELS)
    return _save(fig, path)


def plot_uncertain_length_run(out_dir: Path, params: Mapping[str, Any],
                              columns: Mapping[str, np.ndarray] | None = None,
                              only: Collection[str] | None = None) -> list[Path]:
    """``length_estimate.png``, ``angle_errors.png`` and ``internal_force.png`` of one run (or those named in
    ``only``) in ``out_dir``.

    ``columns``: the recorded columns; read from ``out_dir/results.csv`` when None (at most
    :data:`~coopfmu.scenarios.base.PLOT_MAX_ROWS` evenly spaced rows: memory bounded for a run of any length).
    """
    out_dir = Path(out_dir)
    if columns is None:
        columns = read_csv(out_dir / "results.csv", max_rows=PLOT_MAX_ROWS)
    t = np.asarray(columns["time"], float)
    title = _label(params)
    figures: tuple[Callable[..., Path], ...] = (_plot_length_estimate, _plot_angle_errors, _plot_internal_force)
    return [f(t, columns, params, title, out_dir / name) for f, name in zip(figures, FIGURES)
            if only is None or name in only]


def _plot_length_estimate(t: np.ndarray, columns: Mapping[str, np.ndarray], params: Mapping[str, Any],
                          title: str, path: Path) -> Path:
    d_true = params.object.length_m
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    ax.plot(t, columns[column(CTRL, "eh_dhat")], color="tab:blue", label="estimate d_hat")
    ax.axhline(d_true, color="k", ls="--", lw=1, label=f"true length d = {d_true:g} m")
    if params.squeeze_force_N > 0.0:
        dc = compressed_grasp_length_m(params)
        ax.axhline(dc, color="tab:red", ls=":", lw=1.2, label=f"compressed grasp length d - 2F_sq/k_g = {dc:.4g} m")
    return _finish(fig, ax, "length [m]", f"Object length estimate — {title}", path)


def _plot_angle_errors(t: np.ndarray, columns: Mapping[str, np.ndarray], params: Mapping[str, Any],
                       title: str, path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    for i, colour in zip(ROBOTS, ("tab:blue", "tab:orange")):
        ax.plot(t, np.degrees(columns[column(CTRL, f"eh_eps{i}")]), color=colour, label=f"eps_{i} (robot {i})")
    return _finish(fig, ax, "angular error [deg]", f"Angular errors eps_i = phi_hat_i - phi_o — {title}", path)


def _plot_internal_force(t: np.ndarray, columns: Mapping[str, np.ndarray], params: Mapping[str, Any],
                         title: str, path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    ax.plot(t, columns[column(OBJECT, "eh_fint")], color="tab:green", label="object (grasp springs)")
    ax.plot(t, columns[column(CTRL, "eh_fint_model")], color="tab:purple", ls="--", lw=1,
            label="rigid-model closed form (spec 7.3)")
    return _finish(fig, ax, "internal force [N] (> 0 compressed)", f"Internal force — {title}", path)


def plot_length_overlay(run_dirs: Sequence[Path], out_path: Path) -> Path:
    """Overlay of the length estimates of several uncertain-length runs (for ``coopfmu compare``).

    Each run folder holds ``summary.json`` (labels, true and compressed lengths) and ``results.csv``.

    Raises:
        ValueError: naming the folder, if a run lacks its files, the d_hat column, or is of another scenario.
    """
    fig, ax = plt.subplots(figsize=(8, 4.5))
    references: dict[float, str] = {}
    try:
        for k, run_dir in enumerate(map(Path, run_dirs)):
            summary_path, csv_path = run_dir / "summary.json", run_dir / "results.csv"
            if not (summary_path.is_file() and csv_path.is_file()):
                raise ValueError(f"{run_dir}: a run folder needs summary.json and results.csv")
            summary = json.loads(summary_path.read_text(encoding="utf-8"))
            if summary.get("scenario") != NAME:
                raise ValueError(f"{run_dir}: not an uncertain-length run (scenario {summary.get('scenario')!r})")
            cols = read_csv(csv_path, max_rows=PLOT_MAX_ROWS)
            name = column(CTRL, "eh_dhat")
            if name not in cols:
                raise ValueError(f"{csv_path}: no column {name!r}")
            ax.plot(cols["time"], cols[name], color=f"C{k}", label=f"{run_dir.name}: {_label(summary)}")
            references[round(float(summary["true_length_m"]), 9)] = "true length d"
            if summary.get("sensing") == "force" and summary.get("compressed_grasp_length_m") is not None:
                references.setdefault(round(float(summary["compressed_grasp_length_m"]), 9),
                                      "compressed grasp length d - 2F_sq/k_g")
        for value, what in references.items():
            ax.axhline(value, color="k" if what.startswith("true") else "tab:red",
                       ls="--" if what.startswith("true") else ":", lw=1, label=f"{what} = {value:.4g} m")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("length estimate d_hat [m]")
        ax.set_title("Object length estimates")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
        fig.tight_layout()
    except BaseException:
        plt.close(fig)
        raise
    return _save(fig, Path(out_path))
