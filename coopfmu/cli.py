"""``coopfmu`` command line: reference runs, FMU build/validate, co-simulation, comparison.

Shape after libcosim's CLI: ``coopfmu <verb> <target> [options]``.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any, Sequence

from foundation import params as P


def _progress_bar(total_label: str):
    """A tqdm bar with ETA on a terminal, nothing otherwise."""
    if not sys.stderr.isatty():
        return None, lambda: None
    from tqdm import tqdm
    bar = tqdm(total=None, desc=total_label, unit="step", leave=False)

    def update(n: int, total: int) -> None:
        if bar.total != total:
            bar.total = total
        bar.n = n
        if n % 25 == 0 or n == total:
            bar.refresh()

    return update, bar.close


def _load_params(scenario: str, controller: str | None, sets: Sequence[str]) -> dict[str, Any]:
    overrides = list(sets)
    if controller is not None:
        overrides.append(f"controller.variant={controller}")
    return P.load(scenario, overrides)


def cmd_reference(args: argparse.Namespace) -> int:
    if args.scenario != "circle":
        raise SystemExit(f"coopfmu reference: unknown scenario {args.scenario!r} (known: circle)")
    from .reference import run_reference
    params = _load_params("circle", args.controller, args.set)
    update, close = _progress_bar(f"reference {args.controller}")
    try:
        result = run_reference(params, Path(args.out), args.stop_time, update)
    finally:
        close()
    _print_summary(result.summary)
    return 0


def _print_summary(summary: dict[str, Any]) -> None:
    head = {k: summary[k] for k in ("scenario", "controller", "status", "simulated_time_s", "wall_time_s",
                                     "real_time_factor") if k in summary}
    print(json.dumps(head))
    for name, r in summary.get("robots", {}).items():
        print(f"  {name}: position index {r['position_index_m'] * 1e3:.3f} mm, force index "
              f"{r['force_index_n']:.4f} N, max |force error| {r['max_force_error_n']:.3f} N, "
              f"slip samples {r['slip_samples']}, saturated samples {r['saturated_samples']}")


def _uncertain_length_params(args: argparse.Namespace) -> dict[str, Any]:
    """The uncertain-length parameters with the command's --initial-length, --sensing and --set applied."""
    overrides = list(args.set)
    if args.initial_length is not None:
        overrides.append(f"task.initial_length_m={args.initial_length}")
    if args.sensing is not None:
        overrides.append(f"sensing.mode={args.sensing}")
    return P.load("uncertain_length", overrides)


def cmd_run(args: argparse.Namespace) -> int:
    """``coopfmu run circle ...`` (a scenario of ours) or ``coopfmu run SYSTEM.ssp ...`` (any system)."""
    progress = None if sys.stderr.isatty() else False
    real_time = args.real_time if args.real_time is not None else False
    if args.target == "circle":
        from .circle_cosim import run_circle_cosim
        params = _load_params("circle", args.controller, args.set)
        result = run_circle_cosim(params, Path(args.out), Path(args.fmu_dir), args.stop_time, args.algorithm,
                                  progress=progress, real_time=real_time)
        _print_summary(result.summary)
        return 0
    if args.target in ("uncertain-length", "uncertain_length"):
        from .uncertain_length_cosim import run_uncertain_length_cosim
        params = _uncertain_length_params(args)
        result = run_uncertain_length_cosim(params, Path(args.out), Path(args.fmu_dir), args.stop_time,
                                            args.algorithm, progress=progress, real_time=real_time)
        print(json.dumps({k: result.summary.get(k) for k in (
            "scenario", "status", "initial_length_m", "length_estimate_final_m", "length_estimate_at_s",
            "max_angle_error_deg", "max_internal_force_n", "wall_time_s")}))
        return 0
    if args.set:
        raise SystemExit("coopfmu run SYSTEM.ssp: --set applies to our scenarios; use --param COMPONENT.VAR=VALUE")
    from master.run import run_system
    overrides = {}
    for item in args.param:
        key, _, text = item.partition("=")
        overrides[key] = P.parse_value(text, key)
    result = run_system(args.target, Path(args.out), stop_time=args.stop_time, algorithm=args.algorithm,
                        progress=progress, real_time=real_time, parameter_overrides=overrides)
    print(json.dumps({k: result.summary.get(k) for k in ("system", "algorithm", "status", "steps",
                                                        "simulated_time_s", "wall_time_s", "real_time_factor")}))
    return 0


def cmd_export_ssp(args: argparse.Namespace) -> int:
    if args.scenario == "circle":
        from .circle_cosim import ensure_fmus
        from .circle_system import export_circle_ssp
        params = _load_params("circle", args.controller, args.set)
        ensure_fmus(Path(args.fmu_dir))
        print(export_circle_ssp(params, Path(args.out), Path(args.fmu_dir)))
        return 0
    from .uncertain_length_cosim import ensure_fmus as ensure_eh, export_uncertain_length_ssp
    params = _uncertain_length_params(args)
    ensure_eh(Path(args.fmu_dir))
    print(export_uncertain_length_ssp(params, Path(args.out), Path(args.fmu_dir)))
    return 0


def cmd_inspect(args: argparse.Namespace) -> int:
    from master.inspect import format_inspect, inspect
    print(format_inspect(inspect(args.target)))
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    """The main job: build the FMUs, co-simulate the circle task with both controllers, compare."""
    from .circle_cosim import run_circle_cosim
    from .compare import compare_runs
    out = Path(args.out)
    progress = None if sys.stderr.isatty() else False
    dirs = []
    for controller in ("baseline", "proposed"):
        params = _load_params("circle", controller, args.set)
        result = run_circle_cosim(params, out / controller, Path(args.fmu_dir), args.stop_time, progress=progress)
        _print_summary(result.summary)
        dirs.append(out / controller)
    compare_runs(dirs, out)
    return 0


def cmd_build(args: argparse.Namespace) -> int:
    from fmus.build import build_all
    for name, (path, rebuilt) in build_all(Path(args.out), force=args.force).items():
        print(f"{'built  ' if rebuilt else 'current'} {path}")
    return 0


def cmd_validate(args: argparse.Namespace) -> int:
    from fmus.build import check_fmu
    folder = Path(args.dir)
    fmus = sorted(folder.glob("*.fmu")) if folder.is_dir() else [folder]
    if not fmus:
        print(f"coopfmu validate: no .fmu files in {folder}", file=sys.stderr)
        return 1
    failed = 0
    for fmu in fmus:
        problems = check_fmu(fmu)
        print(f"{'ok     ' if not problems else 'PROBLEM'} {fmu}")
        for problem in problems:
            print(f"    {problem}")
        failed += bool(problems)
    return 1 if failed else 0


def cmd_compare(args: argparse.Namespace) -> int:
    from .compare import compare_runs
    compare_runs([Path(d) for d in args.dirs], Path(args.out) if args.out else None)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="coopfmu", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    ref = sub.add_parser("reference", help="monolithic reference simulation (the ground truth)")
    ref.add_argument("scenario", choices=["circle"])
    ref.add_argument("--controller", choices=["baseline", "proposed"], default="proposed")
    ref.add_argument("--out", required=True, help="output folder (results.csv, summary.json)")
    ref.add_argument("--stop-time", type=float, default=None, help="simulated time [s], a multiple of 9 ms")
    ref.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                     help="override a parameter of foundation/data/circle.toml (repeatable)")
    ref.set_defaults(func=cmd_reference)

    demo = sub.add_parser("demo", help="build the FMUs, co-simulate the circle task with both controllers, "
                                       "write results, plots and the comparison")
    demo.add_argument("--out", default="results", help="output folder (default results/)")
    demo.add_argument("--fmu-dir", default="build/fmus")
    demo.add_argument("--stop-time", type=float, default=None)
    demo.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    demo.set_defaults(func=cmd_demo)

    run = sub.add_parser("run", help="co-simulate a scenario (circle, uncertain-length) or any SSP system")
    run.add_argument("target", help="'circle', 'uncertain-length', or a .ssp archive / folder with SystemStructure.ssd")
    run.add_argument("--out", required=True, help="output folder (results.csv, summary.json, plots)")
    run.add_argument("--stop-time", type=float, default=None, help="simulated time [s]")
    run.add_argument("--algorithm", choices=["gauss-seidel", "jacobi"], default=None,
                     help="master algorithm (default: the scenario's or the SSP's cf:Algorithm, else gauss-seidel)")
    run.add_argument("--real-time", nargs="?", type=float, const=1.0, default=None, metavar="FACTOR",
                     help="pace the run to the wall clock (optionally FACTOR times faster); overruns are reported")
    run.add_argument("--controller", choices=["baseline", "proposed"], default="proposed", help="circle only")
    run.add_argument("--initial-length", type=float, default=None, help="uncertain-length only: d_hat(0) [m]")
    run.add_argument("--sensing", choices=["oracle", "force"], default=None, help="uncertain-length only")
    run.add_argument("--fmu-dir", default="build/fmus", help="where our FMUs are built (default build/fmus)")
    run.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                     help="override a scenario parameter (repeatable)")
    run.add_argument("--param", action="append", default=[], metavar="COMPONENT.VAR=VALUE",
                     help="SSP systems: override an FMU parameter after the SSP bindings")
    run.set_defaults(func=cmd_run)

    exp = sub.add_parser("export-ssp", help="write a scenario as a complete SSP archive (FMUs + parameters)")
    exp.add_argument("scenario", choices=["circle", "uncertain-length"])
    exp.add_argument("out", help="the .ssp file to write")
    exp.add_argument("--controller", choices=["baseline", "proposed"], default="proposed", help="circle only")
    exp.add_argument("--initial-length", type=float, default=None, help="uncertain-length only")
    exp.add_argument("--sensing", choices=["oracle", "force"], default=None, help="uncertain-length only")
    exp.add_argument("--fmu-dir", default="build/fmus")
    exp.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    exp.set_defaults(func=cmd_export_ssp)

    ins = sub.add_parser("inspect", help="components, variables, causality and units of an SSP or an FMU")
    ins.add_argument("target")
    ins.set_defaults(func=cmd_inspect)

    build = sub.add_parser("build", help="build every block as an FMI 2.0 co-simulation FMU")
    build.add_argument("--out", default="build/fmus", help="output folder (default build/fmus)")
    build.add_argument("--force", action="store_true", help="rebuild even if the FMUs are current")
    build.set_defaults(func=cmd_build)

    val = sub.add_parser("validate", help="fmpy validation plus coopfmu's checks (units, dependencies)")
    val.add_argument("dir", nargs="?", default="build/fmus", help="folder of FMUs, or one FMU")
    val.set_defaults(func=cmd_validate)

    cmp_ = sub.add_parser("compare", help="compare runs (performance indices, plots)")
    cmp_.add_argument("dirs", nargs="+", help="run folders holding summary.json and results.csv")
    cmp_.add_argument("--out", default=None, help="folder for the comparison plot (default: the first run's parent)")
    cmp_.set_defaults(func=cmd_compare)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except P.ParameterError as exc:
        print(f"coopfmu: parameter error: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # every error reaches the user with its type and message, exit code 1
        from plant.robot import InverseKinematicsError
        kind = "unreachable trajectory" if isinstance(exc, InverseKinematicsError) else type(exc).__name__
        print(f"coopfmu: {kind}: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
