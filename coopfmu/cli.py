"""``coopfmu`` command line: reference runs, FMU build/validate, co-simulation, comparison.

Shape after libcosim's CLI: ``coopfmu <verb> <target> [options]``.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any, Sequence

from . import params as P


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
                     help="override a parameter of coopfmu/data/circle.toml (repeatable)")
    ref.set_defaults(func=cmd_reference)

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
