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
   And the same get/set through the master's ``FmuInstance`` (master wrapper, fmpy, ctypes, our binary): what a
   call costs a co-simulation of ours, of which the binary's part is the figure from C.
3. **The circle co-simulation** (13.005 s): wall time and real-time factor with each binary, fresh processes in
   ABBA order (fastest run); and, in instrumented runs, the boundary -- the time inside the master's FMI calls less
   the time inside the blocks' adapters -- per 1 ms step and as a share of the run. Target <= 5 %.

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

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # this checkout's packages, not an installed copy
TIMING_SOURCE = Path(__file__).resolve().parent / "fmi_call_timing.c"
BINARIES = ("ours", "pythonfmu")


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
    import importlib

    from fmpy import read_model_description
    from fmpy.fmi2 import fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
    md = read_model_description(folder)
    model, h = md.coSimulation.modelIdentifier, float(md.defaultExperiment.stepSize)
    resources = Path(folder) / "resources"
    reals = [v for v in md.modelVariables if v.type == "Real"]
    outputs = [v.valueReference for v in reals if v.causality == "output"]
    inputs = [v.valueReference for v in reals if v.causality == "input"]
    values = [float(v.start or 0.0) for v in reals if v.causality == "input"]
    # the slave called directly (as the bridge calls it)
    sys.path.insert(0, str(resources))
    script = (resources / "slavemodule.txt").read_text(encoding="utf-8").strip()
    direct = getattr(importlib.import_module(script), model)(instance_name="direct", resources=str(resources))
    direct.setup_experiment(0.0, None, None)
    direct.exit_initialization_mode()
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


def master_call_worker(fmu: str, folder: str, calls: int, repeats: int) -> dict[str, float]:
    """us per get/set of 10 current values through the master's FmuInstance (master wrapper, fmpy, ctypes, binary)."""
    from master.errors import CheckReport
    from master.fmu import FmuInstance, load_fmu_model

    model = load_fmu_model(fmu, CheckReport())
    inst = FmuInstance("bench", model, folder)
    inst.instantiate()
    inst.setup_experiment(0.0, None)
    inst.enter_initialization_mode()
    inst.exit_initialization_mode()
    inputs = [v for v in model.inputs if v.type == "Real"][:10]
    outputs = [v for v in model.outputs if v.type == "Real"][:10]
    get, put = inst.batch("Real", [v.vr for v in outputs]), inst.batch("Real", [v.vr for v in inputs])
    values = [float(v.start or 0.0) for v in inputs]
    inst.get_batch(get)  # outputs computed once: the timed reads need no model
    best = {"get": float("inf"), "set": float("inf")}
    for _ in range(repeats):
        for name, fn in (("get", lambda: inst.get_batch(get)), ("set", lambda: inst.set_batch(put, values))):
            t0 = time.perf_counter()
            for _ in range(calls):
                fn()
            best[name] = min(best[name], (time.perf_counter() - t0) / calls * 1e6)
    return best


# --- 3. the circle co-simulation ------------------------------------------------------------------------------------
def circle_wall(folder: Path, out: Path) -> float:
    proc = subprocess.run([sys.executable, "-m", "coopfmu.cli", "run", "circle", "--fmu-dir", str(folder), "--out",
                           str(out)], capture_output=True, text=True, encoding="utf-8", cwd=str(ROOT), timeout=1800)
    if proc.returncode != 0:
        raise SystemExit(f"coopfmu run circle with {folder} failed:\n{proc.stderr[-3000:]}")
    return float(json.loads((out / "summary.json").read_text(encoding="utf-8"))["wall_time_s"])


def boundary_worker(folder: str, out: str, stop_time_s: float | None = None) -> dict[str, float]:
    """One circle run in this process with the master's FMI calls and the blocks' adapters timed.

    The boundary is the time inside the master's FMI calls (``FmuInstance.get_batch``, ``set_batch``, ``do_step``:
    master wrapper, fmpy, ctypes, the binary, its Python side) less the time inside the adapters' ``do_step``,
    ``get_real``, ``set_real`` and their bulk forms (the blocks' own work, with the adapters' bookkeeping).
    """
    from foundation import params as P  # noqa: F401  (the scenario loads its parameters through it)
    from master import fmu as mf
    from coopfmu.cosim import run_cosim
    from coopfmu.scenarios import get_scenario

    spent = {"fmi": 0.0, "model": 0.0, "calls": 0}

    def timed(fn, key):
        def wrapper(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                spent[key] += time.perf_counter() - t0
                spent["calls"] += key == "fmi"
        return wrapper

    for name in ("get_batch", "set_batch", "do_step"):
        setattr(mf.FmuInstance, name, timed(getattr(mf.FmuInstance, name), "fmi"))
    instantiate = mf.FmuInstance.instantiate

    def instantiate_and_time_the_adapters(self):
        instantiate(self)
        for name, module in list(sys.modules.items()):  # the adapters the FMUs ship (coopfmu_<hash>.fmus.adapter)
            adapter = getattr(module, "Adapter", None) if name.endswith(".fmus.adapter") else None
            if adapter is not None and not getattr(adapter, "_bench_timed", False):
                for method in ("do_step", "get_real", "set_real", "set_real_inputs", "current_outputs"):
                    if method in adapter.__dict__:
                        setattr(adapter, method, timed(adapter.__dict__[method], "model"))
                adapter._bench_timed = True

    mf.FmuInstance.instantiate = instantiate_and_time_the_adapters
    sc = get_scenario("circle")
    params = sc.load_params(())
    result = run_cosim(sc, params, Path(out), Path(folder), stop_time_s, plots=False, progress=False)
    steps = round(result.summary["simulated_time_s"] / 0.001)
    return {"wall_s": result.summary["wall_time_s"], "fmi_s": spent["fmi"], "model_s": spent["model"],
            "calls": spent["calls"], "steps": steps}



def worker(kind: str, args: list[str]) -> None:
    if kind == "step":
        print(json.dumps(step_worker(args[0], int(args[1]), int(args[2]))))
    elif kind == "master":
        print(json.dumps(master_call_worker(args[0], args[1], int(args[2]), int(args[3]))))
    else:
        print(json.dumps(boundary_worker(args[0], args[1], float(args[2]) if len(args) > 2 else None)))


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
            extracted[model] = variants["ours"]
            us = calls_from_c(exe, variants, args.calls, args.repeats)
            for call in ("set", "get", "step", "cycle"):
                a, b = us[("ours", call)], us[("pythonfmu", call)]
                what = {"set": "set10", "get": "get10"}.get(call, call)
                print(f"   {model:24s} {what:6s} {a:9.3f} {b:10.3f} {a / b:11.3f}")
        print("\n2. one step from a Python host (ctypes): our fmi2SetReal (all inputs) + fmi2DoStep against the slave's "
              "own set_real + do_step\n   (+ get_real of all outputs where the binary computes them in the step), "
              "us per step")
        for model in args.fmus:
            r = run_worker("step", str(extracted[model].dir), str(args.calls // 4), str(args.repeats))
            print(f"   {model:24s} ours {r['ours']:8.2f}   slave's own {r['direct']:8.2f}   "
                  f"boundary {r['ours'] - r['direct']:6.2f} us ({r['ours'] / r['direct']:.3f})"
                  f"{'   (outputs computed in the step)' if r['eager'] else ''}")
        print("\n   the same 10 current values through the master's FmuInstance (master wrapper, fmpy, ctypes, our binary), "
              "us per call:")
        for model in args.fmus:
            r = run_worker("master", str(folders["ours"] / f"{model}.fmu"), str(extracted[model].dir), str(args.calls),
                           str(args.repeats))
            print(f"   {model:24s} get10 {r['get']:6.2f}   set10 {r['set']:6.2f}")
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
        print("   boundary (time in the master's FMI calls less time in the adapters), instrumented runs alternating, "
              "the one with the smallest share:")
        best: dict[str, dict[str, float]] = {}
        for k in range(args.circle_runs):
            for b in BINARIES if k % 2 == 0 else BINARIES[::-1]:
                r = run_worker("boundary", str(folders[b]), str(work / f"boundary_{b}_{k}"))
                r["share"] = (r["fmi_s"] - r["model_s"]) / r["wall_s"]
                if b not in best or r["share"] < best[b]["share"]:
                    best[b] = r
        for b, r in best.items():
            boundary = r["fmi_s"] - r["model_s"]
            print(f"   {b:10s} {1e6 * boundary / r['steps']:6.1f} us per 1 ms step = {100 * r['share']:5.1f} % of the "
                  f"run ({r['calls'] / r['steps']:.1f} FMI calls per step, instrumented wall {r['wall_s']:.2f} s)")
        print(f"   ours/pythonfmu boundary per step {(best['ours']['fmi_s'] - best['ours']['model_s']) / (best['pythonfmu']['fmi_s'] - best['pythonfmu']['model_s']):.3f}")


if __name__ == "__main__":
    main()
