"""Co-simulate any registered scenario (:mod:`coopfmu.scenarios`): build its FMUs if stale, check its
parameters, write its SSP, run the generic master, add the scenario's keys and figures to the master's
summary and draw its plots.

One failure path for every scenario: when the master fails or is interrupted, the master's files are kept
(a valid ``results.csv`` up to the last completed step, ``summary.json`` with the status) and the
scenario's keys are added to that summary before the error is re-raised.

Example::

    from coopfmu.cosim import run_cosim
    from coopfmu.scenarios import get_scenario
    sc = get_scenario("circle")
    result = run_cosim(sc, sc.load_params(["controller=baseline"]), Path("runs/baseline"))
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

from master import MasterError, RunResult, run_system, write_ssp

from .scenarios import Scenario

DEFAULT_FMU_DIR = Path("build/fmus")


def ensure_fmus(fmu_dir: Path = DEFAULT_FMU_DIR,
                models: Iterable[str] | None = None) -> dict[str, tuple[Path, bool]]:
    """Build the FMUs (all, or those named in ``models``) that are missing or older than the sources,
    as ``coopfmu build`` does."""
    from fmus.build import BLOCKS, build_all
    wanted = None if models is None else set(models)
    return build_all(Path(fmu_dir), blocks=[b for b in BLOCKS if wanted is None or b.model_name in wanted])


def run_cosim(sc: Scenario, params: Mapping[str, Any], out_dir: Path, fmu_dir: Path = DEFAULT_FMU_DIR,
              stop_time_s: float | None = None, algorithm: str | None = None,
              progress: bool | Callable | None = None, real_time: bool | float = False,
              plots: bool = True) -> RunResult:
    """Co-simulate scenario ``sc`` with ``params``; write ``<sc.ssp_file>``, ``results.csv``,
    ``summary.json`` (master figures, the scenario's keys and figures) and the plots into ``out_dir``.

    ``algorithm`` None runs the SSP's ``cf:Algorithm`` (the scenario's ``cosimulation.algorithm``).
    Parameters and the stop time are checked before anything is built or run.

    Raises:
        foundation.params.ParameterError: before time zero, naming the key.
        master.MasterError: the run failed; its files are kept with the scenario keys in the summary.
    """
    out_dir = Path(out_dir)
    sc.check_run(params, stop_time_s)
    t_build = time.perf_counter()
    ensure_fmus(Path(fmu_dir), sc.fmu_models)
    keys = {**sc.run_keys(params, "co-simulation"), "fmu_build_wall_time_s": time.perf_counter() - t_build}
    out_dir.mkdir(parents=True, exist_ok=True)
    ssp = write_ssp(out_dir / sc.ssp_file, sc.system(params, Path(fmu_dir), stop_time_s))
    try:
        result = run_system(ssp, out_dir, stop_time=sc.stop_time_s(params, stop_time_s), algorithm=algorithm,
                            progress=progress, real_time=real_time)
    except MasterError as exc:
        partial = getattr(exc, "result", None)
        if partial is not None and partial.out_dir is not None:
            partial.summary.update(keys)
            partial.write_summary()
        raise
    result.summary.update(keys)
    result.summary.update(sc.summarize(params, result.columns))
    result.summary["figures"] = sc.figures(result.summary)
    result.write_summary()
    if plots:
        result.summary["plots"] = [p.name for p in sc.plot_run(out_dir, params, result.columns)]
        result.write_summary()
    return result
