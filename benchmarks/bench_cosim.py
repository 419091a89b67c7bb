"""Where the circle co-simulation's step loop spends its time, per 1 ms base tick, measured in one run.

Prints, for the chosen controller and stop time (FMUs built once, everything in this process unless said):

* the fused reference and the co-simulation's step loop (compiled exchange in C, in Python, and the generic exchange for
  comparison), alternated ``--repeats`` times, the fastest of each: µs per tick, real-time factors, ratios;
* one instrumented co-simulation run split into the rows of issue 19's table: master exchange and bookkeeping,
  recording, FMI boundary (inside the FMI calls: our C binary and fmus/bridge.py's own Python), adapters' Python
  (the slave and the adapter methods the binary or bridge.py calls, less the models), pure models; the boundary's share of the step loop (issue 15);
  the timers cost something themselves (the instrumented loop against the plain one says how much);
* the whole ``coopfmu run circle`` process (a subprocess: start to exit), its start-up, step loop and plots: as the
  process drew them (its plot workers, ``COOPFMU_PLOT_WORKERS``: the wait from the summary to the last figure, the
  summary's ``plots_wall_time_s``) and, for their cost on one core, timed apart in this process on the same
  ``results.csv``;
* the coupling error against the reference (RMS differences of normal force and tool-tip position), for each
  plant/contact exchange step and algorithm asked for.

* with ``--against REV``: the whole ``coopfmu run circle`` process (plots included) of this tree and of the tree
  of git revision REV (exported, ``revision_trees.py``; its FMUs built by its own ``coopfmu build``), alternated
  ``--repeats`` times, the fastest of each.

    python benchmarks/bench_cosim.py [--controller proposed] [--stop-time 13.005] [--repeats 2] [--no-process]
        [--exchange 0.001 0.003] [--algorithm jacobi gauss-seidel] [--stiffness K] [--against REV]
"""
from __future__ import annotations

import argparse
import inspect
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

from coopfmu.cosim import run_cosim
from coopfmu.scenarios import get_scenario
from fmus.build import build_all
from foundation.signals import circle as sig
from master import schedule as schedule_module
from master.algorithm import FixedStepAlgorithm
from master.native_schedule import NativeSchedule
from master.observers import Recorder
from master.run import _Execution

sys.path.insert(0, str(Path(__file__).resolve().parent))
from revision_trees import ROOT, describe_revision, export_revision  # noqa: E402

#: the step loops compared: name -> (FixedStepAlgorithm.compiled, .native)
EXCHANGES = {"compiled exchange in C": (True, True), "compiled exchange in Python": (True, False),
             "generic exchange": (False, False)}
#: the table's rows, in its order
ROWS = ("master exchange and bookkeeping", "recording (CSV)", "FMI boundary (coopfmu binary, bridge)",
        "adapters' Python", "pure models")
#: what fmus/bridge.py calls on a block's pythonfmu slave (the script fmus/build.py writes, forwarding to the
#: adapter) and, for a coopfmu adapter, on the adapter itself (all Real inputs in, all outputs out)
SLAVE_ENTRIES = ("do_step", "get_real", "set_real", "get_integer", "get_boolean", "set_integer", "set_boolean")
ADAPTER_ENTRIES = ("take_real_inputs", "exchange_outputs", "exchange_step", "current_outputs")


class Clock:
    """Seconds spent inside the wrapped calls of each kind (an inner call of the same kind counts once), and how
    many calls were timed."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}
        self.calls: dict[str, int] = {}
        self.depth: dict[str, int] = {}
        #: the C step loops of the run (their FMI calls timed in C)
        self.native: list[Any] = []

    def wrap(self, kind: str, fn: Callable) -> Callable:
        self.seconds.setdefault(kind, 0.0)
        self.calls.setdefault(kind, 0)
        self.depth.setdefault(kind, 0)
        perf = time.perf_counter

        def timed(*args: Any, **kwargs: Any) -> Any:
            if self.depth[kind]:
                return fn(*args, **kwargs)
            self.depth[kind] = 1
            self.calls[kind] += 1
            t0 = perf()
            try:
                return fn(*args, **kwargs)
            finally:
                self.seconds[kind] += perf() - t0
                self.depth[kind] = 0

        return timed


def timer_cost_s(samples: int = 200_000) -> float:
    """What one timed call costs beyond the call itself [s]: a wrapped no-op against the bare no-op, the
    fastest of five rounds.  The part of it outside a timer's own interval lands in the row of its caller."""
    def noop(*args: Any) -> None:
        return None

    wrapped, best = Clock().wrap("x", noop), float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(samples):
            noop(1)
        t1 = time.perf_counter()
        for _ in range(samples):
            wrapped(1)
        best = min(best, (time.perf_counter() - t1 - (t1 - t0)) / samples)
    return best


@contextmanager
def patched(owner: Any, name: str, value: Any) -> Iterator[None]:
    old = owner.__dict__[name]
    setattr(owner, name, value)
    try:
        yield
    finally:
        setattr(owner, name, old)


def _time_blocks(clock: Clock, adapter: type) -> Callable:
    """``adapter.ensure_block`` that times every public method the block's own class defines (the pure model);
    the methods stay timed after the run."""
    original, timed_classes = vars(adapter)["ensure_block"], set()

    def ensure_block(self: Any) -> Any:
        block = original(self)
        cls = type(block)
        if cls not in timed_classes:
            timed_classes.add(cls)
            for name, fn in list(vars(cls).items()):
                if inspect.isfunction(fn) and not name.startswith("_") and name not in ("get_state", "set_state"):
                    setattr(cls, name, clock.wrap("models", fn))
        return block

    return ensure_block


def _time_fmi_calls(clock: Clock) -> Callable:
    """``CompiledSchedule.__init__`` that wraps each raw FMI function pointer the plan calls in a timer (the
    schedule in Python), or has the C loop time its FMI calls itself (:class:`NativeSchedule`: read after the run
    by :func:`_time_native_calls`, no timer cost of ours to subtract)."""
    original = schedule_module.CompiledSchedule.__init__

    def init(self: Any, alg: Any) -> None:
        original(self, alg)
        if isinstance(self, NativeSchedule):
            return
        for fmi in self.fmis.values():
            fmi.do_step = clock.wrap("fmi", fmi.do_step)
        unique = {id(op): op for program in self.programs for op in program}  # phases share operations
        for op in unique.values():
            if isinstance(op, schedule_module._Transfer):
                op.function = clock.wrap("fmi", op.function)

    return init


def _time_native_calls(clock: Clock) -> Callable:
    """``NativeSchedule.load`` (after its set-up, before the first tick) that turns its C timers on."""
    original = NativeSchedule.load

    def load(self: Any) -> None:
        original(self)
        self.time_calls(True)
        clock.native.append(self)

    return load


def add_native_calls(clock: Clock) -> None:
    """Add the FMI calls the C step loops timed to the clock's ``fmi`` kind (``fmi_calls``: all FMI calls)."""
    clock.calls.setdefault("fmi", 0)
    clock.seconds.setdefault("fmi", 0.0)
    clock.calls["fmi_calls"] = clock.calls["fmi"]
    for schedule in clock.native:
        clock.seconds["fmi"] += schedule.call_seconds()
        clock.calls["fmi_calls"] += sum(f.n_set + f.n_get + f.n_do_step for f in schedule.c_fmus)
        schedule.time_calls(False)


def shipped(module: str) -> list[Any]:
    """The copies of our module ``module`` the FMUs loaded into this process: every FMU ships our packages under a
    package of its build's own name (fmus/shipping.py), imported once per process by the first FMU."""
    return [m for name, m in sys.modules.items() if name.endswith("." + module)]


def slave_classes() -> list[type]:
    """The FMUs' slave classes loaded into this process (every FMU script's ``Fmi2Slave`` subclass)."""
    from pythonfmu import Fmi2Slave
    found = Fmi2Slave.__subclasses__()
    if not found:
        raise RuntimeError("no FMU script is loaded: instrumented_run needs a warm-up run first")
    return found


def instrumented_run(run: Callable[[], Any]) -> tuple[Any, Clock]:
    """``run()`` (after a warm-up run loaded the FMUs' modules) with the timers in place; returns its result and
    the seconds per kind (plus the step loop's).

    The kinds nest as the calls do with coopfmu's binary: ``fmi`` (each raw FMI call of the master: ctypes, our C,
    fmus/bridge.py) holds ``adapters`` (what bridge.py calls on the slave and the adapter, :data:`SLAVE_ENTRIES`,
    :data:`ADAPTER_ENTRIES`), which holds ``models`` (the pure block's own methods)."""
    clock = Clock()
    with ExitStack() as stack:
        for cls in slave_classes():
            for name in SLAVE_ENTRIES:
                if name in vars(cls):
                    stack.enter_context(patched(cls, name, clock.wrap("adapters", vars(cls)[name])))
        for module in shipped("fmus.adapter"):
            for name in ADAPTER_ENTRIES:
                stack.enter_context(patched(module.Adapter, name, clock.wrap("adapters", vars(module.Adapter)[name])))
            stack.enter_context(patched(module.Adapter, "ensure_block", _time_blocks(clock, module.Adapter)))
        stack.enter_context(patched(schedule_module.CompiledSchedule, "__init__", _time_fmi_calls(clock)))
        stack.enter_context(patched(NativeSchedule, "load", _time_native_calls(clock)))
        stack.enter_context(patched(Recorder, "step_complete", clock.wrap("recording", Recorder.step_complete)))
        stack.enter_context(patched(_Execution, "step_loop", clock.wrap("loop", _Execution.step_loop)))
        result = run()
    add_native_calls(clock)
    return result, clock


def breakdown(seconds: dict[str, float], calls: dict[str, int], cost_s: float) -> dict[str, float]:
    """Seconds per row of the table from the nested timers, each row less the cost of the timers of the calls
    it makes (``calls`` of each kind times ``cost_s``): model calls are made by the adapters, adapter calls
    inside the FMI boundary, FMI calls by the master."""
    return {ROWS[0]: seconds["loop"] - seconds["recording"] - seconds["fmi"] - calls["fmi"] * cost_s,
            ROWS[1]: seconds["recording"],
            ROWS[2]: seconds["fmi"] - seconds["adapters"] - calls["adapters"] * cost_s,
            ROWS[3]: seconds["adapters"] - seconds["models"] - calls["models"] * cost_s,
            ROWS[4]: seconds["models"]}


def loop_seconds(run: Callable[[], Any]) -> float:
    """Wall time of ``run()``'s step loop alone (one timer around it)."""
    clock = Clock()
    with patched(_Execution, "step_loop", clock.wrap("loop", _Execution.step_loop)):
        run()
    return clock.seconds["loop"]


def paired(args: argparse.Namespace, cosim: Callable[[bool], Any], reference: Callable[[], Any]) -> dict[str, float]:
    """Fastest of ``--repeats`` alternated runs: the reference and the step loop of each exchange [s]."""
    best = {"reference": float("inf"), **{name: float("inf") for name in EXCHANGES}}
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        reference()
        best["reference"] = min(best["reference"], time.perf_counter() - t0)
        for name, (compiled, native) in EXCHANGES.items():
            with patched(FixedStepAlgorithm, "compiled", compiled), patched(FixedStepAlgorithm, "native", native):
                best[name] = min(best[name], loop_seconds(lambda: cosim(False)))
    return best


#: the measured process: the command's process (``process_main``, as ``python -m coopfmu``) after the CLI's imports,
#: timed from the interpreter's start
_PROCESS = """import sys, time
t0 = time.perf_counter()
from coopfmu import cli
print("imports_s", time.perf_counter() - t0, file=sys.stderr)
cli.process_main()
"""


def process_figures(args: argparse.Namespace, fmu_dir: Path, tmp: Path, plot: Callable[[Path], Any]
                    ) -> dict[str, float]:
    """The whole ``coopfmu run circle`` process [s] (start to exit, FMUs built) and its parts: the imports, the
    start-up before the first step (building check, SSP, instantiation, initialization: the summary's
    ``fmu_build_wall_time_s``, ``ssp_write_wall_time_s``, ``init_wall_time_s``), the step loop, the plots as the
    process drew them (``plots_wall_time_s``: with plot workers the wait for them after the summary) and timed apart
    (in this process, from the same run's results.csv: their cost on one core), and the rest (interpreter start, the
    scenario's imports, ending, summary, exit)."""
    out = tmp / "process"
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", _PROCESS, "run", "circle", "--controller", args.controller,
                           "--stop-time", repr(args.stop_time), "--fmu-dir", str(fmu_dir), "--out", str(out)],
                          check=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, encoding="utf-8")
    whole = time.perf_counter() - t0
    imports = float(proc.stderr.split("imports_s")[-1].split()[0])
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    t0 = time.perf_counter()
    apart = tmp / "plots_apart"
    apart.mkdir()
    shutil.copyfile(out / "results.csv", apart / "results.csv")  # the plots read it, as the CLI's do
    plot(apart)
    plots = time.perf_counter() - t0
    startup = summary["fmu_build_wall_time_s"] + summary["ssp_write_wall_time_s"] + summary["init_wall_time_s"]
    loop = summary["wall_time_s"] - summary["init_wall_time_s"]
    drawn = summary["plots_wall_time_s"]
    return {"whole process": whole, "  imports of the CLI": imports,
            "  start-up before the first step (FMUs built; after the imports)": startup,
            "  step loop (and the master's ending)": loop,
            f"  plots: the wait for them ({summary['plots_drawn_by']})": drawn,
            "  the rest (interpreter start, scenario imports and summary, exit)": whole - imports - startup - loop - drawn,
            "plots timed apart (in this process, one core)": plots}


def _process_s(tree: Path, fmu_dir: Path, out: Path, args: argparse.Namespace) -> float:
    """Wall time of one whole ``coopfmu run circle`` process running the code of ``tree``."""
    env = {**os.environ, "PYTHONPATH": str(tree)}  # before the editable install's finder on the import path
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "coopfmu", "run", "circle", "--controller", args.controller,
                    "--stop-time", repr(args.stop_time), "--fmu-dir", str(fmu_dir), "--out", str(out)],
                   check=True, stdout=subprocess.DEVNULL, env=env, cwd=tree)
    return time.perf_counter() - t0


def against(args: argparse.Namespace, fmu_dir: Path, tmp: Path) -> None:
    """The whole process of this tree and of revision ``args.against``, alternated (FMUs built beforehand)."""
    old = export_revision(args.against, tmp / "trees")
    old_fmus = tmp / "old_fmus"
    subprocess.run([sys.executable, "-m", "coopfmu", "build", "--out", str(old_fmus)], check=True,
                   stdout=subprocess.DEVNULL, env={**os.environ, "PYTHONPATH": str(old)}, cwd=old)
    best = {"this": float("inf"), "old": float("inf")}
    for k in range(args.repeats):
        best["this"] = min(best["this"], _process_s(ROOT, fmu_dir, tmp / f"this_{k}", args))
        best["old"] = min(best["old"], _process_s(old, old_fmus, tmp / f"old_{k}", args))
    print(f"whole `coopfmu run circle` process, plots included (fastest of {args.repeats} alternated): "
          f"this tree {best['this']:.2f} s, {describe_revision(args.against)} {best['old']:.2f} s: "
          f"{best['old'] / best['this']:.2f}x faster")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--controller", default="proposed", choices=["baseline", "proposed"])
    parser.add_argument("--stop-time", type=float, default=13.005)
    parser.add_argument("--repeats", type=int, default=2, help="alternated plain runs of each side")
    parser.add_argument("--no-process", action="store_true", help="skip the whole-process measurement")
    parser.add_argument("--exchange", type=float, nargs="+", default=[0.001],
                        help="plant/contact exchange steps of the coupling error [s]")
    parser.add_argument("--stiffness", type=float, default=None, help="k_n = k_t [N/m] (default: parameter file)")
    parser.add_argument("--algorithm", nargs="+", default=[None], choices=["gauss-seidel", "jacobi"],
                        help="master algorithms of the coupling error (default: the scenario's)")
    parser.add_argument("--against", help="git revision whose whole process to compare with (e.g. bf20c29)")
    args = parser.parse_args()
    sc = get_scenario("circle")
    base = {"controller.variant": args.controller}
    if args.stiffness is not None:
        base.update({"object.normal_stiffness_N_per_m": args.stiffness,
                     "object.tangential_stiffness_N_per_m": args.stiffness})
    params = sc.load_params(base)
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        fmu_dir = tmp / "fmus"
        build_all(fmu_dir)

        def cosim(plots: bool, p: Any = params, algorithm: str | None = None, keep_columns: bool = False) -> Any:
            return run_cosim(sc, p, tmp / "run", fmu_dir, args.stop_time, algorithm=algorithm, progress=False,
                             plots=plots, overwrite=True, keep_columns=keep_columns)

        cosim(False)  # warm-up: imports, the first FMU extraction
        best = paired(args, cosim, lambda: sc.run_reference(params, None, args.stop_time))
        result, clock = instrumented_run(lambda: cosim(False))
        report(args, best, clock, round(args.stop_time / result.summary["base_step_size"]))
        if not args.no_process:
            print("the whole `coopfmu run circle` process (FMUs built):")
            figures = process_figures(args, fmu_dir, tmp, lambda d: sc.plot_run(d, params))  # as the CLI: from results.csv
            for name, s in figures.items():
                print(f"  {name:70s} {s:7.2f} s")
        if args.against:
            against(args, fmu_dir, tmp)
        reference = sc.run_reference(params, None, args.stop_time)
        for exchange, algorithm in [(e, a) for e in args.exchange for a in args.algorithm]:
            p = sc.load_params({**base, "cosimulation.plant_contact_step_s": exchange})
            coupling(p, cosim(False, p, algorithm, keep_columns=True), reference, exchange)


def coupling(p: Any, cosim: Any, reference: Any, exchange: float) -> None:
    """The co-simulation's coupling error against the reference, per robot."""
    print(f"coupling ({cosim.summary['algorithm']}, exchange {exchange * 1e3:g} ms):")
    for robot in p.robot_names:
        i = p.robot(robot).index
        lam = sig.column(sig.CONTACT_COMPONENT, sig.contact_port(i, "lambda"))
        tip = [sig.column(sig.plant_component(robot), v) for v in sig.axes("ee")]
        d_lam = cosim.columns[lam] - reference.series[lam]
        d_tip = np.linalg.norm(np.column_stack([cosim.columns[n] - reference.series[n] for n in tip]), axis=1)
        print(f"    {robot}: normal force RMS diff {np.sqrt(np.mean(d_lam ** 2)):.2e} N "
              f"(max {np.max(np.abs(d_lam)):.2e}),  tool tip RMS diff {np.sqrt(np.mean(d_tip ** 2)) * 1e3:.2e} mm")


def report(args: argparse.Namespace, best: dict[str, float], clock: Clock, ticks: int) -> None:
    us = 1e6 / ticks
    print(f"circle, {args.controller}, {args.stop_time} s simulated, {ticks} ticks of 1 ms "
          f"(fastest of {args.repeats} alternated runs)")
    for name in ("reference", *EXCHANGES):
        label = "fused reference" if name == "reference" else f"step loop, {name}"
        print(f"  {label:45s} {best[name] * us:7.1f} µs/tick   real-time factor {args.stop_time / best[name]:6.2f}"
              f"   / reference {best[name] / best['reference']:5.2f}")
    seconds, cost = clock.seconds, timer_cost_s()
    timed = sum(n for kind, n in clock.calls.items() if kind not in ("loop", "fmi_calls"))
    parts = breakdown(seconds, clock.calls, cost)
    loop = sum(parts.values())
    print(f"one instrumented run (compiled exchange, in C): loop {seconds['loop'] * us:.1f} µs/tick with {timed / ticks:.1f} "
          f"timed calls per tick at {cost * 1e6:.2f} µs each; without them {loop * us:.1f} µs/tick:")
    for name, s in parts.items():
        print(f"  {name:45s} {s * us:7.1f} µs/tick   {100 * s / loop:5.1f} %")
    negative = [name for name, s in parts.items() if s < 0.0]
    if negative:
        print(f"  INCONSISTENT: negative rows {negative} (a timer misses calls of its kind)")
    boundary = parts[ROWS[2]]
    print(f"  FMI boundary: {100 * boundary / loop:.1f} % of the step loop (issue 15's target <= 5 %), "
          f"{clock.calls['fmi_calls'] / ticks:.1f} FMI calls per tick at {1e6 * boundary / clock.calls['fmi_calls']:.2f} µs "
          "each")


if __name__ == "__main__":
    main()
