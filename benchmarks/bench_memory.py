"""Peak memory of a circle run against its length (issue 17 item 4: memory bounded by design).

    python benchmarks/bench_memory.py [--stop-times 13.005 130.005 1300.005] [--fmu-dir build/fmus]

Each run is a child process; its peak resident set size is the kernel's ``ru_maxrss`` of that child
(``os.wait4``), so the runs do not share a heap. Two ways of running the circle system are measured:

* ``master``: ``python -m master run circle.ssp`` -- the master alone, streaming ``results.csv`` and keeping
  no rows in memory (``keep_columns=False``): its peak must not grow with the stop time;
* ``scenario``: ``python -m coopfmu run circle`` -- the scenario asks the master for the columns (its
  summary figures and plots are computed from them), so its peak grows by what those columns take,
  about 8 bytes x 107 columns x the number of 9 ms rows, and nothing else.

Printed per run: stop time, rows, peak RSS [MB], its growth over the shortest run [MB], the growth the kept
columns explain [MB], and wall time [s]. The runs take about 0.4 s of wall time per simulated second each,
so the default (13, 130 and 1300 s, both ways) takes about 20 minutes on one core.
"""

from __future__ import annotations

import argparse
import json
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
    proc = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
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
    return [sys.executable, "-m", "coopfmu", "run", "circle", "--out", str(out), "--stop-time", repr(stop_s),
            "--fmu-dir", str(fmu_dir)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--stop-times", type=float, nargs="+", default=[13.005, 130.005, 1300.005])
    ap.add_argument("--fmu-dir", type=Path, default=ROOT / "build" / "fmus")
    ap.add_argument("--ways", nargs="+", choices=("master", "scenario"), default=["master", "scenario"])
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench_memory_"))
    try:
        subprocess.run([sys.executable, "-m", "coopfmu", "export-ssp", "circle", str(tmp / "circle.ssp"),
                        "--fmu-dir", str(args.fmu_dir)], cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
        print(f"{'way':9s} {'stop [s]':>10s} {'rows':>8s} {'peak RSS [MB]':>14s} {'growth [MB]':>12s} "
              f"{'columns [MB]':>13s} {'wall [s]':>9s}")
        for way in args.ways:
            first_rss = None
            for k, stop in enumerate(args.stop_times):
                out = tmp / f"{way}_{k}"
                rss, wall = _measure(_commands(way, stop, tmp / "circle.ssp", out, args.fmu_dir))
                summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
                rows, columns = summary["steps"] + 1, len(summary["columns"])
                first_rss = rss if first_rss is None else first_rss
                kept_mb = 8.0 * columns * rows / 2**20 if way == "scenario" else 0.0
                print(f"{way:9s} {stop:10.3f} {rows:8d} {rss:14.1f} {rss - first_rss:12.1f} {kept_mb:13.1f} "
                      f"{wall:9.1f}", flush=True)
                shutil.rmtree(out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
