"""Co-simulate any registered scenario (:mod:`coopfmu.scenarios`): check its parameters, build its FMUs if
stale, write its SSP, run the generic master, add the scenario's figures to the master's summary and draw
its plots -- all in one run folder (:class:`master.RunFolder`: new or empty, or a previous run's with
``overwrite``; locked while the run writes).

One failure path for every scenario: every ``summary.json`` the master writes carries the scenario's keys
(``scenario``, ``kind``, its variant options, the FMU build time), also that of a run that failed or was
interrupted, whose ``results.csv`` keeps every completed step.

Example::

    from coopfmu.cosim import run_cosim
    from coopfmu.scenarios import get_scenario
    sc = get_scenario("circle")
    result = run_cosim(sc, sc.load_params(["controller=baseline"]), Path("runs/baseline"))
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Protocol

from master import RunFolder, RunResult, run_system, write_ssp

from .scenarios import Scenario

DEFAULT_FMU_DIR = Path("build/fmus")


class RunPlotter(Protocol):
    """What draws a run's figures instead of ``Scenario.plot_run`` in this process (the CLI's plot workers,
    :class:`coopfmu.plot_workers.Plotter`): the same files."""

    #: for the summary's ``plots_drawn_by``, e.g. ``"2 worker processes"``
    drawn_by: str

    def draw(self, run_dir: Path, params: Mapping[str, Any]) -> list[Path]: ...


def ensure_fmus(fmu_dir: Path = DEFAULT_FMU_DIR,
                models: Iterable[str] | None = None) -> dict[str, tuple[Path, bool]]:
    """Build the FMUs (all, or those named in ``models``) that are missing or older than the sources,
    as ``coopfmu build`` does."""
    from fmus.build import BLOCKS, build_all
    wanted = None if models is None else set(models)
    return build_all(Path(fmu_dir), blocks=[b for b in BLOCKS if wanted is None or b.model_name in wanted])


def run_cosim(sc: Scenario, params: Mapping[str, Any], out_dir: Path | RunFolder, fmu_dir: Path = DEFAULT_FMU_DIR,
              stop_time_s: float | None = None, algorithm: str | None = None,
              progress: bool | Callable | None = None, real_time: bool | float = False,
              plots: bool = True, overwrite: bool = False, keep_columns: bool = False,
              plotter: RunPlotter | None = None) -> RunResult:
    """Co-simulate scenario ``sc`` with ``params``; write ``<sc.ssp_file>``, ``results.csv``,
    ``summary.json`` (master figures, the scenario's keys and figures) and the plots into ``out_dir``
    (a folder path, claimed here -- ``overwrite`` replaces a previous run's files -- or a claimed
    :class:`~master.RunFolder`).

    ``algorithm`` None runs the SSP's ``cf:Algorithm`` (the scenario's ``cosimulation.algorithm``).
    The scenario's figures and plots are computed from ``results.csv`` read back in chunks (plots: a bounded,
    evenly spaced read), so the memory a run takes does not grow with its stop time; ``keep_columns`` also
    keeps every column in memory for :attr:`RunResult.columns` (they grow with the stop time).
    ``plotter`` draws the plots instead of ``sc.plot_run`` in this process (the same files; the summary then says
    ``plots_drawn_by`` and ``plots_wall_time_s``, the wait for them after the summary was written).
    Parameters and the stop time are checked before anything is built or run.

    Raises:
        foundation.params.ParameterError: before time zero, naming the key.
        master.SystemCheckError: the master's checks before time zero (more steps than it runs: naming
            ``--stop-time``).
        master.OutputFolderError: ``out_dir`` is not new, empty, or (with ``overwrite``) a previous run's.
        master.MasterError: the run failed; its files are kept, the summary with the scenario's keys.
    """
    sc.check_run(params, stop_time_s)
    folder = out_dir if isinstance(out_dir, RunFolder) else RunFolder.claim(out_dir, overwrite=overwrite)
    try:
        t_build = time.perf_counter()
        ensure_fmus(Path(fmu_dir), sc.fmu_models)
        keys = {**sc.run_keys(params, "co-simulation"), "fmu_build_wall_time_s": time.perf_counter() - t_build}
        t_ssp = time.perf_counter()
        ssp = write_ssp(folder.file(sc.ssp_file), sc.system(params, Path(fmu_dir), stop_time_s))
        keys["ssp_write_wall_time_s"] = time.perf_counter() - t_ssp  # with fmu_build and init: the start-up
        result = run_system(ssp, folder, stop_time=sc.stop_time_s(params, stop_time_s), algorithm=algorithm,
                            progress=progress, real_time=real_time, summary_keys=keys, keep_columns=keep_columns)
        result.summary.update(sc.summarize_file(params, folder.path / "results.csv"))
        result.summary["figures"] = sc.figures(result.summary)
        result.write_summary()
        if plots:
            t_plots = time.perf_counter()
            paths = sc.plot_run(folder.path, params) if plotter is None else plotter.draw(folder.path, params)
            result.summary["plots"] = [p.name for p in paths]
            if plotter is not None:
                result.summary.update(plots_drawn_by=plotter.drawn_by,
                                      plots_wall_time_s=time.perf_counter() - t_plots)
            folder.record_new_files()
            result.write_summary()
        return result
    finally:
        if folder is not out_dir:
            folder.release()
