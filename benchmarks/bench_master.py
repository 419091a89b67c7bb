"""Benchmark / accuracy report for the co-simulation master.

    python benchmarks/bench_master.py [--stop 1.998]

1. Split two-mass spring-damper (mass 1 | spring-damper + mass 2, PD controller
   at H = 9 ms) against the unsplit system with the same sampled controller:
   max position error, single rate (exchange every 9 ms) vs multi-rate (masses
   exchange every 1 ms), for Gauss-Seidel and Jacobi.
2. Master overhead: wall time per macro step of a 4-FMU pythonfmu chain and of
   the multi-rate two-mass system (results.csv written, flushed every row).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "tests" / "master_fmus"))

import master_test_support as support  # noqa: E402
from test_master import comp, conn, two_mass, two_mass_reference  # noqa: E402

from master import SystemSpec, run_system  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--stop", type=float, default=1.998, help="stop time (multiple of 9 ms)")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench_master_"))
    fmus = support.build_all(tmp / "fmus")
    H = 0.009
    n = round(args.stop / H)
    print(f"two-mass split vs unsplit, T = {n * H:g} s, controller step H = {H * 1e3:g} ms")
    print(f"{'algorithm':14s} {'exchange':>9s} {'max |dx| [m]':>13s} {'wall [s]':>9s}")
    for alg in ("gauss-seidel", "jacobi"):
        errs = {}
        for label, kw in (("9 ms", dict(base=H)), ("1 ms", dict(base=H / 9, fast_step=H / 9, ctrl_step=H))):
            spec, p = two_mass(fmus, stop=n * H, **kw)
            t0 = time.perf_counter()
            r = run_system(spec, tmp / f"out_{alg}_{label[0]}", algorithm=alg, progress=False)
            wall = time.perf_counter() - t0
            X, _ = two_mass_reference(p, H, n)
            e = max(np.max(np.abs(r["mass1.x"] - X[:, 0])), np.max(np.abs(r["spring.x"] - X[:, 2])))
            errs[label] = e
            print(f"{alg:14s} {label:>9s} {e:13.3e} {wall:9.3f}")
        print(f"{'':14s} ratio 9 ms / 1 ms = {errs['9 ms'] / errs['1 ms']:.2f} (first order predicts 9)")

    steps = 10000
    spec = SystemSpec(
        components=[comp(fmus, "src", "ramp", slope=1.0), comp(fmus, "g1", "gain", k=2.0),
                    comp(fmus, "g2", "gain", k=3.0), comp(fmus, "hold", "hold")],
        connections=[conn("src.y", "g1.u"), conn("g1.y", "g2.u"), conn("g2.y", "hold.u")],
        stop_time=steps * 1e-3, step_size=1e-3,
    )
    r = run_system(spec, tmp / "chain", progress=False)
    s = r.summary
    print(f"\nchain of 4 FMUs, {steps} steps: {s['wall_time_s']:.2f} s wall, "
          f"{(s['wall_time_s'] - s['init_wall_time_s']) / steps * 1e6:.0f} us per macro step, "
          f"real-time factor {s['real_time_factor']:.1f}")
    print("  fmu calls:", s["fmu_calls"])
    spec, _ = two_mass(fmus, base=1e-3, fast_step=1e-3, ctrl_step=9e-3, stop=9.0)
    r = run_system(spec, tmp / "twomass10", progress=False)
    s = r.summary
    print(f"two-mass multi-rate 1 ms / 9 ms, 9 s: {s['wall_time_s']:.2f} s wall, "
          f"real-time factor {s['real_time_factor']:.1f}, fmu calls {s['fmu_calls']}")


if __name__ == "__main__":
    main()
