"""The single-rate circle export in every engine, wall time against our master's, measured in one run.

Exports ``coopfmu export-ssp circle --rate uniform`` (every component at the 1 ms base step; the FMUs are
built first) and co-simulates it, each engine in a process of its own, in alternating rounds (so that the load
of this shared machine falls on all engines alike):

* our master resolving feedthrough (``coopfmu run``), the semantics of OMSimulator;
* our master reading outputs after ``doStep`` (``--feedthrough delay``), the semantics of libcosim and ecos;
* OMSimulator (the program of ``tools/omsimulator``), ecos (``ecospy``), libcosim (``libcosimpy``).

Each engine's wall time is its own ``summary.json`` ``wall_time_s`` (from loading the system to the last row,
interpreter start not included), OMSimulator's the time of its process (loading, simulating, writing its CSV,
``omsimulator_wall_time_s``; converting that CSV to our columns is not counted); the ratio is against our
master of the same semantics. It prints every round and, per engine, the median.

    python benchmarks/bench_engines.py [--stop-time 13.005] [--rounds 2] [--gains nominal]
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from coopfmu.ecos_run import run_ecos
from coopfmu.libcosim_run import run_libcosim
from coopfmu.omsimulator_run import run_omsimulator, unpack_omsimulator
from coopfmu.scenarios import get_scenario
from fmus.build import build_all
from master import write_ssp

REPO = Path(__file__).resolve().parent.parent
#: engine -> our master of the same semantics, the one its ratio is taken against
SAME_SEMANTICS = {"master": "master", "master --feedthrough delay": "master --feedthrough delay",
                  "OMSimulator": "master", "ecos": "master --feedthrough delay",
                  "libcosim": "master --feedthrough delay"}


def _our_master(ssp: Path, out: Path, stop: float, feedthrough: str) -> float:
    proc = subprocess.run([sys.executable, "-m", "coopfmu", "run", str(ssp), "--out", str(out), "--stop-time",
                           repr(stop), "--feedthrough", feedthrough], capture_output=True, text=True,
                          encoding="utf-8", cwd=str(REPO))
    if proc.returncode != 0:
        raise RuntimeError(f"coopfmu run failed:\n{proc.stderr[-2000:]}")
    return json.loads((out / "summary.json").read_text(encoding="utf-8"))["wall_time_s"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--stop-time", type=float, default=13.005)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--gains", default="nominal", help="gain set (both hold the grasp with a 1 ms delay)")
    parser.add_argument("--omsimulator", default=None, help="OMSimulator executable (default: tools/omsimulator)")
    args = parser.parse_args()
    omsimulator = args.omsimulator or unpack_omsimulator(REPO / "tools" / "omsimulator" / "omsimulator-linux64.tar.xz")
    sc = get_scenario("circle")
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        build_all(work / "fmus")
        params = sc.load_params(["rate=uniform", f"gains={args.gains}"])
        ssp = write_ssp(work / "circle_uniform.ssp", sc.system(params, work / "fmus"))
        stop = args.stop_time
        engines = {
            "master": lambda out: _our_master(ssp, out, stop, "resolve"),
            "master --feedthrough delay": lambda out: _our_master(ssp, out, stop, "delay"),
            "OMSimulator": lambda out: run_omsimulator(ssp, out, stop, executable=omsimulator
                                                       ).summary["omsimulator_wall_time_s"],
            "ecos": lambda out: run_ecos(ssp, out, stop).summary["wall_time_s"],
            "libcosim": lambda out: run_libcosim(ssp, out, stop).summary["wall_time_s"],
        }
        print(f"circle, single-rate export (7 components at 1 ms), gains {args.gains}, {stop} s simulated")
        walls: dict[str, list[float]] = {name: [] for name in engines}
        for r in range(args.rounds):
            order = list(engines) if r % 2 == 0 else list(reversed(engines))
            for name in order:
                walls[name].append(engines[name](work / f"{name.replace(' ', '_')}_{r}"))
            print(f"round {r + 1}: " + "   ".join(f"{name} {walls[name][-1]:.2f} s" for name in engines))
        print("median over the rounds, and against our master of the same semantics:")
        for name in engines:
            wall = statistics.median(walls[name])
            ref = statistics.median(walls[SAME_SEMANTICS[name]])
            print(f"  {name:28s} {wall:7.2f} s   / {SAME_SEMANTICS[name]:28s} = {wall / ref:5.2f}")


if __name__ == "__main__":
    main()
