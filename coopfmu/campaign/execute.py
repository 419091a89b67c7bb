"""Running a campaign's runs on Dask (``dask.distributed``) and recording each as it finishes.

* The default cluster is a ``LocalCluster`` of K worker *processes* with one thread each (pythonfmu FMUs
  share one interpreter per process, so two runs must never share a process at the same time); K is the
  number of cores. ``--scheduler ADDRESS`` connects to a running scheduler instead, with a bounded wait.
* Each run is one task (``retries=0``). It builds its own FMU instances in the worker and writes its own
  folder ``runs/<run_id>/`` like a single ``coopfmu run``; a worker keeps the unpacked FMUs between its
  runs (:mod:`master.fmu_cache`, under the worker's local directory, which Dask removes with the worker).
* A run that raises is a ``failed`` row with the error. A worker process that dies (a crash inside an
  FMU) is replaced by its nanny and its run is a ``failed`` row too: the local cluster is made with
  ``distributed.scheduler.allowed-failures = 0``, so the scheduler does not hand the run to another
  worker, and the client sees ``KilledWorker``. (A scheduler you start yourself decides this with its
  own configuration, e.g. ``DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES=0`` in its environment.) The
  client keeps only as many runs in flight as the cluster has threads, so no run waits on a worker and
  dies with it for another run's crash.

Remote workers need the same installation of coopfmu and the FMUs at the same ``--fmu-dir`` path.
"""
from __future__ import annotations

import collections
import contextlib
import logging
import math
import os
import shutil
import tempfile
import time
import uuid
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping

from master.fmu_cache import ExtractedFmuCache, reusing

from .plan import CampaignError, CampaignPlan, RunSpec
from .store import RUNS_DIR, RunsTable

CONNECT_TIMEOUT_S = 10.0
# allowed-failures 0: a run whose worker died is failed at once, not handed to the next worker (where it
# could kill that one too); profile off: the worker's statistical profiler walks every thread's stack every
# 10 ms under the GIL, time a run's Python code (all of it: models, adapters, master) waits for
LOCAL_CLUSTER_CONFIG = {"distributed.scheduler.allowed-failures": 0, "distributed.worker.profile.enabled": False}

_worker_cache: ExtractedFmuCache | None = None


def _fmu_cache() -> ExtractedFmuCache:
    """This worker process's cache of unpacked FMUs (made on its first run)."""
    global _worker_cache
    if _worker_cache is None:
        from distributed import get_worker

        try:
            parent: str | None = get_worker().local_directory
        except ValueError:  # called outside a Dask worker (a direct call): the system's temporary folder
            parent = None
        # a new folder for every cache: a binary loaded from a folder stays loaded under that name
        _worker_cache = ExtractedFmuCache(Path(tempfile.mkdtemp(prefix="coopfmu-fmus-", dir=parent)))
    return _worker_cache


def run_in_worker(scenario_name: str, overrides: Mapping[str, Any], run_dir: str, fmu_dir: str,
                  stop_time_s: float | None) -> dict[str, Any]:
    """One run of a campaign, in a worker: ``{"status", "error", "figures", "wall_time_s", "fmu_extractions"}``.

    Every exception of the run becomes a ``failed`` result with its type and message (the run's folder
    keeps what the master wrote before the failure).
    """
    from coopfmu.cosim import run_cosim
    from coopfmu.scenarios import get_scenario

    wall0 = time.perf_counter()
    cache = _fmu_cache()
    extractions0 = cache.extractions
    out: dict[str, Any] = {"status": "failed", "error": None, "figures": {}}
    try:
        scenario = get_scenario(scenario_name)
        params = scenario.load_params(dict(overrides))
        with reusing(cache):
            # overwrite: a run without a row in runs.csv may have left a partial folder (an interrupted campaign)
            result = run_cosim(scenario, params, Path(run_dir), fmu_dir=Path(fmu_dir), stop_time_s=stop_time_s,
                               progress=False, plots=False, overwrite=True)
        status = result.summary.get("status")
        if status != "completed":
            raise RuntimeError(f"run ended with status {status!r}: {result.summary.get('error')}")
        out.update(status="ok", figures=dict(scenario.figures(result.summary)))
    except Exception as exc:  # the run's failure is data: the campaign goes on with the other runs
        out["error"] = f"{type(exc).__name__}: {exc}"
    out["wall_time_s"] = time.perf_counter() - wall0
    out["fmu_extractions"] = cache.extractions - extractions0
    if out["status"] != "ok":
        _forget_fmu_cache()
    return out


def _forget_fmu_cache() -> None:
    """Drop this worker's unpacked FMUs after a failed run.

    A failed run may have ended with fmi2Fatal, which FMI 2.0 (section 2.1.3) defines as corrupting *all*
    instances of that FMU: the loaded binary must not be used again, and the next run would load the
    same binary from the same folder. A fresh folder is a fresh load.
    """
    global _worker_cache
    if _worker_cache is not None:
        _worker_cache.close()
        shutil.rmtree(_worker_cache.root, ignore_errors=True)  # unlinked files stay mapped where loaded
        _worker_cache = None


def _probe_scheduler(scheduler: str, timeout_s: float) -> None:
    """Fail once and at once for an address Dask cannot use or a TCP port nobody listens on: ``Client()`` would
    retry a refused port for the whole timeout, and one that failed on a bad address hangs in its ``__del__``."""
    import socket

    from distributed.comm import parse_address, parse_host_port
    from distributed.comm.registry import backends

    try:
        scheme, location = parse_address(scheduler)
    except ValueError as exc:
        raise CampaignError(f"--scheduler {scheduler}: not a Dask address ({exc})") from None
    if scheme not in backends:
        raise CampaignError(f"--scheduler {scheduler}: unknown protocol {scheme!r} (Dask knows "
                            f"{', '.join(sorted(backends))}); e.g. tcp://10.0.0.5:8786")
    if scheme not in ("tcp", "tls"):
        return
    try:
        host, port = parse_host_port(location, default_port=8786)
        socket.create_connection((host, port), timeout=timeout_s).close()
    except (OSError, ValueError, TypeError) as exc:
        raise CampaignError(f"--scheduler {scheduler}: no Dask scheduler reachable ({type(exc).__name__}: "
                            f"{exc})") from None


@contextlib.contextmanager
def dask_client(workers: int | None = None, scheduler: str | None = None,
                connect_timeout_s: float = CONNECT_TIMEOUT_S) -> Iterator[Any]:
    """A ``distributed.Client``: to ``scheduler`` when given, else to a new ``LocalCluster`` of ``workers``
    processes (default: the number of cores), closed on exit.

    Raises:
        CampaignError: the scheduler is not reachable, or has no worker, within ``connect_timeout_s``;
        ``workers`` < 1.
    """
    import dask
    from distributed import Client, LocalCluster

    if not (isinstance(connect_timeout_s, (int, float)) and math.isfinite(connect_timeout_s) and connect_timeout_s > 0):
        raise CampaignError(f"--connect-timeout {connect_timeout_s!r}: expected a number of seconds > 0")
    if scheduler is not None:
        _probe_scheduler(scheduler, connect_timeout_s)
        try:
            client = Client(scheduler, timeout=connect_timeout_s, set_as_default=False)
        except Exception as exc:  # OSError / TimeoutError
            raise CampaignError(f"--scheduler {scheduler}: no Dask scheduler reachable within "
                                f"{connect_timeout_s:g} s ({type(exc).__name__}: {exc})") from None
        try:
            try:
                client.wait_for_workers(1, timeout=connect_timeout_s)
            except Exception:
                raise CampaignError(f"--scheduler {scheduler}: the scheduler has no worker after "
                                    f"{connect_timeout_s:g} s (start one with: dask worker {scheduler})") from None
            yield client
        finally:
            client.close()
        return
    n = workers if workers is not None else (os.cpu_count() or 1)
    if n < 1:
        raise CampaignError(f"--workers {n}: expected at least 1 worker process")
    with dask.config.set(LOCAL_CLUSTER_CONFIG), warnings.catch_warnings():
        # the scheduler's HTTP server falls back to a free port when 8787 is taken: nothing to warn about
        warnings.filterwarnings("ignore", message="Port .* is already in use")
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                               silence_logs=logging.ERROR)
    try:
        with Client(cluster, set_as_default=False) as client:
            yield client
    finally:
        cluster.close()


@dataclass
class CampaignReport:
    """What :func:`execute` did: run counts and the FMU unpackings the workers needed."""

    planned: int
    skipped: int = 0   # finished in an earlier, interrupted campaign (--resume)
    ok: int = 0
    failed: int = 0
    fmu_extractions: int = 0
    wall_time_s: float = 0.0


def run_dir(folder: Path, run: RunSpec) -> Path:
    return Path(folder) / RUNS_DIR / run.run_id


def _row(plan: CampaignPlan, run: RunSpec, folder: Path, out: Mapping[str, Any]) -> dict[str, Any]:
    figures = dict(out.get("figures") or {})
    status, error = out["status"], out.get("error")
    unknown = sorted(set(figures) - set(plan.figure_names))
    if status == "ok" and unknown:
        status, error = "failed", f"the scenario returned figures {unknown} that are not in the plan's columns"
    return {"run_id": run.run_id, "status": status, "error": error, **run.values,
            **({k: figures.get(k) for k in plan.figure_names} if status == "ok" else {}),
            "wall_time_s": out.get("wall_time_s"),
            "run_dir": os.path.relpath(run_dir(folder, run), folder)}


def _lost_worker(exc: BaseException) -> str:
    return (f"{type(exc).__name__}: the worker process running it died (a crash in an FMU or the machine "
            f"ran out of memory); Dask replaced the worker: {exc}")


def _outcome_of(future: Any, table: RunsTable) -> dict[str, Any]:
    """What a finished task says of its run: its result, or a failed run for a dead worker or an error.

    Raises:
        CampaignError: the scheduler went away (the task was cancelled).
    """
    from distributed.comm.core import CommClosedError
    from distributed.scheduler import KilledWorker

    try:
        return dict(future.result())
    except (KilledWorker, CommClosedError) as exc:
        return {"status": "failed", "error": _lost_worker(exc)}
    except Exception as exc:
        if type(exc).__name__ == "CancelledError":
            raise CampaignError(f"the Dask scheduler went away; {table.path} keeps the "
                                f"{len(table.finished_ids)} finished runs: finish with --resume") from exc
        return {"status": "failed", "error": f"{type(exc).__name__}: {exc}"}
    finally:
        future.release()


def execute(plan: CampaignPlan, table: RunsTable, client: Any, folder: Path, fmu_dir: Path,
            progress: bool | None = None,
            run_fn: Callable[..., Mapping[str, Any]] = run_in_worker) -> CampaignReport:
    """Run every run of ``plan`` that ``table`` has no row for, appending a row as each finishes.

    Args:
        progress: tqdm bar with finished/failed counts and ETA; ``None`` = only on a terminal.
        run_fn: the task run in the worker (``run_in_worker``; tests substitute one that kills its worker).

    Raises:
        CampaignError: the client lost the scheduler; the rows written so far are kept (``--resume``).
    """
    from distributed import as_completed
    from tqdm import tqdm

    folder = Path(folder)
    done = table.finished_ids
    pending = [r for r in plan.runs if r.run_id not in done]
    report = CampaignReport(planned=len(plan.runs), skipped=len(plan.runs) - len(pending))
    wall0 = time.perf_counter()
    tag = uuid.uuid4().hex[:8]  # a resumed campaign on a long-lived scheduler gets fresh task keys
    queue = collections.deque(pending)
    futures: dict[Any, RunSpec] = {}
    completed = as_completed(loop=client.loop)

    def submit_while_a_thread_is_free() -> None:
        # Only as many runs in flight as the cluster has threads: a run assigned to a worker waits there,
        # and would be lost (KilledWorker) with a worker that dies running another run.
        slots = max(1, sum(client.nthreads().values()))
        while queue and len(futures) < slots:
            r = queue.popleft()
            f = client.submit(run_fn, plan.scenario, plan.overrides(r), str(run_dir(folder, r)), str(fmu_dir),
                              plan.stop_time_s, key=f"coopfmu-run-{r.run_id}-{tag}", retries=0)
            futures[f] = r
            completed.add(f)

    bar = tqdm(total=len(plan.runs), initial=report.skipped, unit="run", desc=f"sweep {plan.scenario}",
               disable=False if progress else (None if progress is None else True), dynamic_ncols=True)
    try:
        submit_while_a_thread_is_free()
        for future in completed:
            run = futures.pop(future)
            submit_while_a_thread_is_free()  # the next run starts while this one's result is fetched and written
            out = _outcome_of(future, table)
            row = _row(plan, run, folder, out)
            table.append(row)
            report.fmu_extractions += int(out.get("fmu_extractions") or 0)
            if row["status"] == "ok":
                report.ok += 1
            else:
                report.failed += 1
            bar.set_postfix_str(f"ok {report.ok}, failed {report.failed}", refresh=False)
            bar.update(1)
    finally:
        bar.close()
        for future in futures:
            future.cancel()
    report.wall_time_s = time.perf_counter() - wall0
    return report
