"""In-process (monolithic) reference of the Erhart–Hirche scenario, compliant model (b) (spec §7.5).

Three blocks exchange signals once per communication step ``h`` (9 ms), in the order of
spec §8.4, exactly as the FMU co-simulation (EH_Object, EH_Ctrl, EH_Plant; :mod:`.system`) does under the master's jacobi algorithm (identical results to round-off):

1. **object** (:class:`plant.planar_object.PlanarGraspedObject`): gets the end-effector positions
   and velocities at ``t_k`` and outputs the forces on the end effectors and ``phi_o``;
2. **controller + adaptation** (:class:`controller.adaptive_length.AdaptiveLengthController`):
   gets those and outputs the reference velocities ``v_i^r`` to hold over the step;
3. **plant** (:class:`plant.velocity_effector.VelocityEffectors`): gets ``v_i^r``;
4. **plant -> object**: the end-effector velocities, which without a lag are the references
   just set (the plant's velocity output has direct feedthrough from its reference input).

Then all three step from ``t_k`` to ``t_{k+1}``; grid times are ``t0 + n h`` from an integer
counter. Each signal is exchanged once per step. The forces read in 1 use the end-effector
velocity of the previous exchange, the one held over ``[t_{k-1}, t_k]`` (the left limit at
``t_k``); the object's step uses the velocity exchanged in 4, the one held over
``[t_k, t_{k+1}]``, so its linear extrapolation ``x_i(t_k) + v_i (t - t_k)`` of the end
effectors is exact (spec §7.5 b). Extrapolating with the previous step's velocity instead (the
object reading only plant outputs from before the plant got its input) lags the object's view
of the end effectors by one step; with force sensing that tilts the measured force direction
in proportion to the angular acceleration and biases d_hat by about -2.7 mm (0.4752 m instead
of 0.4779 m at 120 s).

Every signal is recorded under the column name the co-simulation records
(:mod:`foundation.signals.uncertain_length`, ``component.variable``), so one summary function and one
comparison serve both.

Usage::

    coopfmu reference uncertain-length --sensing force --initial-length 0.2 --out runs/ref_force_02
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

import numpy as np

from controller.adaptive_length import AdaptiveLengthController
from foundation import params as params_mod
from foundation.signals import column, names, row as signal_row
from foundation.signals import uncertain_length as sig
from foundation.signals.uncertain_length import CTRL, OBJECT, PLANT
from master.system import check_step_count
from plant.planar_object import PlanarGraspedObject
from plant.velocity_effector import VelocityEffectors

from ...results import CsvRecorder, column_chunks, read_csv_chunks, recorded_run, write_json_atomic
from .metrics import scenario_keys, scenario_summary_chunks
from .parameters import UncertainLengthParameters


def step_count(params: UncertainLengthParameters, stop_time_s: float | None = None) -> int:
    """Number of communication steps from ``simulation.start_time_s`` to ``stop_time_s`` (default
    ``simulation.stop_time_s``); the run length must be a positive whole multiple of the sample time.

    Raises:
        master.SystemCheckError: more steps than the master takes (naming ``--stop-time``).
        foundation.params.ParameterError: naming the keys, with the nearest valid stop time.
    """
    run = params.run
    stop = float(stop_time_s if stop_time_s is not None else run.stop_time_s)
    t0_s, h_s = run.start_time_s, run.sample_time_s
    check_step_count(t0_s, stop, h_s, "the uncertain-length run (simulation.sample_time_s)",
                     "simulation.sample_time_s (--set)")
    span = (stop - t0_s) / h_s
    if not (math.isfinite(span) and round(span) >= 1 and abs(span - round(span)) <= 1e-6):
        raise params_mod.ParameterError(
            f"stop time {stop!r} s (simulation.stop_time_s or the run's stop time): the run from "
            f"simulation.start_time_s = {run.start_time_s!r} s must be a positive whole multiple of "
            f"simulation.sample_time_s = {run.sample_time_s!r} s (spec §0.3; e.g. "
            f"{t0_s + max(1, round(span)) * h_s:.6g} s)")
    return int(round(span))


@dataclass(frozen=True)
class UncertainLengthResult:
    """Columns on the communication grid (index n <-> t0 + n h) and the summary.

    ``series``: ``{"time": t, "eh_ctrl.eh_dhat": ..., ...}``, the co-simulation's column names.
    """

    time_s: np.ndarray
    series: dict[str, np.ndarray]
    summary: dict[str, Any]


_TABLES = ((PLANT, sig.PLANT_OUTPUTS), (OBJECT, sig.OBJECT_OUTPUTS), (CTRL, sig.CTRL_OUTPUTS))


def recorded_columns() -> list[str]:
    """The recorded columns (without ``time``), in the co-simulation's order: every output of EH_Plant,
    EH_Object and EH_Ctrl."""
    return [column(component, n) for component, table in _TABLES for n in names(table)]


def _simulate(params: UncertainLengthParameters, n_steps: int, recorder: CsvRecorder | None,
              progress: Callable[[int, int], None] | None, keep_rows: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """The exchange of the module docstring for ``n_steps`` steps; (time [s], rows in recorded_columns order;
    none unless ``keep_rows``: then only ``recorder`` gets them)."""
    t0_s, h_s = params.run.start_time_s, params.run.sample_time_s
    effectors = VelocityEffectors.of(params.effectors)
    obj = PlanarGraspedObject(params.object)
    ctrl = AdaptiveLengthController(params.controller)
    # initialization exchange: the end effectors start at rest
    obj.set_effectors(effectors.position_m(0), effectors.velocity_m_s(0),
                      effectors.position_m(1), effectors.velocity_m_s(1))
    rows: list[list[float]] = []
    for n in range(n_steps + 1):
        t_s = t0_s + n * h_s
        # 1. object: positions at t_k; velocities still those of the previous exchange (left limit)
        x1, x2 = effectors.position_m(0), effectors.position_m(1)
        obj.set_effector_positions(x1, x2)
        o = obj.outputs()
        # 2. controller + adaptation
        ctrl.set_inputs(o.force1_N, o.force2_N, o.angle_rad)
        c = ctrl.outputs(t_s)
        # 3. plant
        effectors.set_reference_velocity(0, c.reference_velocity1_m_s)
        effectors.set_reference_velocity(1, c.reference_velocity2_m_s)
        # 4. plant -> object: the velocities held over the coming step
        v1, v2 = effectors.velocity_m_s(0), effectors.velocity_m_s(1)
        obj.set_effector_velocities(v1, v2)
        row = (signal_row(sig.PLANT_OUTPUTS, {"x1": x1, "x2": x2, "v1": v1, "v2": v2})
               + signal_row(sig.OBJECT_OUTPUTS, o.signals()) + signal_row(sig.CTRL_OUTPUTS, c.signals()))
        if keep_rows:
            rows.append(row)
        if recorder is not None:
            recorder.write(t_s, row)
        if progress is not None:
            progress(n, n_steps)
        if n == n_steps:
            break
        obj.step(t_s, h_s)
        ctrl.step(t_s, h_s)
        effectors.step(h_s)
    return t0_s + h_s * np.arange(n_steps + 1), np.array(rows, float).reshape(-1, len(recorded_columns()))


def run(params: UncertainLengthParameters | None = None,
        overrides: Mapping[str, Any] | Iterable[str] | None = None, stop_time_s: float | None = None,
        out_dir: Path | None = None, progress: Callable[[int, int], None] | None = None,
        keep_series: bool = True) -> UncertainLengthResult:
    """Simulate model (b) in-process.

    Args:
        params: already loaded scenario parameters (the scenario's ``load_params``); loaded when None.
        overrides: applied when ``params`` is None, e.g. ``{"sensing.mode": "force"}``.
        stop_time_s: end of the run (default ``simulation.stop_time_s``), a whole number of steps.
        out_dir: where to write ``results.csv`` (flushed as it goes) and ``summary.json``; no files when None.
        keep_series: False (with ``out_dir``): the rows go to ``results.csv`` only, the summary is computed from
            it read back in chunks and ``series`` holds only ``time`` (memory bounded whatever the run's length).

    Returns:
        Columns sampled at every grid point ``t0 + n h`` (n = 0..N), outputs of the blocks at that
        instant, and the summary (:func:`.metrics.scenario_summary` plus run keys).

    Raises:
        foundation.params.ParameterError: before any file is written, naming the key.
    """
    if params is None:
        from . import SCENARIO
        params = SCENARIO.load_params(overrides)
    elif overrides:
        raise ValueError("give either loaded params or overrides, not both")
    n_steps = step_count(params, stop_time_s)
    base = {**scenario_keys(params, "monolithic-reference"), "sample_time_s": params.run.sample_time_s}
    keep = keep_series or out_dir is None
    (time_s, data), wall = recorded_run(out_dir, recorded_columns(), base,
                                        lambda recorder: _simulate(params, n_steps, recorder, progress, keep))
    series = {"time": time_s, **({name: data[:, k] for k, name in enumerate(recorded_columns())} if keep else {})}
    summary = {**base, "status": "completed", "simulated_time_s": float(time_s[-1]), "wall_time_s": wall,
               "real_time_factor": float(time_s[-1] - time_s[0]) / wall if wall > 0 else None}
    chunks = column_chunks(series) if keep else read_csv_chunks(Path(out_dir) / "results.csv")
    summary.update(scenario_summary_chunks(params, chunks))
    if out_dir is not None:
        write_json_atomic(Path(out_dir) / "summary.json", summary)
    return UncertainLengthResult(time_s, series, summary)
