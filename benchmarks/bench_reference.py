"""Speed of the monolithic reference (coopfmu.scenarios.circle.reference), against another revision, and where
its time goes.

    python benchmarks/bench_reference.py [--against REV] [--stop-time 13.005] [--repeat 3] [--no-breakdown]
    python benchmarks/bench_reference.py --against REV --callgrind [--stop-time 1.503]

For each controller (baseline, proposed) over the full task (13.005 s, 1445 samples of 9 ms, 13 005 RK4 steps
of 1 ms: the "ticks"), in one process:

1. plain runs of ``run_reference``, alternating between this tree and, with ``--against REV``, the tree of git
   revision REV (exported and imported beside this one, ``revision_trees.py``; each tree loads the same file
   values with its own construction, ``tree_blocks.py``, and runs its own reference entry point): per tick,
   the wall time of the whole call (set-up, reachability check, run), its main-thread CPU time
   (``time.thread_time``: it does not count BLAS worker threads nor time the process spends descheduled) and
   the wall time of the run loop alone (the ``wall_time_s`` that ``coopfmu reference`` writes into
   summary.json); the real-time factors; the ratios this tree / REV (medians of ``--repeat`` runs); and
   whether the two trees' results are bit-identical (else the largest absolute and relative difference per
   column);
2. an instrumented run of this tree: every Pinocchio call, the contact model, the arm right-hand-side
   helpers, the coupled right-hand side, the RK4 step, the controllers, the trajectory references and the
   observers are wrapped by an exclusive-time stack timer (a nested call pauses its caller's clock), with
   Pinocchio calls split by who makes them (plant ODE, controllers). The wrappers cost about as much as a
   Pinocchio call; that cost is calibrated on a no-op with the same wrappers and taken out of each
   category and its caller. The shares are ratios, not absolute claims.

With ``--callgrind`` each tree runs ``run_reference`` once per controller under valgrind's callgrind and the
script prints instructions per tick (repeatable on a loaded machine) instead.

Nothing is asserted; the environment is left alone (thread settings are printed, never changed).
"""
from __future__ import annotations

import argparse
import functools
import math
import os
import statistics
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import pinocchio as pin

from revision_trees import callgrind_counts, describe_revision, measured
from tree_blocks import DictConstruction, tree_at

CONTROLLERS_VARIANTS = ("baseline", "proposed")
THIS = "this tree"

PINOCCHIO_FUNCTIONS = ("aba", "rnea", "crba", "computeFrameJacobian", "computeJointJacobians",
                       "computeJointJacobiansTimeVariation", "getFrameJacobian", "getFrameJacobianTimeVariation",
                       "forwardKinematics", "updateFramePlacement", "updateFramePlacements",
                       "computeGeneralizedGravity", "computeCoriolisMatrix", "computePotentialEnergy")

PINOCCHIO_PLANT = "Pinocchio calls: plant ODE (Jacobian + ABA)"
PINOCCHIO_CONTROL = "Pinocchio calls: controllers' nominal model + references"
PINOCCHIO_OTHER = "Pinocchio calls: other (setup, reachability check, sampling)"
ARM = "arm RHS helpers (float math, J^T F, Pinocchio inputs)"
RHS = "coupled RHS glue (state slicing and packing)"
RK4 = "integrator: RK4 stage combination"
CONTACT = "contact + object model"
CONTROLLERS = "controllers (hybrid law)"
TRAJECTORY = "trajectory references (path, IK, J^-1)"
CHECK = "trajectory: reachability check before the run"
OBSERVERS = "observers"
REST = "rest: sampling, logging, setup, Python glue"
CONTEXT = {ARM: PINOCCHIO_PLANT, RHS: PINOCCHIO_PLANT, CONTROLLERS: PINOCCHIO_CONTROL, TRAJECTORY: PINOCCHIO_CONTROL}
GROUPS = (("robot dynamics (Pinocchio calls)", ("Pinocchio",)), ("contact + object", (CONTACT,)),
          ("controllers + trajectory + observers", (CONTROLLERS, TRAJECTORY, CHECK, OBSERVERS)),
          ("integrator, RHS glue and the rest", (ARM, RHS, RK4, REST)))


class StackTimer:
    """Exclusive wall time per category: time is charged to the innermost active category.

    ``wrap(fn, None)`` wraps a Pinocchio call: it is charged to ``context[caller's category]``.
    """

    def __init__(self, context: dict[str, str] | None = None) -> None:
        self.exclusive: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)
        self.children: dict[tuple[str, bool], int] = defaultdict(int)   # (caller, callee is Pinocchio)
        self.stack: list[str] = []
        self.context = context or {}
        self._last = [time.perf_counter()]

    def enter(self, category: str) -> None:
        now = time.perf_counter()
        if self.stack:
            self.exclusive[self.stack[-1]] += now - self._last[0]
        self.stack.append(category)
        self.calls[category] += 1
        self._last[0] = now

    def leave(self) -> None:
        now = time.perf_counter()
        self.exclusive[self.stack.pop()] += now - self._last[0]
        self._last[0] = now

    def wrap(self, fn, category: str | None):
        """``fn`` timed under ``category`` (``None``: a Pinocchio call). Needs an entered outer category."""
        stack, exclusive, calls, children, last = self.stack, self.exclusive, self.calls, self.children, self._last
        context, clock, pinocchio = self.context, time.perf_counter, category is None

        @functools.wraps(fn)
        def timed(*args, **kwargs):
            now = clock()
            parent = stack[-1]
            exclusive[parent] += now - last[0]
            children[parent, pinocchio] += 1
            cat = context.get(parent, PINOCCHIO_OTHER) if pinocchio else category
            stack.append(cat)
            calls[cat] += 1
            last[0] = now
            try:
                return fn(*args, **kwargs)
            finally:
                now = clock()
                exclusive[stack.pop()] += now - last[0]
                last[0] = now

        return timed


class Instrumentation:
    """Install and remove the wrappers in the modules ``m`` of one tree (class and module attributes, restored
    afterwards)."""

    def __init__(self, timer: StackTimer, m: dict):
        self.timer = timer
        self.m = m
        self._saved: list[tuple[object, str, object]] = []

    def _patch(self, owner, name: str, category: str | None) -> None:
        original = getattr(owner, name)
        self._saved.append((owner, name, original))
        setattr(owner, name, self.timer.wrap(original, category))

    def install(self) -> None:
        m = self.m
        arm, contact = m["plant.arm"].ArmDynamics, m["plant.contact"].ContactModel
        reference = m["coopfmu.scenarios.circle.reference"]
        hybrid, task = m["controller.hybrid"].HybridController, m["controller.trajectory"].CircleTask
        observer = m["observer.velocity"].VelocityObserver
        for name in PINOCCHIO_FUNCTIONS:
            if hasattr(pin, name):
                self._patch(pin, name, None)
        for owner, name, category in (
                (arm, "jacobian_floats", ARM), (arm, "tip_floats", ARM), (arm, "derivative_floats", ARM),
                (contact, "derivative_floats", CONTACT), (contact, "evaluate_floats", CONTACT),
                (contact, "slip_flag", CONTACT),
                (hybrid, "outputs", CONTROLLERS), (hybrid, "update", CONTROLLERS),
                (task, "robot_reference_floats", TRAJECTORY), (task, "check_reachable", CHECK),
                (observer, "outputs", OBSERVERS), (observer, "update", OBSERVERS),
                (reference, "rk4_step_floats", RK4)):
            self._patch(owner, name, category)
        original_rhs = reference.CircleReference._rhs
        wrap = self.timer.wrap

        def rhs(sim, held):
            return wrap(original_rhs(sim, held), RHS)

        self._saved.append((reference.CircleReference, "_rhs", original_rhs))
        reference.CircleReference._rhs = rhs

    def remove(self) -> None:
        while self._saved:
            owner, name, original = self._saved.pop()
            setattr(owner, name, original)


def wrapper_cost_s(repeats: int = 200_000) -> dict[bool, tuple[float, float]]:
    """{Pinocchio wrapper?: (callee share, caller share)} [s] of one wrapped call beyond the call itself,
    calibrated on a no-op with the same wrapper (best of 5)."""
    out = {}
    for pinocchio in (False, True):
        best = (math.inf, math.inf)
        for _ in range(5):
            timer = StackTimer({"outer": "x"})

            def noop(a, b, c, d, e, f=None):   # the timed calls take 2 to 6 arguments
                return None

            wrapped = timer.wrap(noop, None if pinocchio else "x")
            t0 = time.perf_counter()
            for _ in range(repeats):
                noop(1, 2, 3, 4, 5)
            direct = time.perf_counter() - t0
            timer.enter("outer")
            for _ in range(repeats):
                wrapped(1, 2, 3, 4, 5)
            timer.leave()
            callee = timer.exclusive["x"] / repeats
            caller = max(0.0, (timer.exclusive["outer"] - direct) / repeats)
            if callee + caller < sum(best):
                best = (callee, caller)
        out[pinocchio] = best
    return out


def corrected(timer: StackTimer, cost: dict[bool, tuple[float, float]]) -> dict[str, float]:
    """Exclusive times less the calibrated wrapper cost: the callee share of each call it received and the
    caller share of each timed call it made."""
    out = {cat: t - timer.calls[cat] * cost[cat.startswith("Pinocchio")][0] for cat, t in timer.exclusive.items()}
    for (cat, pinocchio), n in timer.children.items():
        out[cat] -= n * cost[pinocchio][1]
    return {cat: max(0.0, t) for cat, t in out.items()}


def plain_run(tree: DictConstruction, params, stop: float) -> dict:
    """One ``run_reference`` of ``tree``: wall and main-thread CPU time of the call [s], the run loop's wall time
    [s], the logged data and the summary."""
    wall0, cpu0 = time.perf_counter(), time.thread_time()
    result = tree.run_reference(params, stop)
    wall, cpu = time.perf_counter() - wall0, time.thread_time() - cpu0
    return {"wall": wall, "cpu": cpu, "loop": result.summary["wall_time_s"], "data": result.data,
            "columns": result.columns, "summary": result.summary}


def instrumented_run(m: dict, params, stop: float) -> tuple[float, StackTimer]:
    timer = StackTimer(CONTEXT)
    inst = Instrumentation(timer, m)
    inst.install()
    try:
        timer.enter(REST)
        wall0 = time.perf_counter()
        m["coopfmu.scenarios.circle.reference"].run_reference(params, stop_time_s=stop)
        wall = time.perf_counter() - wall0
        timer.leave()
    finally:
        inst.remove()
    return wall, timer


def differences(a: dict, b: dict) -> str:
    """'bit-identical', or the columns whose values differ with their largest absolute and relative difference."""
    if a["columns"] != b["columns"] or a["data"].shape != b["data"].shape:
        return "different columns or sample counts"
    if a["data"].tobytes() == b["data"].tobytes():
        return "bit-identical"
    diff = np.abs(a["data"] - b["data"])
    scale = np.maximum(np.abs(a["data"]), np.abs(b["data"]))
    rel = np.where(scale > 0, diff / np.where(scale > 0, scale, 1.0), 0.0)
    cols = ["time", *a["columns"]]
    worst = sorted(range(len(cols)), key=lambda j: -rel[:, j].max())
    return "differ: " + "; ".join(f"{cols[j]} abs {diff[:, j].max():.3g} rel {rel[:, j].max():.3g}"
                                  for j in worst[:5] if diff[:, j].max() > 0)


def tick_count(params, stop: float) -> int:
    """RK4 steps of the run: samples times internal steps per sample."""
    h = params["cell"]["sample_time_s"]
    n_sub = max(1, math.ceil(h / params["simulation"]["internal_step_s"] * (1.0 - 1e-9)))
    return round(stop / h) * n_sub


def callgrind_child(rev: str | None, stop: float | None) -> None:
    """Under callgrind: one measured run_reference per controller of one tree."""
    with tempfile.TemporaryDirectory() as folder:
        tree = tree_at(rev, Path(folder))
        for controller in CONTROLLERS_VARIANTS:
            params = tree.load({"controller.variant": controller})
            measured(lambda p: tree.run_reference(p, stop), [params])


def print_breakdown(m: dict, params, stop: float, cost) -> None:
    iwall, timer = instrumented_run(m, params, stop)
    times = corrected(timer, cost)
    total = sum(times.values())
    n_calls = sum(n for c, n in timer.calls.items() if c != REST)
    calib = "; ".join(f"{'Pinocchio' if k else 'other'} {a * 1e9:.0f} + {b * 1e9:.0f} ns"
                      for k, (a, b) in sorted(cost.items()))
    print(f"   instrumented run ({THIS}): wall {iwall:.3f} s, {n_calls} timed calls; less the wrapper cost "
          f"(callee + caller per call: {calib}) {total:.3f} s")
    for cat in sorted(times, key=times.get, reverse=True):
        print(f"     {100 * times[cat] / total:5.1f} %  {times[cat]:7.3f} s  {timer.calls[cat]:8d} calls  {cat}")
    shares = {label: sum(t for c, t in times.items() if c.startswith(prefixes)) for label, prefixes in GROUPS}
    print("   summary: " + "; ".join(f"{k} {100 * v / total:.0f} %" for k, v in shares.items()))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--against", help="git revision to compare with (e.g. bf20c29, main, HEAD~1)")
    parser.add_argument("--stop-time", type=float, default=None,
                        help="simulated time [s] (default: cell.stop_time_s; 1.503 with --callgrind)")
    parser.add_argument("--repeat", type=int, default=3, help="plain runs per tree and controller (median shown)")
    parser.add_argument("--no-breakdown", action="store_true", help="skip the instrumented run")
    parser.add_argument("--callgrind", action="store_true", help="instructions per tick under valgrind instead of time")
    parser.add_argument("--callgrind-child", help=argparse.SUPPRESS)   # "this tree" or a revision
    args = parser.parse_args(argv)
    if args.callgrind_child:
        callgrind_child(None if args.callgrind_child == THIS else args.callgrind_child, args.stop_time)
        return 0

    threads = {k: os.environ.get(k, "(unset)") for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    print(f"python {sys.version.split()[0]}, pinocchio {pin.__version__}, thread settings {threads}, "
          f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    with tempfile.TemporaryDirectory() as folder:
        revs = {THIS: None} | ({describe_revision(args.against): args.against} if args.against else {})
        trees = {label: tree_at(rev, Path(folder)) for label, rev in revs.items()}
        print("construction: " + "; ".join(f"{label}: {tree.api}" for label, tree in trees.items()))
        params = {label: {c: tree.load({"controller.variant": c}) for c in CONTROLLERS_VARIANTS}
                  for label, tree in trees.items()}
        if args.callgrind:
            stop = args.stop_time if args.stop_time is not None else 1.503
            print(f"instructions per tick (callgrind), {stop:.3f} s simulated, {' vs '.join(revs)}")
            counts = {label: callgrind_counts([sys.executable, __file__, "--callgrind-child", rev or THIS,
                                               "--stop-time", repr(stop)]) for label, rev in revs.items()}
            for k, controller in enumerate(CONTROLLERS_VARIANTS):
                ticks = tick_count(params[THIS][controller], stop)
                per_tick = [counts[label][k] / ticks for label in revs]
                ratio = f"  ratio {per_tick[0] / per_tick[1]:.3f}" if len(per_tick) == 2 else ""
                print(f"  {controller:9s} " + "  ".join(f"{v:9.0f}" for v in per_tick) + ratio
                      + " (whole run_reference call: set-up, reachability check, run)")
            return 0
        cost = wrapper_cost_s() if not args.no_breakdown else {}
        for controller in CONTROLLERS_VARIANTS:
            p0 = params[THIS][controller]
            stop = float(args.stop_time if args.stop_time is not None else p0["cell"]["stop_time_s"])
            ticks = tick_count(p0, stop)
            runs: dict[str, list[dict]] = {label: [] for label in trees}
            for _ in range(max(1, args.repeat)):
                for label, tree in trees.items():
                    runs[label].append(plain_run(tree, params[label][controller], stop))
            h = p0["cell"]["sample_time_s"]
            print(f"\n== {controller}: {stop:.3f} s simulated, {round(stop / h)} samples of {h * 1e3:g} ms, "
                  f"{ticks} ticks (RK4 steps of {stop / ticks * 1e3:.3g} ms); medians of {len(runs[THIS])} "
                  f"alternating runs")
            medians = {label: {key: statistics.median(r[key] for r in rs) for key in ("wall", "cpu", "loop")}
                       for label, rs in runs.items()}
            for label, med in medians.items():
                print(f"   {label:>22s}: whole call {med['wall'] / ticks * 1e6:6.1f} us/tick (RTF "
                      f"{stop / med['wall']:5.2f}), CPU {med['cpu'] / ticks * 1e6:6.1f} us/tick, run loop "
                      f"{med['loop'] / ticks * 1e6:6.1f} us/tick (RTF {stop / med['loop']:5.2f})")
            if len(trees) == 2:
                (now, old), other = medians.values(), list(trees)[1]
                print(f"   {'ratio this tree / ' + other:>22s}: whole call {now['wall'] / old['wall']:.3f}, "
                      f"CPU {now['cpu'] / old['cpu']:.3f}, run loop {now['loop'] / old['loop']:.3f}")
                print(f"   results: {differences(runs[THIS][-1], runs[other][-1])}")
            print("   force index (A465, A255): " + ", ".join(
                f"{r['force_index_n']:.4f} N" for r in runs[THIS][-1]["summary"]["robots"].values()))
            if not args.no_breakdown:
                print_breakdown(trees[THIS].m, p0, stop, cost)
    return 0


if __name__ == "__main__":
    sys.exit(main())
