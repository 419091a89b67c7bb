"""Our master against libcosim on the same exported circle SSP, measured in one run.

For each export (the seven-component system and the container export, ``--mechanics container``) it runs
our master with ``--feedthrough delay`` (libcosim's semantics, the same numbers to 1e-9) and libcosim on the
same archive, and prints the wall times and their ratio. Each engine's own wall time is measured around
its run (libcosim's inside its child process, without the interpreter start); the FMUs are built first.

    python benchmarks/bench_libcosim.py [--stop-time 13.005] [--gains robust] [--mechanics separate container]
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from coopfmu.libcosim_run import run_libcosim
from coopfmu.scenarios import get_scenario
from fmus.build import build_all
from master import run_system, write_ssp


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--stop-time", type=float, default=13.005)
    parser.add_argument("--gains", default="robust", help="gain set (robust: stable under delayed feedthrough)")
    parser.add_argument("--mechanics", nargs="+", default=["separate", "container"], choices=["separate", "container"])
    args = parser.parse_args()
    sc = get_scenario("circle")
    with tempfile.TemporaryDirectory() as tmp:
        fmu_dir = Path(tmp) / "fmus"
        build_all(fmu_dir)
        print(f"circle, gains {args.gains}, {args.stop_time} s simulated")
        for mechanics in args.mechanics:
            params = sc.load_params([f"gains={args.gains}", f"mechanics={mechanics}"])
            ssp = write_ssp(Path(tmp) / f"circle_{mechanics}.ssp", sc.system(params, fmu_dir))
            t0 = time.perf_counter()
            ours = run_system(ssp, Path(tmp) / f"ours_{mechanics}", stop_time=args.stop_time, algorithm="jacobi",
                              feedthrough="delay", progress=False)
            ours_wall = time.perf_counter() - t0
            theirs = run_libcosim(ssp, Path(tmp) / f"libcosim_{mechanics}", args.stop_time)
            lc_wall = theirs.summary["wall_time_s"]
            print(f"{mechanics:9s} ({len(ours.summary['components'])} components): our master {ours_wall:7.2f} s   "
                  f"libcosim {lc_wall:7.2f} s   libcosim / ours = {lc_wall / ours_wall:5.2f}")


if __name__ == "__main__":
    main()
