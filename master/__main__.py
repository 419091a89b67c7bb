"""Command line for the master (for testing; the project CLI is ``coopfmu``).

    python -m master run SYSTEM.ssp --out DIR [--overwrite] [--stop-time S] [--step-size H]
                         [--algorithm gauss-seidel|jacobi] [--feedthrough resolve|delay]
                         [--record comp.var ...]
                         [--param COMP.VAR=VALUE ...] [--real-time [FACTOR]] [--no-progress]
    python -m master inspect SYSTEM.ssp|MODEL.fmu [--json]

Exit status: 0 completed, 1 failed during the run, 2 system check failed or the output folder refused,
128 + N after signal N (130 SIGINT, 143 SIGTERM).
"""

from __future__ import annotations

import argparse
import json
import sys

from foundation.values import ValueTypeError

from .errors import MasterError, SystemCheckError
from .inspect import format_inspect, inspect
from .options import ALGORITHMS, FEEDTHROUGH, folder_path, positive_seconds
from .run import run_system
from .run_folder import OutputFolderError
from .ssp import parameter_overrides


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m master", description="FMI 2.0 co-simulation of SSP systems")
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="co-simulate a system")
    r.add_argument("system", help=".ssp archive, folder with SystemStructure.ssd, .ssd file, or one .fmu")
    r.add_argument("--out", required=True, type=folder_path,
                   help="output folder for results.csv and summary.json: new or empty (see --overwrite)")
    r.add_argument("--overwrite", action="store_true",
                   help="replace the files of a previous run in --out (never files no run wrote)")
    r.add_argument("--stop-time", type=positive_seconds, help="stop time in s (default: SSP DefaultExperiment)")
    r.add_argument("--step-size", type=positive_seconds,
                   help="base step in s (default: osp:FixedStepAlgorithm baseStepSize, else the FMUs' DefaultExperiment)")
    r.add_argument("--algorithm", choices=ALGORITHMS, default=None,
                   help="master algorithm (default: the SSP's cf:Algorithm, else gauss-seidel)")
    r.add_argument("--feedthrough", choices=FEEDTHROUGH, default=None,
                   help="resolve: direct feedthrough re-evaluated at every communication point; delay: outputs "
                        "read only after doStep, as libcosim (default: the SSP's cf:Feedthrough, else resolve)")
    r.add_argument("--record", nargs="+", help="variables to record (comp.var or glob); default all outputs")
    r.add_argument("--param", action="append", default=[], metavar="COMPONENT.VAR=VALUE",
                   help="override an FMU parameter after the SSP bindings (repeatable; VALUE in TOML syntax)")
    r.add_argument("--real-time", nargs="?", const=1.0, type=positive_seconds, default=0.0, metavar="FACTOR",
                   help="pace to the wall clock (optionally FACTOR times faster)")
    r.add_argument("--no-progress", action="store_true")
    i = sub.add_parser("inspect", help="describe an FMU or a system")
    i.add_argument("path")
    i.add_argument("--json", action="store_true")
    return ap


def main(argv: list[str] | None = None) -> int:
    ap = _parser()
    args = ap.parse_args(argv)

    if args.cmd == "inspect":
        try:
            info = inspect(args.path)
        except SystemCheckError as e:
            print(e, file=sys.stderr)
            return 2
        print(json.dumps(info, indent=2, default=str) if args.json else format_inspect(info))
        return 0

    try:
        overrides = parameter_overrides(args.system, args.param)
    except ValueTypeError as e:
        ap.error(str(e))
    try:
        res = run_system(
            args.system,
            args.out,
            stop_time=args.stop_time,
            step_size=args.step_size,
            algorithm=args.algorithm,
            feedthrough=args.feedthrough,
            record=args.record,
            progress=False if args.no_progress else None,
            real_time=args.real_time or False,
            parameter_overrides=overrides or None,
            keep_columns=False,
            overwrite=args.overwrite,
        )
    except (SystemCheckError, OutputFolderError) as e:
        print(e, file=sys.stderr)
        return 2
    except MasterError as e:
        print(f"simulation failed: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as e:  # RunInterrupted (SIGINT/SIGTERM) carries 128 + the signal number
        print(f"{e or 'interrupted'}; results up to the last completed step are in", args.out, file=sys.stderr)
        return getattr(e, "exit_code", 130)
    s = res.summary
    print(f"{s['status']}: {s['steps']} steps, {s['simulated_time_s']:.6g} s simulated in "
          f"{s['wall_time_s']:.3g} s (real-time factor {s['real_time_factor']:.3g}); results in {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
