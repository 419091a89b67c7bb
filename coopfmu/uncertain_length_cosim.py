"""The Erhart–Hirche scenario (seed 002, spec §7) co-simulated: the EH_Plant, EH_Object and EH_Ctrl FMUs
as an SSP system, run by the generic master, with the scenario's figures merged into the master's
summary and plots of the run.

System (spec §8.4): three components exchanging every ``simulation.sample_time_s`` = 9 ms (the object
sub-steps itself with RK4 at ``object.internal_step_s`` = 0.5 ms inside its FMU)::

    eh_plant.eh_x{i}_{x,y}, eh_v{i}_{x,y} -> eh_object        (end-effector positions, velocities)
    eh_object.eh_f{i}_{x,y}, eh_phio      -> eh_ctrl          (sensed forces, oracle angle)
    eh_ctrl.eh_vr{i}_{x,y}                -> eh_plant         (reference velocities)

Exchange order and master algorithm. The in-process reference (:mod:`coopfmu.uncertain_length`) found
the order that reproduces spec §7.6: per step, give the object the end-effector positions at t_k and
read the forces; run the controller; set the plant's reference; give the object the plant's
direct-feedthrough velocity (= the new reference when tau_v = 0); then step all three from t_k. The
FMUs declare exactly this as their direct feedthrough (EH_Object's forces depend on ``eh_x`` only --
they are the sampled left-limit forces, see :mod:`fmus.eh_object_fmu`; EH_Ctrl's ``eh_vr`` on the
forces; EH_Plant's ``eh_v`` on ``eh_vr``), so the graph is acyclic and the master's exchange at each
communication point resolves it in topological order: eh_plant.eh_x -> eh_object.eh_f -> eh_ctrl.eh_vr
-> eh_plant.eh_v -> eh_object.eh_v. The **jacobi** algorithm then steps every component from these
consistent values at t_k, which is that order exactly (the object extrapolates with the velocity held
over the coming step; the controller integrates eps and psi sampled at t_k). Gauss-Seidel would hand
components end-of-step values computed with stale inputs (e.g. the object the plant's x(t_{k+1}) to
extrapolate from t_k). Measured over 60 s with oracle sensing: Jacobi reproduces the in-process reference
bit for bit; Gauss-Seidel deviates from it by up to 2.1 mm (from 0.70 m) and 1.6 mm (from 0.20 m).

Had EH_Object's forces used the current ``eh_v`` (right limit), the declared feedthrough would close a
true algebraic loop eh_object.eh_f -> eh_ctrl.eh_vr -> eh_plant.eh_v -> eh_object.eh_f, which the master
solves by fixed-point iteration at every step (about 15 sweeps, loop gain k_p b_g = 0.2) to a non-causal
solution: force sensing then ends at 0.4759 m instead of 0.4779 m (measured in-process).

Usage::

    coopfmu run uncertain-length --initial-length 0.2 --sensing force --out runs/eh_force_02
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from master.errors import MasterError
from master.run import RunResult, run_system
from master.ssp import ComponentSpec, ConnectionSpec, ParameterValue, SystemSpec, write_ssp

from foundation import params as P
from .bindings import adapter_bindings
from foundation.signals.circle import column
from .uncertain_length import SUMMARY_TIMES_S, check_parameters, initial_effector_positions_m, squeeze_force_N

DEFAULT_FMU_DIR = Path("build/fmus")
PLANT_FMU, OBJECT_FMU, CTRL_FMU = "EH_Plant.fmu", "EH_Object.fmu", "EH_Ctrl.fmu"
EH_MODELS = ("EH_Plant", "EH_Object", "EH_Ctrl")
PLANT, OBJECT, CTRL = "eh_plant", "eh_object", "eh_ctrl"
SSP_NAME = "uncertain_length.ssp"
AXES = ("x", "y")
ROBOTS = (1, 2)
#: PNG files written by :func:`plot_uncertain_length_run`, in order
FIGURES = ("length_estimate.png", "angle_errors.png", "internal_force.png")


# --- the system ------------------------------------------------------------------------------------
def uncertain_length_system(params: Mapping[str, Any], fmu_dir: Path,
                            stop_time_s: float | None = None) -> SystemSpec:
    """The three-FMU system with every parameter bound from ``params`` (not yet written)."""
    from fmus.eh_ctrl_fmu import EhCtrlAdapter
    from fmus.eh_object_fmu import EhObjectAdapter
    from fmus.eh_plant_fmu import EhPlantAdapter, x_start

    fmu_dir = Path(fmu_dir)
    sim = params["simulation"]
    h = float(sim["sample_time_s"])
    start = initial_effector_positions_m(params)
    plant_values = adapter_bindings(EhPlantAdapter, params) + [
        ParameterValue(x_start(i, a), "Real", float(start[i - 1][k]),
                       origin="grasp points moved inwards by F_sq/k_g (plant.planar_object.initial_effector_positions_m)")
        for i in ROBOTS for k, a in enumerate(AXES)]
    components = [
        ComponentSpec(PLANT, str(fmu_dir / PLANT_FMU), parameters=plant_values, step_size=h),
        ComponentSpec(OBJECT, str(fmu_dir / OBJECT_FMU), parameters=adapter_bindings(EhObjectAdapter, params), step_size=h),
        ComponentSpec(CTRL, str(fmu_dir / CTRL_FMU), parameters=adapter_bindings(EhCtrlAdapter, params), step_size=h),
    ]
    connections: list[ConnectionSpec] = []
    for i in ROBOTS:
        for a in AXES:
            connections += [ConnectionSpec(PLANT, f"eh_x{i}_{a}", OBJECT, f"eh_x{i}_{a}"),
                            ConnectionSpec(PLANT, f"eh_v{i}_{a}", OBJECT, f"eh_v{i}_{a}"),
                            ConnectionSpec(OBJECT, f"eh_f{i}_{a}", CTRL, f"eh_f{i}_{a}"),
                            ConnectionSpec(CTRL, f"eh_vr{i}_{a}", PLANT, f"eh_vr{i}_{a}")]
    connections.append(ConnectionSpec(OBJECT, "eh_phio", CTRL, "eh_phio"))
    stop = float(stop_time_s if stop_time_s is not None else sim["stop_time_s"])
    return SystemSpec(name=f"uncertain_length_{params['sensing']['mode']}", components=components,
                      connections=connections, start_time=float(sim["start_time_s"]), stop_time=stop, step_size=h,
                      algorithm=str(params["cosimulation"]["algorithm"]))


def export_uncertain_length_ssp(params: Mapping[str, Any], out_path: Path, fmu_dir: Path = DEFAULT_FMU_DIR,
                                stop_time_s: float | None = None) -> Path:
    """Write the system with its FMUs and every parameter bound as an ``.ssp`` archive.

    The parameters are checked first (:func:`coopfmu.uncertain_length.check_parameters`), so an archive
    that cannot run is never written.
    """
    check_parameters(params)
    _check_stop_time(params, stop_time_s)
    return write_ssp(out_path, uncertain_length_system(params, fmu_dir, stop_time_s))


def ensure_fmus(fmu_dir: Path = DEFAULT_FMU_DIR) -> dict[str, tuple[Path, bool]]:
    """Build EH_Plant, EH_Object and EH_Ctrl if missing or older than the sources (as ``coopfmu build``)."""
    from fmus.build import BLOCKS, build_all
    return build_all(fmu_dir, blocks=[b for b in BLOCKS if b.model_name in EH_MODELS])


def _check_stop_time(params: Mapping[str, Any], stop_time_s: float | None) -> None:
    sim = params["simulation"]
    stop = float(stop_time_s if stop_time_s is not None else sim["stop_time_s"])
    span = (stop - float(sim["start_time_s"])) / float(sim["sample_time_s"])
    if not (math.isfinite(span) and round(span) >= 1 and abs(span - round(span)) <= 1e-6):
        raise P.ParameterError(
            f"stop time {stop!r} s: the run from simulation.start_time_s = {sim['start_time_s']!r} s must be a "
            f"positive whole multiple of simulation.sample_time_s = {sim['sample_time_s']!r} s (spec §0.3; e.g. "
            f"{float(sim['start_time_s']) + max(1, round(span)) * float(sim['sample_time_s']):.6g} s)")


# --- the run ----------------------------------------------------------------------------------------
def run_uncertain_length_cosim(params: Mapping[str, Any], out_dir: Path, fmu_dir: Path = DEFAULT_FMU_DIR,
                               stop_time_s: float | None = None, algorithm: str | None = None,
                               progress: bool | Callable | None = None, real_time: bool | float = False,
                               plots: bool = True) -> RunResult:
    """Co-simulate the scenario with ``params``; write ``uncertain_length.ssp``, ``results.csv``,
    ``summary.json`` and the plots into ``out_dir``.

    Parameters are checked before anything is built or run (zero/negative initial length, force sensing
    without squeeze, a stop time off the 9 ms grid: :class:`foundation.params.ParameterError` naming the
    key). On a failure during the run the master's files are kept (valid CSV up to the last completed
    step, summary with the status and the scenario keys) and the error is re-raised.

    Returns:
        The master's :class:`~master.run.RunResult` with the scenario summary merged (see
        :func:`scenario_summary`).
    """
    check_parameters(params)
    _check_stop_time(params, stop_time_s)
    out_dir = Path(out_dir)
    import time
    t_build = time.perf_counter()
    ensure_fmus(Path(fmu_dir))
    build_wall = time.perf_counter() - t_build
    out_dir.mkdir(parents=True, exist_ok=True)
    ssp = export_uncertain_length_ssp(params, out_dir / SSP_NAME, Path(fmu_dir), stop_time_s)
    algorithm = algorithm or params["cosimulation"]["algorithm"]
    try:
        result = run_system(ssp, out_dir, stop_time=stop_time_s, algorithm=algorithm, progress=progress,
                            real_time=real_time)
    except MasterError as exc:
        partial = getattr(exc, "result", None)
        if partial is not None and partial.out_dir is not None:
            partial.summary.update(_scenario_keys(params))
            partial.summary["fmu_build_wall_time_s"] = build_wall
            partial.write_summary()
        raise
    result.summary["fmu_build_wall_time_s"] = build_wall
    result.summary.update(scenario_summary(params, result.columns))
    result.write_summary()
    if plots:
        result.summary["plots"] = [p.name for p in plot_uncertain_length_run(out_dir, params, result.columns)]
        result.write_summary()
    return result


def compressed_grasp_length_m(params: Mapping[str, Any]) -> float:
    """``d - 2 F_sq / k_g``: the end-effector distance at which both grasp springs carry the squeeze."""
    return float(params["object"]["true_length_m"]) - 2.0 * squeeze_force_N(params) / float(
        params["object"]["grasp_stiffness_N_per_m"])


def _scenario_keys(params: Mapping[str, Any]) -> dict[str, Any]:
    return {"scenario": "uncertain-length", "kind": "co-simulation", "sensing": params["sensing"]["mode"],
            "true_length_m": float(params["object"]["true_length_m"]),
            "initial_length_m": float(params["task"]["initial_length_m"]),
            "squeeze_force_n": squeeze_force_N(params),
            "compressed_grasp_length_m": compressed_grasp_length_m(params)}


def scenario_summary(params: Mapping[str, Any], columns: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """The scenario's figures from the recorded columns.

    Keys: ``scenario`` ("uncertain-length"), ``kind``, ``sensing``, ``true_length_m``,
    ``initial_length_m``, ``squeeze_force_n``, ``compressed_grasp_length_m`` (d - 2 F_sq/k_g, what force
    sensing converges to), ``length_estimate_final_m``, ``length_estimate_at_s`` ({"10", "20", "40",
    "60"}: d_hat at the grid sample nearest each time, None past the end), ``max_angle_error_deg``
    (max |eps_i| over both robots), ``max_internal_force_n`` (max |internal force| of the object),
    ``final_grasp_distance_m``. The master's ``wall_time_s`` and ``real_time_factor`` stay as they are.
    """
    t = np.asarray(columns["time"], float)
    d_hat = np.asarray(columns[column(CTRL, "eh_dhat")], float)
    h = float(params["simulation"]["sample_time_s"])
    at: dict[str, float | None] = {}
    for ts in SUMMARY_TIMES_S:
        k = int(round((ts - t[0]) / h))
        at[f"{ts:g}"] = float(d_hat[k]) if 0 <= k < t.size else None
    eps = np.concatenate([np.asarray(columns[column(CTRL, f"eh_eps{i}")], float) for i in ROBOTS])
    summary = _scenario_keys(params)
    summary.update({
        "length_estimate_final_m": float(d_hat[-1]),
        "length_estimate_at_s": at,
        "max_angle_error_deg": float(np.degrees(np.max(np.abs(eps)))),
        "max_internal_force_n": float(np.max(np.abs(columns[column(OBJECT, "eh_fint")]))),
        "final_grasp_distance_m": float(columns[column(OBJECT, "eh_dist")][-1]),
    })
    return summary


# --- plots ------------------------------------------------------------------------------------------
def _pyplot():
    import matplotlib
    matplotlib.use("Agg")  # headless
    import matplotlib.pyplot as plt
    return plt


def _save(fig, path: Path) -> Path:
    plt = _pyplot()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        fig.savefig(path, dpi=110)
    finally:
        plt.close(fig)
    return path


def _label(params_or_summary: Mapping[str, Any]) -> str:
    s = params_or_summary
    if "initial_length_m" in s:
        return f"d_hat(0) = {s['initial_length_m']:g} m, {s.get('sensing', '?')} sensing"
    return (f"d_hat(0) = {s['task']['initial_length_m']:g} m, {s['sensing']['mode']} sensing")


def plot_uncertain_length_run(out_dir: Path, params: Mapping[str, Any],
                              columns: Mapping[str, np.ndarray] | None = None) -> list[Path]:
    """``length_estimate.png``, ``angle_errors.png`` and ``internal_force.png`` of one run in ``out_dir``.

    ``columns``: the recorded columns; read from ``out_dir/results.csv`` when None.
    """
    from .results import read_csv

    plt = _pyplot()
    out_dir = Path(out_dir)
    if columns is None:
        columns = read_csv(out_dir / "results.csv")
    t = np.asarray(columns["time"], float)
    title = _label(params)
    d_true = float(params["object"]["true_length_m"])
    paths = []

    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    ax.plot(t, columns[column(CTRL, "eh_dhat")], color="tab:blue", label="estimate d_hat")
    ax.axhline(d_true, color="k", ls="--", lw=1, label=f"true length d = {d_true:g} m")
    if squeeze_force_N(params) > 0.0:
        dc = compressed_grasp_length_m(params)
        ax.axhline(dc, color="tab:red", ls=":", lw=1.2, label=f"compressed grasp length d - 2F_sq/k_g = {dc:.4g} m")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("length [m]")
    ax.set_title(f"Object length estimate — {title}")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    paths.append(_save(fig, out_dir / FIGURES[0]))

    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    for i, colour in zip(ROBOTS, ("tab:blue", "tab:orange")):
        ax.plot(t, np.degrees(columns[column(CTRL, f"eh_eps{i}")]), color=colour, label=f"eps_{i} (robot {i})")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("angular error [deg]")
    ax.set_title(f"Angular errors eps_i = phi_hat_i - phi_o — {title}")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    paths.append(_save(fig, out_dir / FIGURES[1]))

    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    ax.plot(t, columns[column(OBJECT, "eh_fint")], color="tab:green", label="object (grasp springs)")
    ax.plot(t, columns[column(CTRL, "eh_fint_model")], color="tab:purple", ls="--", lw=1,
            label="rigid-model closed form (spec 7.3)")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("internal force [N] (> 0 compressed)")
    ax.set_title(f"Internal force — {title}")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    paths.append(_save(fig, out_dir / FIGURES[2]))
    return paths


def plot_length_overlay(run_dirs: Sequence[Path], out_path: Path) -> Path:
    """Overlay of the length estimates of several uncertain-length runs (for ``coopfmu compare``).

    Each run folder holds ``summary.json`` (labels, true and compressed lengths) and ``results.csv``.

    Raises:
        ValueError: naming the folder, if a run lacks its files, the d_hat column, or is of another scenario.
    """
    from .results import read_csv

    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 4.5))
    references: dict[float, str] = {}
    try:
        for k, run_dir in enumerate(map(Path, run_dirs)):
            summary_path, csv_path = run_dir / "summary.json", run_dir / "results.csv"
            if not (summary_path.is_file() and csv_path.is_file()):
                raise ValueError(f"{run_dir}: a run folder needs summary.json and results.csv")
            summary = json.loads(summary_path.read_text())
            if str(summary.get("scenario", "")).replace("_", "-") != "uncertain-length":
                raise ValueError(f"{run_dir}: not an uncertain-length run (scenario {summary.get('scenario')!r})")
            cols = read_csv(csv_path)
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
