"""Per-call cost of the two per-sample equation blocks: the contact model and the hybrid controller law.

    python benchmarks/bench_equations.py [--against REV [--whole-runs N]] [--rounds 31] [--calls 4000]

Times ``ContactModel.evaluate_floats`` (the innermost call of every simulation with the object; 56 358
calls per circle run) and ``HybridController.outputs`` (one per robot and sample) on fixed inputs that
visit every branch: contacts sticking, sliding at the Coulomb limit and separated; both controller
variants at rest and with perturbed inputs.

With ``--against REV`` the same two files as they are at git revision REV (``plant/contact.py``,
``controller/hybrid.py``) are loaded side by side under private module names, the rounds alternate
between the two versions, and the script prints the ratio of the median per-call times (this tree /
REV) and the largest difference of their results, all measured in one process. ``--whole-runs N`` adds
N alternating monolithic circle references per controller (13.005 s each) with this tree's and REV's
contact model and controller swapped into ``coopfmu.scenarios.circle.reference``: the median main-thread CPU time
(``time.thread_time``, which does not count time the process spends descheduled) and wall time of each,
and their ratios. Nothing is asserted.
"""
from __future__ import annotations

import argparse
import importlib.util
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from coopfmu.scenarios import get_scenario  # noqa: E402

FILES = {"contact": ("plant/contact.py", "plant"), "hybrid": ("controller/hybrid.py", "controller")}


def load_at_revision(rev: str, key: str, folder: Path):
    """The module ``FILES[key]`` as it is at ``rev``, imported as ``<package>._bench_<key>`` (so its
    relative imports resolve to this tree's siblings)."""
    rel, package = FILES[key]
    source = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:{rel}"], check=True,
                            capture_output=True, text=True, encoding="utf-8").stdout
    path = folder / f"{key}_{rev.replace('/', '_')}.py"
    path.write_text(source, encoding="utf-8")
    name = f"{package}._bench_{key}"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def contact_cases(contact_module, params):
    """(model, [(state, tips_x, tips_v)]) visiting stick, Coulomb-limited slide and separation."""
    model = contact_module.ContactModel(params.contact.object)
    state0, tips0 = model.initial_state()
    rng = np.random.default_rng(8)
    cases = []
    for k in range(24):
        state = state0 + np.concatenate([1e-4 * rng.normal(size=6), np.zeros(9)])
        state[6:12] += 1e-5 * rng.normal(size=6)
        state[6] = state[9] = 0.0
        tips = tips0 + 1e-4 * rng.normal(size=(2, 3))
        vel = 0.05 * rng.normal(size=(2, 3))
        if k % 4 == 1:    # sliding: a large tangential deflection, clipped at mu lambda
            state[7:9] -= 2e-3
        if k % 4 == 2:    # robot 2 separated from the face
            tips[1, 0] += 2e-3
        cases.append((state.tolist(), tips.reshape(6).tolist(), vel.reshape(6).tolist()))
    return model, cases


def controller_cases(hybrid_module, params_by_variant):
    """([controllers], [(controller index, inputs)]) for both variants and both robots."""
    ctrls, cases = [], []
    rng = np.random.default_rng(9)
    for variant, params in params_by_variant.items():
        for name in ("A465", "A255"):
            ctrl = hybrid_module.HybridController(params.robot(name).controller)
            ctrl.dF_N_s = 0.05 * rng.normal()
            ctrls.append(ctrl)
            for t in (0.3, 2.0, 5.5, 9.1):
                ref = ctrl.task.robot_reference(name, t)
                q = ref.q_d + 1e-3 * rng.normal(size=3)
                cases.append((len(ctrls) - 1, (t, q, 10.0 + rng.normal(), q + 1e-4 * rng.normal(size=3),
                                               ref.qd_dot + 0.01 * rng.normal(size=3),
                                               ref.qd_dot + 0.01 * rng.normal(size=3))))
    return ctrls, cases


def time_contact(model, cases, calls: int) -> float:
    evaluate = model.evaluate_floats
    n = len(cases)
    t0 = time.perf_counter()
    for k in range(calls):
        state, x, v = cases[k % n]
        evaluate(state, x, v)
    return (time.perf_counter() - t0) / calls


def time_controller(ctrls, cases, calls: int) -> float:
    n = len(cases)
    t0 = time.perf_counter()
    for k in range(calls):
        i, inputs = cases[k % n]
        ctrls[i].outputs(*inputs)
    return (time.perf_counter() - t0) / calls


def contact_results(model, cases) -> np.ndarray:
    out = []
    for state, x, v in cases:
        dstate, F, lam, delta, stick = model.evaluate_floats(state, x, v)
        out.extend([*dstate, *F, *lam, *delta, *stick])
    return np.array(out, float)


def controller_results(ctrls, cases) -> np.ndarray:
    out = []
    for i, inputs in cases:
        o = ctrls[i].outputs(*inputs)
        out.extend(np.concatenate([o.u_V, o.tau_cmd_N_m, o.qrdd_rad_s2, o.qr_dot_rad_s, o.s_o_rad_s,
                                   [o.delta_p_m, o.normal_force_cmd_N]]).tolist())
    return np.array(out, float)


def whole_run_times(versions: dict, params_by_variant: dict, runs: int) -> dict:
    """{label: {variant: (median CPU s, median wall s)}} of alternating reference runs with each version's
    ContactModel and HybridController in ``coopfmu.scenarios.circle.reference``."""
    import coopfmu.scenarios.circle.reference as reference
    names = ("ContactModel", "HybridController")
    saved = tuple(getattr(reference, n) for n in names)
    samples = {label: {v: [] for v in params_by_variant} for label in versions}
    try:
        for _ in range(runs):
            for label, (contact, hybrid) in versions.items():
                for name, cls in zip(names, (contact.ContactModel, hybrid.HybridController)):
                    setattr(reference, name, cls)
                for variant, params in params_by_variant.items():
                    cpu0, wall0 = time.thread_time(), time.perf_counter()
                    reference.run_reference(params)
                    samples[label][variant].append((time.thread_time() - cpu0, time.perf_counter() - wall0))
    finally:
        for name, cls in zip(names, saved):
            setattr(reference, name, cls)
    return {label: {v: tuple(statistics.median(x[i] for x in s) for i in (0, 1)) for v, s in d.items()}
            for label, d in samples.items()}


def max_relative_difference(a: np.ndarray, b: np.ndarray) -> float:
    scale = np.maximum(np.abs(a), np.abs(b))
    diff = np.abs(a - b)
    return float(np.max(np.where(scale > 0.0, diff / np.where(scale > 0.0, scale, 1.0), 0.0)))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--against", help="git revision to compare with (e.g. main, HEAD~1)")
    parser.add_argument("--rounds", type=int, default=31, help="timing rounds per version (median shown)")
    parser.add_argument("--calls", type=int, default=4000, help="calls per round")
    parser.add_argument("--whole-runs", type=int, default=0,
                        help="with --against: alternating full reference runs per version and controller")
    args = parser.parse_args(argv)

    import controller.hybrid as hybrid_now
    import plant.contact as contact_now

    params_by_variant = {v: get_scenario("circle").load_params({"controller.variant": v})
                         for v in ("baseline", "proposed")}
    versions = {"this tree": (contact_now, hybrid_now)}
    with tempfile.TemporaryDirectory() as folder:
        if args.against:
            versions[args.against] = (load_at_revision(args.against, "contact", Path(folder)),
                                      load_at_revision(args.against, "hybrid", Path(folder)))
        if args.against and args.whole_runs > 0:
            whole = whole_run_times(versions, params_by_variant, args.whole_runs)
            for variant in params_by_variant:
                (c_now, w_now), (c_old, w_old) = whole["this tree"][variant], whole[args.against][variant]
                print(f"reference run, {variant}: CPU {c_now:.3f} s vs {c_old:.3f} s (ratio {c_now / c_old:.3f}), "
                      f"wall {w_now:.3f} s vs {w_old:.3f} s (ratio {w_now / w_old:.3f}); median of "
                      f"{args.whole_runs} alternating runs, this tree vs {args.against}")
        setups = {label: (contact_cases(c, params_by_variant["proposed"]), controller_cases(h, params_by_variant))
                  for label, (c, h) in versions.items()}
        per_call = {label: {"contact": [], "controller": []} for label in setups}
        for _ in range(args.rounds):
            for label, ((model, ccases), (ctrls, hcases)) in setups.items():
                per_call[label]["contact"].append(time_contact(model, ccases, args.calls))
                per_call[label]["controller"].append(time_controller(ctrls, hcases, max(1, args.calls // 10)))
    medians = {label: {k: statistics.median(v) for k, v in d.items()} for label, d in per_call.items()}
    for label, m in medians.items():
        print(f"{label:>12}: ContactModel.evaluate_floats {m['contact'] * 1e6:7.2f} us/call, "
              f"HybridController.outputs {m['controller'] * 1e6:7.2f} us/call "
              f"(median of {args.rounds} rounds)")
    if args.against:
        now, old = medians["this tree"], medians[args.against]
        print(f"ratio this tree / {args.against}: contact {now['contact'] / old['contact']:.3f}, "
              f"controller {now['controller'] / old['controller']:.3f}")
        (m_now, c_now), (ctrls_now, h_now) = setups["this tree"]
        (m_old, c_old), (ctrls_old, h_old) = setups[args.against]
        print(f"largest relative difference of the results: contact "
              f"{max_relative_difference(contact_results(m_now, c_now), contact_results(m_old, c_old)):.3g}, "
              f"controller "
              f"{max_relative_difference(controller_results(ctrls_now, h_now), controller_results(ctrls_old, h_old)):.3g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
