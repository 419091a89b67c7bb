"""Campaigns: parameter sweeps and Monte-Carlo studies of any registered scenario, run on Dask.

``coopfmu sweep SCENARIO --param NAME=V1,V2,... [--samples N --seed S, NAME=LOW:HIGH] --out DIR`` is
:func:`sweep`. The pieces, bottom up:

* :mod:`.plan` -- the runs (full-factorial grid x seeded random points), every value checked by the
  scenario's parameter loader before any run starts, and each run's stable id;
* :mod:`.store` -- the campaign folder: ``campaign.json``, the append-only ``runs.csv``, ``runs/<id>/``;
* :mod:`.execute` -- the Dask cluster or client and the runs in worker processes;
* :mod:`.plots` -- ``DIR/*.png``, each summary figure against each swept numeric parameter.

Example::

    sweep("circle", ["controller=baseline,proposed", "object.normal_stiffness_N_per_m=1e4,5e4"],
          out=Path("study"), stop_time_s=2.007, workers=2)
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from master.run_folder import FolderLock

from .execute import CampaignReport, dask_client, execute
from .plan import CampaignError, CampaignPlan, make_plan
from .plots import plot_campaign
from .store import RUNS_FILE, is_campaign, open_campaign, read_plan

__all__ = ["sweep", "SweepResult", "CampaignError", "CampaignPlan", "make_plan", "is_campaign", "read_plan",
           "CampaignReport", "dask_client", "execute", "plot_campaign"]


@dataclass
class SweepResult:
    folder: Path
    plan: CampaignPlan
    report: CampaignReport
    plots: list[Path]


def sweep(scenario: str, params: Sequence[str], *, out: Path, fixed: Sequence[str] = (),
          samples: int | None = None, seed: int | None = None, stop_time_s: float | None = None,
          workers: int | None = None, scheduler: str | None = None, resume: bool = False,
          fmu_dir: Path | None = None, progress: bool | None = None,
          plot_figures: Sequence[str] | None = None, connect_timeout_s: float | None = None) -> SweepResult:
    """Plan, check, run and plot a campaign of ``scenario`` into ``out`` (see :mod:`coopfmu.campaign`).

    Order: the plan is checked, then the cluster is reached, then the folder is opened, so that bad
    input or an unreachable scheduler fails before any run starts and before anything is written.

    Raises:
        CampaignError: bad input, an unreachable scheduler, a folder that holds another campaign or other files,
            a ``runs.csv`` row that is not the plan's (``resume``).
        master.OutputFolderError: another sweep is writing into ``out``.
        foundation.params.ParameterError: an unknown scenario.
    """
    from coopfmu.cosim import DEFAULT_FMU_DIR, ensure_fmus
    from coopfmu.scenarios import get_scenario

    sc = get_scenario(scenario)
    plan = make_plan(sc, params, fixed=fixed, samples=samples, seed=seed, stop_time_s=stop_time_s)
    unknown = [f for f in plot_figures or () if f not in plan.figure_names]
    if unknown:
        raise CampaignError(f"--plot {','.join(unknown)}: not figures of scenario {sc.name!r} "
                            f"(its figures: {', '.join(plan.figure_names)})")
    fmu_dir = Path(fmu_dir) if fmu_dir is not None else DEFAULT_FMU_DIR
    timeout = {} if connect_timeout_s is None else {"connect_timeout_s": connect_timeout_s}
    folder = Path(out)
    with dask_client(workers=workers, scheduler=scheduler, **timeout) as client, FolderLock(folder, "campaign"):
        table = open_campaign(folder, plan, resume=resume)
        ensure_fmus(fmu_dir)  # built once here, so that no two workers build them at the same time
        report = execute(plan, table, client, folder, fmu_dir.resolve(), progress=progress)
        plots = plot_campaign(folder, plan, table.rows, plot_figures)
    return SweepResult(folder, plan, report, plots)
