"""The circle task co-simulated: build the FMUs if stale, export the SSP, run the generic master, add the
scenario's figures to the master's summary and draw the plots.

Coupling (measured, spec §8.5; see ``benchmarks/bench_cosim.py``): the plants and the object/contact FMU
exchange every ``cosimulation.plant_contact_step_s`` = 1 ms while controllers and observers run at 9 ms.
The contact FMU moves the tool tips linearly from their state at the start of its step, so it must
receive start-of-step values: the scenario runs the master's ``jacobi`` algorithm, in which every
component steps from the consistent values at t_k (the master still resolves direct feedthrough at each
communication point, so the controller's command reaches the plant without delay). With Gauss-Seidel the
contact would receive the plants' end-of-step state and extrapolate it one step ahead.
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Callable, Mapping

from master.run import RunResult, run_system

from .circle_metrics import circle_summary
from .circle_system import export_circle_ssp

DEFAULT_FMU_DIR = Path("build/fmus")


def ensure_fmus(fmu_dir: Path = DEFAULT_FMU_DIR) -> dict[str, tuple[Path, bool]]:
    """Build the FMUs that are missing or older than the sources (``coopfmu build``)."""
    from fmus.build import build_all
    return build_all(fmu_dir)


def run_circle_cosim(params: Mapping[str, Any], out_dir: Path, fmu_dir: Path = DEFAULT_FMU_DIR,
                     stop_time_s: float | None = None, algorithm: str | None = None,
                     progress: bool | Callable | None = None, real_time: bool | float = False,
                     plots: bool = True) -> RunResult:
    """Co-simulate the circle task with ``params``; write ``circle.ssp``, ``results.csv``, ``summary.json``
    and the plots into ``out_dir``.

    The reachability of the whole circle is checked before time zero. On failure the master's files
    (valid CSV up to the last completed step, summary with the status) are kept and the error re-raised.
    """
    from controller.trajectory import CircleTask

    out_dir = Path(out_dir)
    stop = float(stop_time_s if stop_time_s is not None else params["cell"]["stop_time_s"])
    h = float(params["cell"]["sample_time_s"])
    CircleTask(params).check_reachable([k * h for k in range(round(stop / h) + 1)])
    t_build = time.perf_counter()
    ensure_fmus(Path(fmu_dir))
    build_wall = time.perf_counter() - t_build
    out_dir.mkdir(parents=True, exist_ok=True)
    ssp = export_circle_ssp(params, out_dir / "circle.ssp", Path(fmu_dir))
    algorithm = algorithm or params["cosimulation"]["algorithm"]
    result = run_system(ssp, out_dir, stop_time=stop, algorithm=algorithm, progress=progress,
                        real_time=real_time)
    summary = result.summary
    summary.update({"scenario": "circle", "kind": "co-simulation", "controller": params["controller"]["variant"],
                    "plant_contact_step_s": float(params["cosimulation"]["plant_contact_step_s"]),
                    "fmu_build_wall_time_s": build_wall})
    summary.update(circle_summary(params, result.columns))
    result.write_summary()
    if plots:
        from .plots import plot_circle_run
        summary["plots"] = [p.name for p in plot_circle_run(out_dir, params)]
        result.write_summary()
    return result
