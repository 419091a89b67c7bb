"""What the FMI boundary costs: our binary (fmus/native/) against pythonfmu's, measured as ratios in one run.

The same FMUs are measured with both linux64 binaries (pythonfmu's is put back into copies of them,
``fmus.native_build.with_pythonfmu_binary``), so the Python behind both is the same code:

1. **Calls from C** (benchmarks/fmi_call_timing.c, both binaries in one process, alternating batches, fastest
   batch): us per ``fmi2SetReal`` of 10 inputs, ``fmi2GetReal`` of 10 current outputs, ``fmi2DoStep``, and one
   exchange (set all inputs, get all outputs, step). Targets: get/set <= 0.5 us.
2. **fmi2DoStep over the block's own Python step** (a Python host calling our binary through ctypes, alternating
   with a second slave of the same script called directly; both get their inputs, held at the start values, and
   step): the difference is what the boundary adds to a step. Target <= 3 us. For an FMU whose outputs all depend
   on no input (the plant) the binary computes them in the step, so the direct side also calls ``get_real``.
   And through the master's ``FmuInstance`` (master wrapper, fmpy, ctypes, binary), for both binaries: get and set
   of 10 current values, and one exchange (set all inputs, get all outputs, step) against the same exchange made
   on the slave directly; the difference is what the boundary costs one exchange.
3. **The circle co-simulation** (13.005 s): wall time and real-time factor with each binary, fresh processes in
   ABBA order (fastest run); the boundary per 1 ms step from part 2's exchanges (the contact once per step, the
   plants twice, observers and controllers twice per 9 ms) and its share of the step: an upper bound, since those
   exchanges go through the master's FmuInstance and fmpy, and the master's C step loop (master/native/exchange.c)
   calls the binary directly. The share measured inside the run, every FMI call timed in C, is
   benchmarks/bench_cosim.py's (issue 15's target <= 5 %).

    python benchmarks/bench_fmi_overhead.py [--fmus CoopfmuObjectContact CoopfmuPlant EH_Plant] [--calls 2000]
                                            [--repeats 7] [--circle-runs 3] [--skip-circle]
"""
from __future__ import annotations

import argparse
import ctypes
import json
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # this checkout's packages, not an installed copy
TIMING_SOURCE = Path(__file__).resolve().parent / "fmi_call_timing.c"
BINARIES = ("ours", "pythonfmu")
#: the circle co-simulation's FMUs and how many exchanges each makes per 1 ms step
CIRCLE_EXCHANGES_PER_MS = {"CoopfmuObjectContact": 1.0, "CoopfmuPlant": 2.0, "CoopfmuVelocityObserver": 2 / 9,
                           "CoopfmuHybridController": 2 / 9}
MASTER_FMUS = tuple(CIRCLE_EXCHANGES_PER_MS)


# --- the FMUs ----------------------------------------------------------------------------------------------------
def prepare(work: Path) -> dict[str, Path]:
    """``{"ours": folder, "pythonfmu": folder}``: every FMU built with our binary, and copies with pythonfmu's."""
    from fmus.build import build_all
    from fmus.native_build import has_loader, with_pythonfmu_binary

    ours = work / "ours"
    built = build_all(ours)
    if not all(has_loader(path) for path, _ in built.values()):
        raise SystemExit("the FMUs were built without our binary (no C compiler here?): nothing to compare")
    theirs = work / "pythonfmu"
    theirs.mkdir()
    for model, (path, _) in built.items():
        with_pythonfmu_binary(path, theirs / path.name, model)
        shutil.copy2(path.with_suffix(".build.json"), theirs / f"{model}.build.json")  # current: not rebuilt
    return {"ours": ours, "pythonfmu": theirs}


class Extracted:
    def __init__(self, fmu: Path, folder: Path):
        from fmpy import extract, read_model_description
        self.md = read_model_description(str(fmu))
        self.model = self.md.coSimulation.modelIdentifier
        self.dir = Path(extract(str(fmu), unzipdir=str(folder)))
        self.h = float(self.md.defaultExperiment.stepSize)
        reals = [v for v in self.md.modelVariables if v.type == "Real"]
        self.inputs = [v for v in reals if v.causality == "input"]
        self.outputs = [v for v in reals if v.causality == "output"]
        self.input_values = [float(v.start or 0.0) for v in self.inputs]


# --- 1. calls from C ------------------------------------------------------------------------------------------------
def compile_timing(work: Path) -> Path:
    from fmus.native_build import toolchain
    tc = toolchain()
    exe = work / "fmi_call_timing"
    proc = subprocess.run([str(tc.compiler), "-O2", f"-I{tc.fmi_include}", "-o", str(exe), str(TIMING_SOURCE), "-ldl"],
                          capture_output=True, text=True, encoding="utf-8")
    if proc.returncode != 0:
        raise SystemExit(f"compiling {TIMING_SOURCE} failed:\n{proc.stderr}")
    return exe


def calls_from_c(exe: Path, variants: dict[str, Extracted], calls: int, repeats: int) -> dict[tuple[str, str], float]:
    args = [str(exe), str(calls), str(repeats)]
    for label, x in variants.items():  # ours first: it starts the interpreter pythonfmu's binary then uses
        args += [label, str(x.dir), x.model, x.md.guid, repr(x.h), ",".join(str(v.valueReference) for v in x.inputs),
                 ",".join(repr(v) for v in x.input_values), ",".join(str(v.valueReference) for v in x.outputs)]
    proc = subprocess.run(["env", "-i", *args], capture_output=True, text=True, encoding="utf-8", timeout=1800)
    if proc.returncode != 0:
        raise SystemExit(f"the C timing host failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    return {(label, call): float(us) for label, call, us in re.findall(r"^result (\S+) (\S+) (\S+)$", proc.stdout, re.M)}


# --- 2. fmi2DoStep over the slave's own step ----------------------------------------------------------------------
def step_worker(folder: str, calls: int, repeats: int) -> dict[str, float]:
    """In this process: our binary through ctypes, and a second slave of the same script called directly, each
    given its inputs (held at their start values, so both stay on one trajectory) and stepped."""
    from fmpy import read_model_description
    from fmpy.fmi2 import fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
    md = read_model_description(folder)
    model, h = md.coSimulation.modelIdentifier, float(md.defaultExperiment.stepSize)
    resources = Path(folder) / "resources"
    reals = [v for v in md.modelVariables if v.type == "Real"]
    outputs = [v.valueReference for v in reals if v.causality == "output"]
    inputs = [v.valueReference for v in reals if v.causality == "input"]
    values = [float(v.start or 0.0) for v in reals if v.causality == "input"]
    direct = _direct_slave(folder, model)
    eager = all(not deps for deps in direct._adapter.dependencies().values())
    # our binary, from this Python host
    lib = ctypes.CDLL(str(Path(folder) / "binaries" / "linux64" / f"{model}.so"))
    lib.fmi2Instantiate.restype = ctypes.c_void_p
    lib.fmi2Instantiate.argtypes = [ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p, ctypes.c_void_p,
                                    ctypes.c_int, ctypes.c_int]
    lib.fmi2DoStep.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
    lib.fmi2SetReal.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p]
    lib.fmi2SetupExperiment.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_double, ctypes.c_double, ctypes.c_int,
                                        ctypes.c_double]
    lib.fmi2EnterInitializationMode.argtypes = lib.fmi2ExitInitializationMode.argtypes = [ctypes.c_void_p]
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(lambda *a: None)
    c = lib.fmi2Instantiate(b"ours", 1, md.guid.encode(), resources.as_uri().encode(), ctypes.byref(callbacks), 0, 0)
    assert c, "fmi2Instantiate returned NULL"
    assert lib.fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0) == 0
    assert lib.fmi2EnterInitializationMode(c) == 0 and lib.fmi2ExitInitializationMode(c) == 0
    vr_array = (ctypes.c_uint * len(inputs))(*inputs)
    value_array = (ctypes.c_double * len(values))(*values)
    step = {"ours": 0, "direct": 0}

    def ours() -> None:
        lib.fmi2SetReal(c, vr_array, len(inputs), value_array)
        lib.fmi2DoStep(c, step["ours"] * h, h, 1)
        step["ours"] += 1

    def own() -> None:
        direct.set_real(inputs, values)
        direct.do_step(step["direct"] * h, h)
        if eager:
            direct.get_real(outputs)
        step["direct"] += 1

    best = {"ours": float("inf"), "direct": float("inf")}
    for _ in range(repeats):
        for name, fn in (("ours", ours), ("direct", own)):
            t0 = time.perf_counter()
            for _ in range(calls):
                fn()
            best[name] = min(best[name], (time.perf_counter() - t0) / calls * 1e6)
    return {**best, "eager": float(eager)}


def _direct_slave(folder: str, model: str) -> Any:
    """A slave of the FMU's script, created and called in this process as the bridge calls it."""
    import importlib
    resources = Path(folder) / "resources"
    if str(resources) not in sys.path:
        sys.path.insert(0, str(resources))
    script = (resources / "slavemodule.txt").read_text(encoding="utf-8").strip()
    slave = getattr(importlib.import_module(script), model)(instance_name="direct", resources=str(resources))
    slave.setup_experiment(0.0, None, None)
    slave.exit_initialization_mode()
    return slave


def master_call_worker(fmu: str, folder: str, calls: int, repeats: int) -> dict[str, float]:
    """Through the master's FmuInstance (master wrapper, fmpy, ctypes, the binary), us per call: get and set of 10
    current values, and one exchange (set all inputs, get all outputs, step); and the same exchange made on a
    second slave of the script directly (``direct``): the difference is what the boundary costs an exchange."""
    from master.errors import CheckReport
    from master.fmu import FmuInstance, load_fmu_model

    model = load_fmu_model(fmu, CheckReport())
    inst = FmuInstance("bench", model, folder)
    inst.instantiate()
    inst.setup_experiment(0.0, None)
    inst.enter_initialization_mode()
    inst.exit_initialization_mode()
    direct = _direct_slave(folder, model.model_identifier)
    h = float(model.default_step_size)
    inputs = [v for v in model.inputs if v.type == "Real"]
    outputs = [v for v in model.outputs if v.type == "Real"]
    values = [float(v.start or 0.0) for v in inputs]
    get10, set10 = inst.batch("Real", [v.vr for v in outputs[:10]]), inst.batch("Real", [v.vr for v in inputs[:10]])
    get_all, set_all = inst.batch("Real", [v.vr for v in outputs]), inst.batch("Real", [v.vr for v in inputs])
    in_vrs, out_vrs = [v.vr for v in inputs], [v.vr for v in outputs]
    step = {"master": 0, "direct": 0}

    def master_cycle() -> None:
        inst.set_batch(set_all, values)
        inst.get_batch(get_all)
        inst.do_step(step["master"] * h, h)
        step["master"] += 1

    def direct_cycle() -> None:
        direct.set_real(in_vrs, values)
        direct.get_real(out_vrs)
        direct.do_step(step["direct"] * h, h)
        step["direct"] += 1

    best = {"get": float("inf"), "set": float("inf"), "cycle": float("inf"), "direct": float("inf")}
    for _ in range(repeats):
        inst.get_batch(get10)  # outputs current: the timed reads need no model
        for name, fn in (("get", lambda: inst.get_batch(get10)), ("set", lambda: inst.set_batch(set10, values[:10]))):
            t0 = time.perf_counter()
            for _ in range(calls):
                fn()
            best[name] = min(best[name], (time.perf_counter() - t0) / calls * 1e6)
        for name, fn in (("cycle", master_cycle), ("direct", direct_cycle)):
            t0 = time.perf_counter()
            for _ in range(calls // 8):
                fn()
            best[name] = min(best[name], (time.perf_counter() - t0) / (calls // 8) * 1e6)
    return best


# --- 3. the circle co-simulation ------------------------------------------------------------------------------------
def circle_wall(folder: Path, out: Path) -> float:
    proc = subprocess.run([sys.executable, "-m", "coopfmu.cli", "run", "circle", "--fmu-dir", str(folder), "--out",
                           str(out)], capture_output=True, text=True, encoding="utf-8", cwd=str(ROOT), timeout=1800)
    if proc.returncode != 0:
        raise SystemExit(f"coopfmu run circle with {folder} failed:\n{proc.stderr[-3000:]}")
    return float(json.loads((out / "summary.json").read_text(encoding="utf-8"))["wall_time_s"])


def worker(kind: str, args: list[str]) -> None:
    if kind == "step":
        print(json.dumps(step_worker(args[0], int(args[1]), int(args[2]))))
    else:
        print(json.dumps(master_call_worker(args[0], args[1], int(args[2]), int(args[3]))))


def run_worker(kind: str, *args: str) -> dict[str, float]:
    proc = subprocess.run([sys.executable, __file__, "--worker", kind, *args], capture_output=True, text=True,
                          encoding="utf-8", cwd=str(ROOT), timeout=1800)
    if proc.returncode != 0:
        raise SystemExit(f"the {kind} worker failed:\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout.splitlines()[-1])


# --- report ---------------------------------------------------------------------------------------------------------
def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--fmus", nargs="+", default=["CoopfmuObjectContact", "CoopfmuPlant", "EH_Plant"])
    parser.add_argument("--calls", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--circle-runs", type=int, default=3)
    parser.add_argument("--skip-circle", action="store_true")
    parser.add_argument("--worker", nargs="+", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        worker(args.worker[0], args.worker[1:])
        return
    with tempfile.TemporaryDirectory(prefix="coopfmu_bench_") as tmp:
        work = Path(tmp)
        folders = prepare(work)
        exe = compile_timing(work)
        print("1. FMI calls from C, us per call (fastest of alternating batches), our binary against pythonfmu's")
        print(f"   {'FMU':24s} {'call':6s} {'ours':>9s} {'pythonfmu':>10s} {'ours/pyfmu':>11s}")
        extracted = {}
        for model in args.fmus:
            variants = {b: Extracted(folders[b] / f"{model}.fmu", work / f"x_{b}_{model}") for b in BINARIES}
            extracted.update({(b, model): x for b, x in variants.items()})
            us = calls_from_c(exe, variants, args.calls, args.repeats)
            for call in ("set", "get", "step", "cycle"):
                a, b = us[("ours", call)], us[("pythonfmu", call)]
                what = {"set": "set10", "get": "get10"}.get(call, call)
                print(f"   {model:24s} {what:6s} {a:9.3f} {b:10.3f} {a / b:11.3f}")
        print("\n2. one step from a Python host (ctypes): our fmi2SetReal (all inputs) + fmi2DoStep against the slave's "
              "own set_real + do_step\n   (+ get_real of all outputs where the binary computes them in the step), "
              "us per step")
        for model in args.fmus:
            r = run_worker("step", str(extracted[("ours", model)].dir), str(args.calls // 4), str(args.repeats))
            print(f"   {model:24s} ours {r['ours']:8.2f}   slave's own {r['direct']:8.2f}   "
                  f"boundary {r['ours'] - r['direct']:6.2f} us ({r['ours'] / r['direct']:.3f})"
                  f"{'   (outputs computed in the step)' if r['eager'] else ''}")
        print("\n   through the master's FmuInstance (master wrapper, fmpy, ctypes, binary), us per call; an exchange "
              "(set all inputs, get all outputs, step)\n   against the same exchange on the slave directly:")
        print(f"   {'FMU':24s} {'binary':10s} {'get10':>7s} {'set10':>7s} {'exchange':>9s} {'direct':>8s} {'boundary':>9s}")
        exchange: dict[tuple[str, str], float] = {}
        for model in MASTER_FMUS:
            for b in BINARIES:
                x = extracted.get((b, model)) or Extracted(folders[b] / f"{model}.fmu", work / f"m_{b}_{model}")
                r = run_worker("master", str(folders[b] / f"{model}.fmu"), str(x.dir), str(args.calls),
                               str(args.repeats))
                exchange[(b, model)] = r["cycle"] - r["direct"]
                print(f"   {model:24s} {b:10s} {r['get']:7.2f} {r['set']:7.2f} {r['cycle']:9.2f} {r['direct']:8.2f} "
                      f"{r['cycle'] - r['direct']:9.2f}")
        for b in BINARIES:  # the circle's exchanges per 1 ms: contact 1, plants 2, observers and controllers 2 per 9 ms
            per_ms = sum(rate * exchange[(b, model)] for model, rate in CIRCLE_EXCHANGES_PER_MS.items())
            print(f"   {b:10s} boundary of the circle's exchanges, from these: {per_ms:6.1f} us per 1 ms step")
        if args.skip_circle:
            return
        print(f"\n3. circle co-simulation, 13.005 s: fastest of {args.circle_runs} fresh runs each, alternating")
        walls = {b: float("inf") for b in BINARIES}
        for k in range(args.circle_runs):
            for b in BINARIES if k % 2 == 0 else BINARIES[::-1]:  # ABBA: neither always runs first
                walls[b] = min(walls[b], circle_wall(folders[b], work / f"circle_{b}_{k}"))
        for b in BINARIES:
            print(f"   {b:10s} wall {walls[b]:7.2f} s   real-time factor {13.005 / walls[b]:5.2f}")
        print(f"   ours/pythonfmu wall time {walls['ours'] / walls['pythonfmu']:.3f}")
        boundary = {b: sum(rate * exchange[(b, m)] for m, rate in CIRCLE_EXCHANGES_PER_MS.items()) for b in BINARIES}
        for b in BINARIES:
            step_s = walls[b] / 13005
            print(f"   {b:10s} boundary {boundary[b]:6.1f} us per 1 ms step (from part 2's exchanges) = "
                  f"{100 * boundary[b] * 1e-6 / step_s:4.1f} % of its {1e6 * step_s:5.1f} us step (an upper bound: "
                  "bench_cosim.py times the calls inside the run)")


if __name__ == "__main__":
    main()
