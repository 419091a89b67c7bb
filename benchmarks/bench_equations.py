"""Per-call cost of the pure-model blocks that the FMU adapters and the reference call, against another revision.

    python benchmarks/bench_equations.py [--against REV] [--rounds 21] [--calls 300] [--blocks NAME ...]
    python benchmarks/bench_equations.py --against REV --callgrind [--calls 100]

Blocks, each on fixed inputs cycled over a few cases that visit its branches (both robots, both controller
variants, contacts sticking, sliding at the Coulomb limit and separated, saturated commands):

    contact law        ContactModel.evaluate_floats: both contacts with every output (the right-hand sides
                       of the contact step and of the reference call the leaner derivative_floats)
    arm step           ArmPlant.step over one plant-contact step (cosimulation.plant_contact_step_s, 1 ms)
    arm outputs        ArmPlant.outputs
    contact step       ObjectContact.set_tips + step over one plant-contact step, as the contact FMU calls them
    contact outputs    ObjectContact.set_tips + outputs
    controller         HybridController.outputs + update; its task is built as the controller FMU builds it
                       (no reachability check, so the inverse kinematics runs every sample)
    observer           VelocityObserver.outputs + update
    trajectory         CircleTask.robot_reference (IK, J^-1 xd_dot, J^-1 (xd_ddot - Jdot qd_dot))

With ``--against REV`` the tree of git revision REV is exported and imported beside this one
(``revision_trees.py``); each tree builds its blocks with its own construction from the same file values
(``tree_blocks.py``: REV may predate the typed parameters of issue 18); the rounds alternate between the two
trees and the script prints the median per-call times, their ratio (this tree / REV) and whether each block's
results are bit-identical (else the largest relative difference). With ``--callgrind`` each tree runs once more
under valgrind's callgrind and the script prints instructions per call instead (repeatable on a loaded machine).
Nothing is asserted.
"""
from __future__ import annotations

import argparse
import math
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable, NamedTuple

import numpy as np

from revision_trees import callgrind_counts, describe_revision, measured
from tree_blocks import DictConstruction, tree_at

ROBOTS = ("A465", "A255")
VARIANTS = ("baseline", "proposed")
THIS = "this tree"


class Block(NamedTuple):
    """``run(k)``: one call of the block on case ``k``; ``result(k)``: its outputs on case ``k`` as floats."""

    run: Callable[[int], object]
    result: Callable[[int], list]
    cases: int


def _floats(*values) -> list:
    out: list = []
    for v in values:
        if isinstance(v, dict):
            out += _floats(*v.values())
        elif isinstance(v, (tuple, list)) and not isinstance(v, np.ndarray):
            out += _floats(*v)
        else:
            out += np.asarray(v, float).ravel().tolist()
    return out


def contact_law(tree: DictConstruction, params_by_variant) -> Block:
    model = tree.contact_model(params_by_variant["proposed"])
    cases = [(s.tolist(), x.reshape(6).tolist(), v.reshape(6).tolist()) for s, x, v in contact_states(model)]
    return Block(lambda k: model.evaluate_floats(*cases[k]), lambda k: _floats(model.evaluate_floats(*cases[k])),
                 len(cases))


def contact_states(model) -> list:
    """(state, tips_x, tips_v) visiting stick, Coulomb-limited slide and separation."""
    state0, tips0 = model.initial_state()
    rng = np.random.default_rng(8)
    cases = []
    for k in range(12):
        state = state0 + np.concatenate([1e-4 * rng.normal(size=6), np.zeros(9)])
        state[6:12] += 1e-5 * rng.normal(size=6)
        state[6] = state[9] = 0.0
        tips = tips0 + 1e-4 * rng.normal(size=(2, 3))
        vel = 0.05 * rng.normal(size=(2, 3))
        if k % 4 == 1:    # sliding: a large tangential deflection, clipped at mu lambda
            state[7:9] -= 2e-3
        if k % 4 == 2:    # robot 2 separated from the face
            tips[1, 0] += 2e-3
        cases.append((state, tips, vel))
    return cases


def _arms(tree: DictConstruction, params):
    rng = np.random.default_rng(5)
    plants, cases = [], []
    for name in ROBOTS:
        plant = tree.arm_plant(params, name)
        plants.append(plant)
        rest = plant.dynamics.gravity_balanced_state(tree.initial_joint_angles(params, name))
        for j in range(4):
            state = rest + np.concatenate([0.05 * rng.normal(size=3), 0.2 * rng.normal(size=6)])
            command = rng.uniform(-3.0, 3.0, 3) if j != 3 else np.array([12.0, -0.5, -11.0])   # saturated
            force = np.array([10.0 if name == "A465" else -10.0, 0.5, -2.0]) + rng.normal(size=3)
            cases.append((len(plants) - 1, state, command, force))
    return plants, cases


def arm_step(tree: DictConstruction, params_by_variant) -> Block:
    params = params_by_variant["proposed"]
    plants, cases = _arms(tree, params)
    dt = float(params["cosimulation"]["plant_contact_step_s"])

    def run(k):
        i, state, command, force = cases[k]
        plant = plants[i]
        plant.state, plant.command_V, plant.contact_force_N = state, command, force
        plant.step(dt)
        return plant

    return Block(run, lambda k: _floats(run(k).state), len(cases))


def arm_outputs(tree: DictConstruction, params_by_variant) -> Block:
    plants, cases = _arms(tree, params_by_variant["proposed"])

    def run(k):
        i, state, _, _ = cases[k]
        plants[i].state = state
        return plants[i].outputs()

    return Block(run, lambda k: _floats(run(k)), len(cases))


def _contact_block(tree: DictConstruction, params):
    block = tree.object_contact(params)
    return block, contact_states(block.model)


def contact_step(tree: DictConstruction, params_by_variant) -> Block:
    params = params_by_variant["proposed"]
    block, cases = _contact_block(tree, params)
    dt = float(params["cosimulation"]["plant_contact_step_s"])

    def run(k):
        state, tips, vel = cases[k]
        block.state = state
        block.set_tips(tips, vel)
        block.step(dt)

    def result(k):
        run(k)
        return _floats(block.state, block.tips_x)

    return Block(run, result, len(cases))


def contact_outputs(tree: DictConstruction, params_by_variant) -> Block:
    block, cases = _contact_block(tree, params_by_variant["proposed"])

    def run(k):
        state, tips, vel = cases[k]
        block.state = state
        block.set_tips(tips, vel)
        return block.outputs()

    return Block(run, lambda k: _floats(run(k)), len(cases))


def controller(tree: DictConstruction, params_by_variant) -> Block:
    rng = np.random.default_rng(9)
    ctrls, cases = [], []
    for variant, params in params_by_variant.items():
        h = float(params["cell"]["sample_time_s"])
        for name in ROBOTS:
            ctrls.append(tree.controller(params, name))
            for t in (0.3, 2.0, 5.5, 9.1):   # its task names the robot as the controller does
                ref = ctrls[-1].task.robot_reference(ctrls[-1].name, t)
                q = ref.q_d + 1e-3 * rng.normal(size=3)
                inputs = (t, q, 10.0 + rng.normal(), q + 1e-4 * rng.normal(size=3),
                          ref.qd_dot + 0.01 * rng.normal(size=3), ref.qd_dot + 0.01 * rng.normal(size=3))
                cases.append((len(ctrls) - 1, 0.05 * rng.normal(), inputs, h))

    def run(k):
        i, dF, inputs, h = cases[k]
        ctrl = ctrls[i]
        ctrl.dF_N_s = dF
        out = ctrl.outputs(*inputs)
        ctrl.update(h, inputs[2])
        return out, ctrl.dF_N_s

    def result(k):
        o, dF = run(k)
        return _floats(o.u_V, o.usat, o.tau_cmd_N_m, o.qrdd_rad_s2, o.qr_dot_rad_s, o.s_o_rad_s, o.x_m, o.x_d_m,
                       o.xd_dot_m_s, o.q_d_rad, o.qd_dot_rad_s, o.qd_ddot_rad_s2, o.lambda_d_N, o.delta_lambda_N,
                       o.dF_N_s, o.delta_p_m, o.normal_force_cmd_N, dF)

    return Block(run, result, len(cases))


def observer(tree: DictConstruction, params_by_variant) -> Block:
    params = params_by_variant["proposed"]
    rng = np.random.default_rng(7)
    observers, cases = [], []
    for name in ROBOTS:
        q0 = tree.initial_joint_angles(params, name)
        observers.append(tree.observer(params, name))
        for _ in range(4):
            state = np.concatenate([q0 + 1e-3 * rng.normal(size=3), 0.1 * rng.normal(size=3)])
            cases.append((len(observers) - 1, state, q0 + 1e-3 * rng.normal(size=3), rng.normal(size=3)))

    def run(k):
        i, state, q, qrdd = cases[k]
        obs = observers[i]
        obs.set_state(state)
        out = obs.outputs(q)
        obs.update(q, qrdd)
        return out, obs

    def result(k):
        out, obs = run(k)
        return _floats(out, obs.get_state())

    return Block(run, result, len(cases))


def trajectory(tree: DictConstruction, params_by_variant) -> Block:
    task = tree.task(params_by_variant["proposed"])
    cases = [(name, t) for name in ROBOTS for t in (0.3, 2.0, 3.7, 5.5, 7.2, 9.1)]
    return Block(lambda k: task.robot_reference(*cases[k]), lambda k: _floats(task.robot_reference(*cases[k])),
                 len(cases))


BLOCKS = {"contact law": contact_law, "arm step": arm_step, "arm outputs": arm_outputs, "contact step": contact_step,
          "contact outputs": contact_outputs, "controller": controller, "observer": observer, "trajectory": trajectory}


def build(tree: DictConstruction) -> dict[str, Block]:
    """The blocks of one tree, each built with the tree's own construction."""
    params_by_variant = {v: tree.load({"controller.variant": v}) for v in VARIANTS}
    return {name: make(tree, params_by_variant) for name, make in BLOCKS.items()}


def per_call_times(blocks: dict[str, dict[str, Block]], names: list[str], rounds: int, calls: int) -> dict:
    """{tree: {block: median seconds per call}} over ``rounds`` rounds alternating the trees."""
    samples = {label: {name: [] for name in names} for label in blocks}
    for _ in range(rounds):
        for name in names:
            for label, tree_blocks in blocks.items():
                block = tree_blocks[name]
                indices = [k % block.cases for k in range(calls)]
                t0 = time.perf_counter()
                measured(block.run, indices)
                samples[label][name].append((time.perf_counter() - t0) / calls)
    return {label: {name: statistics.median(v) for name, v in d.items()} for label, d in samples.items()}


def max_relative_difference(a: list, b: list) -> float:
    x, y = np.array(a, float), np.array(b, float)
    if x.shape != y.shape:
        return math.inf
    scale = np.maximum(np.abs(x), np.abs(y))
    return float(np.max(np.where(scale > 0.0, np.abs(x - y) / np.where(scale > 0.0, scale, 1.0), 0.0), initial=0.0))


def agreement(blocks: dict[str, dict[str, Block]], name: str) -> str:
    """'bit-identical' when every case gives the same bits in both trees, else the largest relative difference."""
    (_, a), (_, b) = blocks.items()
    ra = [np.array(a[name].result(k), float) for k in range(a[name].cases)]
    rb = [np.array(b[name].result(k), float) for k in range(b[name].cases)]
    if all(x.tobytes() == y.tobytes() for x, y in zip(ra, rb)):
        return "bit-identical"
    return f"max rel. difference {max(max_relative_difference(x, y) for x, y in zip(ra, rb)):.3g}"


def callgrind_child(rev: str | None, names: list[str], calls: int) -> None:
    """Under callgrind: the blocks of one tree, one measured region per block."""
    with tempfile.TemporaryDirectory() as folder:
        blocks = build(tree_at(rev, Path(folder)))
        for name in names:
            measured(blocks[name].run, [k % blocks[name].cases for k in range(calls)])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--against", help="git revision to compare with (e.g. bf20c29, main, HEAD~1)")
    parser.add_argument("--rounds", type=int, default=21, help="timing rounds per tree (median shown)")
    parser.add_argument("--calls", type=int, default=300, help="calls per round and block")
    parser.add_argument("--blocks", nargs="+", choices=list(BLOCKS), default=list(BLOCKS), metavar="NAME",
                        help=f"blocks to measure (default all: {', '.join(BLOCKS)})")
    parser.add_argument("--callgrind", action="store_true", help="instructions per call under valgrind instead of time")
    parser.add_argument("--callgrind-child", help=argparse.SUPPRESS)   # "this tree" or a revision
    args = parser.parse_args(argv)

    if args.callgrind_child:
        callgrind_child(None if args.callgrind_child == THIS else args.callgrind_child, args.blocks, args.calls)
        return 0
    with tempfile.TemporaryDirectory() as folder:
        revs = {THIS: None} | ({describe_revision(args.against): args.against} if args.against else {})
        trees = {label: tree_at(rev, Path(folder)) for label, rev in revs.items()}
        blocks = {label: build(tree) for label, tree in trees.items()}
        labels = list(blocks)
        if args.callgrind:
            per_call = {}
            for label, rev in revs.items():
                counts = callgrind_counts([sys.executable, __file__, "--callgrind-child", rev or THIS, "--calls",
                                           str(args.calls), "--blocks", *args.blocks])
                per_call[label] = dict(zip(args.blocks, (c / args.calls for c in counts)))
            unit, scale = f"instructions per call (callgrind, {args.calls} calls)", 1.0
        else:
            per_call = per_call_times(blocks, args.blocks, args.rounds, args.calls)
            unit, scale = f"us per call, median of {args.rounds} alternating rounds of {args.calls} calls", 1e6
        print(f"{unit}; {' vs '.join(f'{label} ({tree.api})' for label, tree in trees.items())}")
        for name in args.blocks:
            values = [per_call[label][name] * scale for label in labels]
            text = "  ".join(f"{v:10.2f}" if scale != 1.0 else f"{v:10.0f}" for v in values)
            if len(labels) == 2:
                text += f"  ratio {values[0] / values[1]:.3f}  {agreement(blocks, name)}"
            print(f"  {name:16s} {text}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
