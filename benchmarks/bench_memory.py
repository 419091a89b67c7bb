"""Peak memory of a circle run against its length (issue 17 item 4: memory bounded by design).

    python benchmarks/bench_memory.py [--stop-times 13.005 130.005 1300.005] [--fmu-dir build/fmus]
                                      [--ways master scenario reference]

Each run is a child process; its peak resident set size is the kernel's ``ru_maxrss`` of that child
(``os.wait4``), so the runs do not share a heap. Three ways of running the circle are measured:

* ``master``: ``python -m master run circle.ssp`` -- the master alone, streaming ``results.csv`` and keeping
  no rows in memory (``keep_columns=False``);
* ``scenario``: ``python -m coopfmu run circle`` -- the scenario's pre-run check (reachability at the samples
  where the path moves), the master, then the summary's figures accumulated over chunks of ``results.csv``
  and the plots drawn from a bounded, evenly spaced read of it, in the command's own process
  (``COOPFMU_PLOT_WORKERS=0``: a child's ``ru_maxrss`` would not count the plot workers it starts by default,
  which read the same bounded rows);
* ``reference``: ``python -m coopfmu reference circle`` -- the monolithic reference writing ``results.csv``
  without keeping its rows, its summary read back in chunks.

None of them may grow with the stop time. Printed per run: stop time, rows, peak RSS [MB], its growth over
the shortest run of that way [MB] and their ratio, and wall time [s]. The co-simulations take about 0.4 s of
wall time per simulated second, the reference about a tenth of that, so the default (13, 130 and 1300 s, all
three ways) takes about 20 minutes on one core.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _measure(command: list[str]) -> tuple[float, float]:
    """(peak RSS of the child [MB], wall time [s]) of ``command``; raises when it fails."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            env={**os.environ, "COOPFMU_PLOT_WORKERS": "0"})
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(command)} failed ({proc.returncode}): {proc.stderr.read().decode()[-2000:]}")
    return usage.ru_maxrss / 1024.0, wall  # ru_maxrss is in KiB on Linux


def _commands(way: str, stop_s: float, ssp: Path, out: Path, fmu_dir: Path) -> list[str]:
    if way == "master":
        return [sys.executable, "-m", "master", "run", str(ssp), "--out", str(out), "--stop-time", repr(stop_s),
                "--no-progress"]
    if way == "reference":
        return [sys.executable, "-m", "coopfmu", "reference", "circle", "--out", str(out), "--stop-time",
                repr(stop_s)]
    return [sys.executable, "-m", "coopfmu", "run", "circle", "--out", str(out), "--stop-time", repr(stop_s),
            "--fmu-dir", str(fmu_dir)]


def _rows(out: Path) -> int:
    with open(out / "results.csv", "rb") as f:
        return sum(1 for _ in f) - 1


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--stop-times", type=float, nargs="+", default=[13.005, 130.005, 1300.005])
    ap.add_argument("--fmu-dir", type=Path, default=ROOT / "build" / "fmus")
    ap.add_argument("--ways", nargs="+", choices=("master", "scenario", "reference"),
                    default=["master", "scenario", "reference"])
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench_memory_"))
    try:
        subprocess.run([sys.executable, "-m", "coopfmu", "export-ssp", "circle", str(tmp / "circle.ssp"),
                        "--fmu-dir", str(args.fmu_dir)], cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
        print(f"{'way':9s} {'stop [s]':>10s} {'rows':>8s} {'peak RSS [MB]':>14s} {'growth [MB]':>12s} "
              f"{'ratio':>7s} {'wall [s]':>9s}")
        for way in args.ways:
            first_rss = None
            for k, stop in enumerate(args.stop_times):
                out = tmp / f"{way}_{k}"
                rss, wall = _measure(_commands(way, stop, tmp / "circle.ssp", out, args.fmu_dir))
                first_rss = rss if first_rss is None else first_rss
                print(f"{way:9s} {stop:10.3f} {_rows(out):8d} {rss:14.1f} {rss - first_rss:12.1f} "
                      f"{rss / first_rss:7.3f} {wall:9.1f}", flush=True)
                shutil.rmtree(out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
