"""Co-simulation of the circle task against the monolithic reference, measured in one run.

Prints, for the chosen controller and stop time: wall time of the reference and of the co-simulation
(FMUs already built), their ratio, both real-time factors, the master's FMU call counts, and the
coupling error (RMS differences of normal force and tool-tip position). Optionally for several
plant/contact exchange steps.

    python benchmarks/bench_cosim.py [--controller proposed] [--stop-time 13.005] [--exchange 0.001 0.003]
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from foundation.signals import circle as sig
from coopfmu.cosim import run_cosim
from coopfmu.scenarios import get_scenario
from coopfmu.scenarios.circle.reference import run_reference
from fmus.build import build_all


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--controller", default="proposed", choices=["baseline", "proposed"])
    parser.add_argument("--stop-time", type=float, default=13.005)
    parser.add_argument("--exchange", type=float, nargs="+", default=[0.001],
                        help="plant/contact exchange steps to measure [s]")
    parser.add_argument("--stiffness", type=float, default=None, help="k_n = k_t [N/m] (default: parameter file)")
    parser.add_argument("--algorithm", nargs="+", default=[None], choices=["gauss-seidel", "jacobi"],
                        help="master algorithms to measure (default: the scenario's)")
    args = parser.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        fmu_dir = Path(tmp) / "fmus"
        build_all(fmu_dir)
        base = {"controller.variant": args.controller}
        if args.stiffness is not None:
            base.update({"object.normal_stiffness_N_per_m": args.stiffness,
                         "object.tangential_stiffness_N_per_m": args.stiffness})
        params = get_scenario("circle").load_params(base)
        t0 = time.perf_counter()
        reference = run_reference(params, stop_time_s=args.stop_time)
        ref_wall = time.perf_counter() - t0
        print(f"circle, {args.controller}, {args.stop_time} s simulated")
        print(f"reference:      wall {ref_wall:7.2f} s   real-time factor {args.stop_time / ref_wall:6.2f}")
        for exchange, algorithm in [(e, a) for e in args.exchange for a in args.algorithm]:
            p = get_scenario("circle").load_params({**base, "cosimulation.plant_contact_step_s": exchange})
            t0 = time.perf_counter()
            cosim = run_cosim(get_scenario("circle"), p, Path(tmp) / f"run_{exchange}_{algorithm}", fmu_dir, args.stop_time,
                                     algorithm=algorithm, progress=False, plots=False, keep_columns=True)
            wall = time.perf_counter() - t0
            calls = sum(sum(c.values()) for c in cosim.summary["fmu_calls"].values())
            print(f"co-simulation ({cosim.summary['algorithm']}, exchange {exchange * 1e3:g} ms): wall {wall:7.2f} s   real-time factor "
                  f"{args.stop_time / wall:6.2f}   ratio to reference {wall / ref_wall:5.2f}   "
                  f"FMU calls {calls} ({calls / max(cosim.summary['steps'], 1):.0f} per 9 ms step)")
            for robot in p.robot_names:
                i = p.robot(robot).index
                lam = sig.column(sig.CONTACT_COMPONENT, sig.contact_port(i, "lambda"))
                tip = [sig.column(sig.plant_component(robot), v) for v in sig.axes("ee")]
                d_lam = cosim.columns[lam] - reference.series[lam]
                d_tip = np.linalg.norm(np.column_stack([cosim.columns[n] - reference.series[n] for n in tip]), axis=1)
                print(f"    {robot}: normal force RMS diff {np.sqrt(np.mean(d_lam ** 2)):.2e} N "
                      f"(max {np.max(np.abs(d_lam)):.2e}),  tool tip RMS diff {np.sqrt(np.mean(d_tip ** 2)) * 1e3:.2e} mm")


if __name__ == "__main__":
    main()
