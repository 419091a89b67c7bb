"""Campaign throughput with 1 and 2 worker processes, and the campaign's per-run overhead, in one run.

The same grid (both controllers x ``--stiffnesses`` contact stiffnesses, ``--stop-time`` each) is run

* bare: ``run_cosim`` of each run one after the other in this process, after one warm-up run (so
  imports and the first unpacking are not counted), without per-run plots, as the campaign runs them;
* as a campaign on a ``LocalCluster`` of 1 worker, then of 2 workers (each run in a worker process, its
  row appended to ``runs.csv``), after one warm-up run in every worker (the same warm-up as the bare runs
  have); the cluster's start-up and the warm-up are reported apart, the campaign's time runs from the first
  submission to the last row.

Printed: the throughput ratio (runs/s with 2 workers over runs/s with 1; goal >= 1.7 on 2 cores) and the
per-run overhead of the 1-worker campaign over the bare runs (goal <= 10 %); and, because a shared machine's
load drifts between those phases, the same overhead measured run by run, alternated: bare, bare with the FMU
cache a worker keeps (``master.fmu_cache``: every FMU unpacked once), and in a warmed-up worker; and, free of
that drift too, the 1-worker campaign's time per run split into the time inside the run (the worker's own
``wall_time_s`` in runs.csv) and the time around it.

    python benchmarks/bench_campaign.py [--stop-time 2.007] [--stiffnesses 1e4 2e4 4e4 8e4]
"""
from __future__ import annotations

import argparse
import contextlib
import csv
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from coopfmu.campaign.execute import dask_client, execute, run_in_worker  # noqa: E402
from coopfmu.campaign.plan import make_plan  # noqa: E402
from coopfmu.campaign.store import open_campaign  # noqa: E402
from coopfmu.cosim import ensure_fmus, run_cosim  # noqa: E402
from coopfmu.scenarios import get_scenario  # noqa: E402
from master.fmu_cache import ExtractedFmuCache, reusing  # noqa: E402


def _warm_up(client, plan, fmu_dir: Path, folder: Path) -> None:
    """One run in every worker before the campaign is timed, as the bare runs have one in this process before
    they are timed: the worker's imports, its first load of the FMUs' modules and its first unpacking."""
    workers = list(client.scheduler_info()["workers"])
    futures = [client.submit(run_in_worker, plan.scenario, plan.overrides(plan.runs[0]), str(folder / f"w{k}"),
                             str(fmu_dir), plan.stop_time_s, workers=[address], pure=False)
               for k, address in enumerate(workers)]
    for future in futures:
        out = future.result()
        assert out["status"] == "ok", out


def _campaign(plan, fmu_dir: Path, workers: int, folder: Path) -> tuple[float, float, int, float]:
    """(cluster start-up and warm-up s, campaign wall s, ok runs, s spent inside the runs: the workers' own
    ``wall_time_s`` of each, summed)."""
    t0 = time.perf_counter()
    with dask_client(workers=workers) as client:
        _warm_up(client, plan, fmu_dir, folder.with_name(folder.name + "_warmup"))
        startup = time.perf_counter() - t0
        table = open_campaign(folder, plan, resume=False)
        report = execute(plan, table, client, folder, fmu_dir, progress=False)
    with open(table.path, encoding="utf-8", newline="") as f:
        inside = sum(float(row["wall_time_s"]) for row in csv.DictReader(f))
    return startup, report.wall_time_s, report.ok, inside


def _paired(sc, plan, fmu_dir: Path, folder: Path) -> dict[str, float]:
    """Each run three ways, one after the other, the order turning each run (a shared machine's load drifts):
    bare in this process, bare with an FMU cache as a worker keeps, and submitted to a warmed-up 1-worker
    cluster (the task's whole round trip).  Seconds summed per way."""
    total = {"bare": 0.0, "cached": 0.0, "worker": 0.0}
    cache = ExtractedFmuCache(folder / "fmu_cache")

    def bare(run, tag: str, with_cache: bool) -> None:
        with reusing(cache) if with_cache else contextlib.nullcontext():
            run_cosim(sc, sc.load_params(plan.overrides(run)), folder / tag / run.run_id, fmu_dir=fmu_dir,
                      stop_time_s=plan.stop_time_s, progress=False, plots=False)

    with dask_client(workers=1) as client:
        _warm_up(client, plan, fmu_dir, folder / "warmup")
        bare(plan.runs[0], "warmup_cached", True)
        ways = {"bare": lambda run: bare(run, "bare", False), "cached": lambda run: bare(run, "cached", True),
                "worker": lambda run: client.submit(run_in_worker, plan.scenario, plan.overrides(run),
                                                    str(folder / "worker" / run.run_id), str(fmu_dir),
                                                    plan.stop_time_s, pure=False).result()}
        names = list(ways)
        for k, run in enumerate(plan.runs):
            for name in names[k % 3:] + names[:k % 3]:
                t0 = time.perf_counter()
                ways[name](run)
                total[name] += time.perf_counter() - t0
    return total


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--stop-time", type=float, default=2.007)
    parser.add_argument("--stiffnesses", nargs="+", default=["1e4", "2e4", "4e4", "8e4"])
    args = parser.parse_args()

    sc = get_scenario("circle")
    plan = make_plan(sc, ["controller=baseline,proposed",
                          "object.normal_stiffness_N_per_m=" + ",".join(args.stiffnesses)],
                     stop_time_s=args.stop_time)
    n = len(plan.runs)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        fmu_dir = (tmp / "fmus").resolve()
        ensure_fmus(fmu_dir)
        run_cosim(sc, sc.load_params(plan.overrides(plan.runs[0])), tmp / "warmup", fmu_dir=fmu_dir,
                  stop_time_s=plan.stop_time_s, progress=False, plots=False)
        t0 = time.perf_counter()
        for k, run in enumerate(plan.runs):
            run_cosim(sc, sc.load_params(plan.overrides(run)), tmp / "bare" / run.run_id, fmu_dir=fmu_dir,
                      stop_time_s=plan.stop_time_s, progress=False, plots=False)
        bare = time.perf_counter() - t0
        paired = _paired(sc, plan, fmu_dir, tmp / "paired")
        start1, wall1, ok1, inside1 = _campaign(plan, fmu_dir, 1, tmp / "c1")
        start2, wall2, ok2, _ = _campaign(plan, fmu_dir, 2, tmp / "c2")
    assert ok1 == ok2 == n, (ok1, ok2, n)
    print(f"grid: {n} circle runs of {args.stop_time} s (both controllers x k_n {args.stiffnesses}); "
          f"{os.cpu_count()} cores")
    print(f"bare runs in one process:   {bare:7.2f} s  ({bare / n:.3f} s per run)")
    print(f"campaign, 1 worker:         {wall1:7.2f} s  ({wall1 / n:.3f} s per run; cluster start-up and warm-up {start1:.2f} s)")
    print(f"campaign, 2 workers:        {wall2:7.2f} s  ({wall2 / n:.3f} s per run; cluster start-up and warm-up {start2:.2f} s)")
    print(f"throughput 2 vs 1 workers:  {wall1 / wall2:.2f} x   (goal >= 1.7)")
    print(f"per-run overhead, 1 worker: {100 * (wall1 / bare - 1):+.1f} %  (goal <= 10 %)")
    print(f"  of the 1-worker campaign's {wall1 / n:.3f} s per run, {inside1 / n:.3f} s inside the run (the worker's own "
          f"timing) and {1e3 * (wall1 - inside1) / n:.1f} ms around it (result back, row written, next run submitted): "
          f"{100 * (wall1 / inside1 - 1):+.1f} % over the run itself, measured in the same campaign")
    print(f"paired, run by run (alternated; 1 warmed-up worker): bare {paired['bare'] / n:.3f} s, bare with the "
          f"worker's FMU cache {paired['cached'] / n:.3f} s, in the worker {paired['worker'] / n:.3f} s per run: "
          f"overhead {100 * (paired['worker'] / paired['bare'] - 1):+.1f} % over bare, "
          f"{100 * (paired['worker'] / paired['cached'] - 1):+.1f} % over bare with the cache")


if __name__ == "__main__":
    main()
