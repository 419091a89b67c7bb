"""``coopfmu sweep SCENARIO ...`` and the campaign part of ``coopfmu compare`` (registered by coopfmu.cli)."""
from __future__ import annotations

import argparse
import csv
import json
import math
from pathlib import Path
from typing import Any, Sequence

from master.options import folder_path, positive_int, positive_seconds

from .plan import CampaignError

SWEEP_HELP = "run a parameter sweep or Monte-Carlo campaign of a scenario on Dask"


def add_sweep_parser(sub: Any) -> argparse.ArgumentParser:
    p = sub.add_parser("sweep", help=SWEEP_HELP, description=SWEEP_HELP + " (see coopfmu.campaign)")
    p.add_argument("scenario", help="a registered scenario, e.g. circle or uncertain-length")
    p.add_argument("--param", action="append", default=[], metavar="NAME=V1,V2,...|NAME=LOW:HIGH",
                   help="a swept parameter: a parameter-file key (as for --set) or a scenario option such as "
                        "controller; a value list (full-factorial grid) or a LOW:HIGH range for --samples")
    p.add_argument("--samples", type=positive_int, default=None, metavar="N", help="random points drawn in the ranges")
    p.add_argument("--seed", type=int, default=None, metavar="S", help="seed of the random points (default 0)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a parameter fixed for every run (repeatable)")
    p.add_argument("--stop-time", type=positive_seconds, default=None, help="simulated time of every run [s]")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=positive_int, default=None, metavar="K",
                       help="worker processes of the local Dask cluster (default: the number of cores)")
    where.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="a running Dask scheduler, e.g. tcp://10.0.0.5:8786, instead of a local cluster")
    p.add_argument("--connect-timeout", type=positive_seconds, default=None, metavar="SECONDS",
                   help="how long to wait for --scheduler and its first worker (default 10 s)")
    p.add_argument("--resume", action="store_true", help="finish an interrupted campaign in --out")
    p.add_argument("--out", required=True, type=folder_path,
                   help="campaign folder (runs.csv, campaign.json, runs/, *.png): new or empty, or with --resume "
                        "the folder of an interrupted campaign")
    p.add_argument("--fmu-dir", default="build/fmus", help="where our FMUs are built (default build/fmus)")
    p.add_argument("--plot", default=None, metavar="FIGURE,...",
                   help="plot only these summary figures, and side by side in figures__vs__<param>.png")
    p.set_defaults(func=cmd_sweep)
    return p


def cmd_sweep(args: argparse.Namespace) -> int:
    from . import sweep

    result = sweep(args.scenario, args.param, out=Path(args.out), fixed=args.set, samples=args.samples,
                   seed=args.seed, stop_time_s=args.stop_time, workers=args.workers, scheduler=args.scheduler,
                   resume=args.resume, fmu_dir=Path(args.fmu_dir),
                   plot_figures=[f.strip() for f in args.plot.split(",")] if args.plot else None,
                   connect_timeout_s=args.connect_timeout)
    r = result.report
    print(json.dumps({"campaign": str(result.folder), "scenario": result.plan.scenario, "planned": r.planned,
                      "ok": r.ok, "failed": r.failed, "skipped_finished": r.skipped,
                      "wall_time_s": round(r.wall_time_s, 3), "fmu_extractions": r.fmu_extractions}))
    print(f"wrote {result.folder / 'runs.csv'} and {len(result.plots)} plots")
    return 1 if r.failed else 0


def compare_campaign(folder: Path, out: Path | None = None, print_table: bool = True) -> dict[str, Any]:
    """``coopfmu compare CAMPAIGN_DIR``: the runs of a campaign as one table (parameters, status and the
    scenario's figures), and the scenario's own comparison of its ``ok`` runs (``comparison.json``/``.png``
    in ``out``, default the campaign folder), each run labelled by its parameter values."""
    from coopfmu.compare import compare_runs

    from .store import RUNS_FILE, ok_rows, read_plan

    folder = Path(folder)
    plan = read_plan(folder)
    with open(folder / RUNS_FILE, encoding="utf-8", newline="") as f:
        rows = list(csv.DictReader(f))
    if print_table:
        print(format_runs_table(plan, rows))
    ok = ok_rows(rows)
    if not ok:
        raise CampaignError(f"{folder / RUNS_FILE}: no run finished ok, nothing to compare")
    labels = [", ".join(f"{c}={r[c]}" for c in plan.parameter_columns) for r in ok]
    return compare_runs([folder / r["run_dir"] for r in ok], Path(out) if out else folder, labels=labels,
                        print_table=print_table)


def format_runs_table(plan: Any, rows: Sequence[dict[str, str]]) -> str:
    cols = ["run_id", *plan.parameter_columns, "status", *plan.figure_names]
    cells = [[_short(r.get(c, "")) for c in cols] for r in rows]
    widths = [max(len(x) for x in [c, *(row[k] for row in cells)]) for k, c in enumerate(cols)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(cols, widths))]
    lines += ["  ".join(x.rjust(w) for x, w in zip(row, widths)) for row in cells]
    failed = [r for r in rows if r["status"] == "failed"]
    lines += [f"failed {r['run_id']}: {r['error']}" for r in failed]
    return "\n".join(lines)


def _short(text: str) -> str:
    try:
        v = float(text)
    except ValueError:
        return text
    return format(v, ".5g") if math.isfinite(v) and ("." in text or "e" in text.lower()) else text
