"""Speed of the monolithic reference (coopfmu.scenarios.circle.reference) and where its time goes.

    python benchmarks/bench_reference.py [--stop-time 13.005] [--repeat 1] [--no-breakdown]

For each controller (baseline, proposed) over the full task (13.005 s, 1445 samples), in one process:

1. a plain run: wall time (``time.perf_counter``) and main-thread CPU time (``time.thread_time``; it does
   not count BLAS worker threads nor time the process spends descheduled, so it does not depend on how
   OpenBLAS/OpenMP threads are configured or on other load), per simulated second, and the real-time
   factor (simulated time / wall time);
2. an instrumented run of the same task: every Pinocchio call, the contact model, the arm right-hand-side
   helpers, the coupled right-hand side, the RK4 step, the controllers, the trajectory references and the
   observers are wrapped by an exclusive-time stack timer (a nested call pauses its caller's clock), with
   Pinocchio calls split by who makes them (plant ODE, controllers). The wrappers cost about as much as a
   Pinocchio call; that cost is calibrated on a no-op with the same wrappers and taken out of each
   category and its caller. The shares are ratios, not absolute claims.

Nothing is asserted; the environment is left alone (thread settings are printed, never changed).
"""
from __future__ import annotations

import argparse
import functools
import math
import os
import sys
import time
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import pinocchio as pin  # noqa: E402

import coopfmu.scenarios.circle.reference as reference  # noqa: E402
from controller.hybrid import HybridController  # noqa: E402
from controller.trajectory import CircleTask  # noqa: E402
from coopfmu.scenarios import get_scenario  # noqa: E402
from observer.velocity import VelocityObserver  # noqa: E402
from plant.arm import ArmDynamics  # noqa: E402
from plant.contact import ContactModel  # noqa: E402

PINOCCHIO_FUNCTIONS = ("aba", "rnea", "crba", "computeFrameJacobian", "computeJointJacobians",
                       "computeJointJacobiansTimeVariation", "getFrameJacobian", "getFrameJacobianTimeVariation",
                       "forwardKinematics", "updateFramePlacement", "updateFramePlacements",
                       "computeGeneralizedGravity", "computeCoriolisMatrix", "computePotentialEnergy")

PINOCCHIO_PLANT = "Pinocchio calls: plant ODE (Jacobian + ABA)"
PINOCCHIO_CONTROL = "Pinocchio calls: controllers' nominal model + references"
PINOCCHIO_OTHER = "Pinocchio calls: other (setup, reachability check, sampling)"
ARM = "arm RHS helpers (float math, conversions)"
RHS = "coupled RHS glue (J^T F, state packing)"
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
    """Install and remove the wrappers (class and module attributes, restored afterwards)."""

    def __init__(self, timer: StackTimer):
        self.timer = timer
        self._saved: list[tuple[object, str, object]] = []

    def _patch(self, owner, name: str, category: str | None) -> None:
        original = getattr(owner, name)
        self._saved.append((owner, name, original))
        setattr(owner, name, self.timer.wrap(original, category))

    def install(self) -> None:
        for name in PINOCCHIO_FUNCTIONS:
            if hasattr(pin, name):
                self._patch(pin, name, None)
        for owner, name, category in (
                (ArmDynamics, "tip_floats", ARM), (ArmDynamics, "derivative_floats", ARM),
                (ContactModel, "evaluate_floats", CONTACT), (ContactModel, "slip_flag", CONTACT),
                (HybridController, "outputs", CONTROLLERS), (HybridController, "update", CONTROLLERS),
                (CircleTask, "robot_reference_floats", TRAJECTORY), (CircleTask, "check_reachable", CHECK),
                (VelocityObserver, "outputs", OBSERVERS), (VelocityObserver, "update", OBSERVERS),
                (reference, "rk4_step", RK4)):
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


def plain_run(params, stop: float) -> tuple[float, float, dict]:
    wall0, cpu0 = time.perf_counter(), time.thread_time()
    result = reference.run_reference(params, stop_time_s=stop)
    return time.perf_counter() - wall0, time.thread_time() - cpu0, result.summary


def instrumented_run(params, stop: float) -> tuple[float, StackTimer]:
    timer = StackTimer(CONTEXT)
    inst = Instrumentation(timer)
    inst.install()
    try:
        timer.enter(REST)
        wall0 = time.perf_counter()
        reference.run_reference(params, stop_time_s=stop)
        wall = time.perf_counter() - wall0
        timer.leave()
    finally:
        inst.remove()
    return wall, timer


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--stop-time", type=float, default=None, help="simulated time [s] (default: cell.stop_time_s)")
    parser.add_argument("--repeat", type=int, default=1, help="plain runs per controller (the fastest is shown)")
    parser.add_argument("--no-breakdown", action="store_true", help="skip the instrumented run")
    args = parser.parse_args(argv)

    threads = {k: os.environ.get(k, "(unset)") for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    print(f"python {sys.version.split()[0]}, pinocchio {pin.__version__}, thread settings {threads}, "
          f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    cost = wrapper_cost_s() if not args.no_breakdown else {}
    for controller in ("baseline", "proposed"):
        params = get_scenario("circle").load_params({"controller.variant": controller})
        stop = float(args.stop_time if args.stop_time is not None else params["cell"]["stop_time_s"])
        h = params["cell"]["sample_time_s"]
        n_sub = max(1, math.ceil(h / params["simulation"]["internal_step_s"] * (1.0 - 1e-9)))
        runs = [plain_run(params, stop) for _ in range(max(1, args.repeat))]
        wall, cpu, summary = min(runs, key=lambda r: r[0])
        print(f"\n== {controller}: {stop:.3f} s simulated, {round(stop / h)} samples of {h * 1e3:g} ms, "
              f"RK4 step {h / n_sub * 1e3:.3g} ms")
        print(f"   plain run: wall {wall:.3f} s = {wall / stop * 1e3:.1f} ms per simulated s, real-time factor "
              f"{stop / wall:.2f}x; main-thread CPU {cpu:.3f} s = {cpu / stop * 1e3:.1f} ms per simulated s "
              f"({stop / cpu:.2f}x)" + (f" [fastest of {len(runs)}]" if len(runs) > 1 else ""))
        print("   force index (A465, A255): " + ", ".join(f"{r['force_index_n']:.4f} N"
                                                          for r in summary["robots"].values()))
        if args.no_breakdown:
            continue
        iwall, timer = instrumented_run(params, stop)
        times = corrected(timer, cost)
        total = sum(times.values())
        n_calls = sum(n for c, n in timer.calls.items() if c != REST)
        calib = "; ".join(f"{'Pinocchio' if k else 'other'} {a * 1e9:.0f} + {b * 1e9:.0f} ns"
                          for k, (a, b) in sorted(cost.items()))
        print(f"   instrumented run: wall {iwall:.3f} s, {n_calls} timed calls; less the wrapper cost "
              f"(callee + caller per call: {calib}) {total:.3f} s")
        for cat in sorted(times, key=times.get, reverse=True):
            print(f"     {100 * times[cat] / total:5.1f} %  {times[cat]:7.3f} s  {timer.calls[cat]:8d} calls  {cat}")
        shares = {label: sum(t for c, t in times.items() if c.startswith(prefixes)) for label, prefixes in GROUPS}
        print("   summary: " + "; ".join(f"{k} {100 * v / total:.0f} %" for k, v in shares.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
