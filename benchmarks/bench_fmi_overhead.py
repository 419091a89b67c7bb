"""Cost of one FMI call through a built FMU against calling its adapter directly, measured in one run.

For each FMU chosen, three fresh processes time ``setReal`` (all inputs), ``getReal`` (all outputs) and
``doStep`` (one communication step) on the same inputs:

* ``adapter``: the FMU's own Python (its shipped script and packages) called directly, no FMI;
* ``pythonfmu``: fmpy calling pythonfmu's binary (``<model>_pythonfmu.so``), as every FMU was before issue 9;
* ``loader``: fmpy calling the FMU's linux64 binary, our native loader in front of pythonfmu's binary.

Prints microseconds per call and the ratios ``pythonfmu/adapter``, ``loader/adapter`` and ``loader/pythonfmu``.

    python benchmarks/bench_fmi_overhead.py [--fmus CoopfmuVelocityObserver EH_Plant CoopfmuPlant] [--calls 3000]
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # this checkout's packages, not an installed copy
MODES = ("adapter", "pythonfmu", "loader")


def _time_per_call_us(fn, calls: int, batches: int = 5) -> float:
    """The fastest of ``batches`` batches (the CPU is shared: the minimum is the least disturbed)."""
    fn()  # warm up caches and lazy imports
    best = float("inf")
    for _ in range(batches):
        t0 = time.perf_counter()
        for _ in range(calls // batches):
            fn()
        best = min(best, (time.perf_counter() - t0) / (calls // batches))
    return best * 1e6


def worker(mode: str, fmu: str, calls: int) -> dict[str, float]:
    """Time the three calls in this process; ``fmu`` is an extracted FMU folder."""
    from fmpy import read_model_description
    md = read_model_description(fmu)
    ident = md.coSimulation.modelIdentifier
    h = float(md.defaultExperiment.stepSize)
    reals = [v for v in md.modelVariables if v.type == "Real"]
    in_vrs = [v.valueReference for v in reals if v.causality == "input"]
    out_vrs = [v.valueReference for v in reals if v.causality == "output"]
    in_values = [float(v.start or 0.0) for v in reals if v.causality == "input"]
    step = [0]  # grid time t = n h from an integer counter
    if mode == "adapter":
        resources = str(Path(fmu) / "resources")
        sys.path.insert(0, resources)
        module = __import__((Path(resources) / "slavemodule.txt").read_text(encoding="utf-8").strip())
        slave = getattr(module, md.modelName)(instance_name="bench", resources=resources)
        adapter = slave._adapter
        adapter.setup_experiment(0.0)
        adapter.exit_initialization_mode()
        set_real, get_real = (lambda: adapter.set_real(in_vrs, in_values)), (lambda: adapter.get_real(out_vrs))

        def do_step():
            adapter.do_step(step[0] * h, h)
            step[0] += 1
    else:
        from fmpy.fmi2 import FMU2Slave
        name = ident if mode == "loader" else f"{ident}_pythonfmu"
        slave = FMU2Slave(guid=md.guid, unzipDirectory=fmu, modelIdentifier=name, instanceName="bench")
        slave.instantiate()
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        slave.exitInitializationMode()
        set_real, get_real = (lambda: slave.setReal(in_vrs, in_values)), (lambda: slave.getReal(out_vrs))

        def do_step():
            slave.doStep(step[0] * h, h)
            step[0] += 1
    return {"setReal": _time_per_call_us(set_real, calls), "getReal": _time_per_call_us(get_real, calls),
            "doStep": _time_per_call_us(do_step, calls)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--fmus", nargs="+", default=["CoopfmuVelocityObserver", "EH_Plant", "CoopfmuPlant"])
    parser.add_argument("--calls", type=int, default=3000)
    parser.add_argument("--worker", nargs=2, metavar=("MODE", "DIR"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        print(json.dumps(worker(args.worker[0], args.worker[1], args.calls)))
        return

    from fmpy import extract

    from fmus.build import BLOCKS, build_all
    from fmus.native_build import has_loader
    with tempfile.TemporaryDirectory() as tmp:
        built = build_all(Path(tmp) / "fmus", blocks=[b for b in BLOCKS if b.model_name in args.fmus])
        print(f"us per call, {args.calls} calls each, every mode in a fresh process")
        print(f"{'FMU':26s} {'call':8s} {'adapter':>9s} {'pythonfmu':>10s} {'loader':>9s}   "
              f"{'pyfmu/adapt':>11s} {'loader/adapt':>12s} {'loader/pyfmu':>12s}")
        for name in args.fmus:
            path = built[name][0]
            if not has_loader(path):
                raise SystemExit(f"{path} has no native loader (no C compiler here?): nothing to compare")
            folder = extract(str(path), unzipdir=str(Path(tmp) / name))
            times = {}
            for mode in MODES:
                proc = subprocess.run([sys.executable, __file__, "--calls", str(args.calls), "--worker", mode, folder],
                                      capture_output=True, text=True, encoding="utf-8")
                if proc.returncode != 0:
                    raise SystemExit(f"{name}, {mode}: the worker failed:\n{proc.stderr[-3000:]}")
                times[mode] = json.loads(proc.stdout.splitlines()[-1])
            for call in ("setReal", "getReal", "doStep"):
                a, p, n = (times[m][call] for m in MODES)
                print(f"{name:26s} {call:8s} {a:9.2f} {p:10.2f} {n:9.2f}   {p / a:11.2f} {n / a:12.2f} {n / p:12.3f}")


if __name__ == "__main__":
    main()
