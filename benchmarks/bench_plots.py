"""What each figure of a circle run costs to draw and write, this tree against another git revision, in one process.

The figures are drawn from the same columns (one run's ``results.csv``, read once by this tree) by each tree's own
figure functions (``coopfmu.scenarios.circle.plots`` of this tree and of ``--against``'s, imported side by side,
``revision_trees.py``), alternated figure by figure ``--repeats`` times; the fastest of each is printed, with the
ratio. Then this tree's whole ``plot_circle_run`` (reading ``results.csv`` included), the fastest of the repeats.

Without ``--run`` it first co-simulates the circle (FMUs built into a temporary folder, no plots) for the columns.

    python benchmarks/bench_plots.py [--run RUN_DIR] [--against c07ff8c] [--repeats 5] [--controller proposed]
"""
from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

sys.path.insert(0, str(Path(__file__).resolve().parent))
from revision_trees import ROOT, describe_revision, export_revision, import_tree  # noqa: E402

from coopfmu.scenarios import get_scenario  # noqa: E402
from coopfmu.scenarios.circle import plots  # noqa: E402
from coopfmu.scenarios.circle.mechanics import member_columns  # noqa: E402

#: the figure functions of a tree's circle plots, in the order of CIRCLE_FIGURES (present in every tree since bf20c29)
FIGURES = ("plot_paths_yz", "plot_normal_force", "plot_position_error", "plot_joint_velocity")


def circle_run(tmp: Path, controller: str) -> Path:
    """A circle co-simulation's run folder (no plots), FMUs built into ``tmp``."""
    from coopfmu.cosim import run_cosim
    from fmus.build import build_all
    sc = get_scenario("circle")
    build_all(tmp / "fmus")
    run_cosim(sc, sc.load_params({"controller.variant": controller}), tmp / "run", tmp / "fmus", progress=False,
              plots=False)
    return tmp / "run"


def seconds(call: Callable[[], Any]) -> float:
    t0 = time.perf_counter()
    call()
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", type=Path, help="a circle run folder (results.csv) to draw; default: run one")
    parser.add_argument("--against", help="git revision whose figure functions to compare with")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--controller", default="proposed", choices=["baseline", "proposed"])
    args = parser.parse_args()
    params = get_scenario("circle").load_params()
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        run = args.run or circle_run(tmp, args.controller)
        series, stride = plots._read_results(run / "results.csv", params)
        series = member_columns(series)
        trees = {"this tree": plots}
        if args.against:
            old = import_tree(export_revision(args.against, tmp / "trees"), ["coopfmu.scenarios.circle.plots"])
            trees[describe_revision(args.against)] = old["coopfmu.scenarios.circle.plots"]
        best = {(tree, name): float("inf") for tree in trees for name in FIGURES}
        for k in range(args.repeats):
            for name, file_name in zip(FIGURES, plots.CIRCLE_FIGURES):
                for tree, module in trees.items():
                    out = tmp / "figures" / f"{k}_{tree.split()[0]}_{file_name}"
                    s = seconds(lambda: getattr(module, name)(series, params, out, "benchmark"))
                    best[tree, name] = min(best[tree, name], s)
        print(f"one figure of a circle run ({len(series['time'])} rows drawn), drawn and written "
              f"(fastest of {args.repeats} alternated) [s]:")
        print(f"  {'figure':24s}" + "".join(f"{tree:>22s}" for tree in trees) + ("   ratio" if args.against else ""))
        for name in (*FIGURES, "all four"):
            row = {tree: (sum(best[tree, f] for f in FIGURES) if name == "all four" else best[tree, name])
                   for tree in trees}
            ratio = f"  {row[list(trees)[1]] / row['this tree']:5.2f}x" if args.against else ""
            print(f"  {name:24s}" + "".join(f"{row[tree]:22.3f}" for tree in trees) + ratio)
        apart = tmp / "whole"  # not into --run's folder: its figures stay as they are
        apart.mkdir()
        shutil.copyfile(run / "results.csv", apart / "results.csv")
        whole = min(seconds(lambda: plots.plot_circle_run(apart, params)) for _ in range(args.repeats))
        print(f"this tree's plot_circle_run (reads results.csv, draws and writes the four): {whole:.3f} s")


if __name__ == "__main__":
    main()
