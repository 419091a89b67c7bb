"""``coopfmu`` command line: reference runs, FMU build/validate, co-simulation, comparison.

Shape after libcosim's CLI: ``coopfmu <verb> <target> [options]``.
"""
from __future__ import annotations

import argparse
import gc
import json
import signal
import sys
from pathlib import Path
from typing import Any, NoReturn, Sequence

from foundation import params as P

from master import ALGORITHMS, OutputFolderError, RunFolder, SystemCheckError
from master.errors import RunInterrupted
from master.options import folder_path, positive_seconds

from .campaign.plan import CampaignError
from .cosim import DEFAULT_FMU_DIR, ensure_fmus, run_cosim
from .plot_workers import PlotPool, PlotWorkersSettingError
from .scenarios import Scenario, get_scenario, scenario_names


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


def _scenario_params(sc: Scenario, args: argparse.Namespace) -> dict[str, Any]:
    """The scenario's parameters with its options (``--controller``, ``--sensing``, ...) and ``--set`` applied."""
    return sc.load_params(_scenario_overrides(sc, args))


def _scenario_overrides(sc: Scenario, args: argparse.Namespace) -> list[str]:
    """The ``key=value`` overrides of the scenario's options (``--controller``, ...) and ``--set``.

    An option of another scenario is an error, not silently ignored.
    """
    overrides = list(args.set)
    for option in sorted(_all_options()):
        value = getattr(args, _dest(option), None)
        if value is None:
            continue
        if option not in sc.options:
            owners = [n for n in scenario_names() if option in get_scenario(n).options]
            raise P.ParameterError(f"--{option} applies to {', '.join(owners)}, not to {sc.name}")
        overrides.append(f"{option}={value}")
    return overrides


def _all_options() -> dict[str, str]:
    """Every registered scenario's CLI option -> parameter key (an option two scenarios share means one key)."""
    options: dict[str, str] = {}
    for name in scenario_names():
        options.update(get_scenario(name).options)
    return options


def _dest(option: str) -> str:
    return option.replace("-", "_")


def _add_scenario_options(parser: argparse.ArgumentParser) -> None:
    """``--controller``, ``--initial-length``, ``--sensing``, ...: built from the registered scenarios' options."""
    owners: dict[str, list[str]] = {}
    for name in scenario_names():
        for option in get_scenario(name).options:
            owners.setdefault(option, []).append(name)
    for option, key in _all_options().items():
        choices = get_scenario(owners[option][0]).choices(key)  # an option two scenarios share is one key
        parser.add_argument(f"--{option}", dest=_dest(option), default=None, choices=choices,
                            help=f"{', '.join(owners[option])} only: sets {key} (default: the parameter file's)")


def _print_summary(sc: Scenario, params: dict[str, Any], summary: dict[str, Any]) -> None:
    head = {k: summary[k] for k in ("scenario", "kind") if k in summary}
    head.update({option: P.get_by_key(params, key) for option, key in sc.options.items()})
    head.update({k: summary[k] for k in ("status", "simulated_time_s", "wall_time_s", "real_time_factor")
                 if k in summary})
    print(json.dumps(head))
    for line in sc.describe(summary):
        print(line)


#: scenario options that are also options of the master (``coopfmu run SYSTEM.ssp --feedthrough delay``); for a
#: scenario they set its parameter, which its SSP carries to the master (``cf:Feedthrough``)
MASTER_OPTIONS = ("feedthrough",)


def cmd_reference(args: argparse.Namespace) -> int:
    sc = get_scenario(args.scenario)
    params = _scenario_params(sc, args)
    update, close = _progress_bar(f"reference {sc.name}")
    with RunFolder.claim(args.out, overwrite=args.overwrite, kind="reference") as folder:
        for name in ("results.csv", "summary.json"):  # what every reference writes
            folder.file(name)
        try:
            result = sc.run_reference(params, folder.path, args.stop_time, update, keep_series=False)
        finally:
            close()
    _print_summary(sc, params, result.summary)
    return 0


class UnknownTargetError(ValueError):
    """``coopfmu run TARGET``: neither a registered scenario nor an existing system or FMU."""


def _check_target(target: str) -> None:
    if target not in scenario_names() and not Path(target).exists():
        raise UnknownTargetError(f"{target!r} is neither a scenario ({', '.join(scenario_names())}) nor an "
                                 "existing .ssp archive, .ssd file, folder with SystemStructure.ssd or .fmu")


def cmd_run(args: argparse.Namespace) -> int:
    """``coopfmu run SCENARIO ...`` (a registered scenario) or ``coopfmu run SYSTEM.ssp ...`` (any system)."""
    progress = None if sys.stderr.isatty() else False
    real_time = args.real_time if args.real_time is not None else False
    _check_target(args.target)
    if args.target in scenario_names():
        sc = get_scenario(args.target)
        if args.step_size is not None:
            raise P.ParameterError(f"--step-size applies to SSP systems and FMUs; the steps of scenario {sc.name} "
                                   f"are parameters of {sc.parameter_path()}: set them with "
                                   "--set KEY=VALUE")
        overrides = _scenario_overrides(sc, args)
        params = sc.load_params(overrides)
        with PlotPool.start(sc, params) as pool:  # the workers import matplotlib while the run steps
            result = run_cosim(sc, params, Path(args.out), Path(args.fmu_dir), args.stop_time, args.algorithm,
                               progress=progress, real_time=real_time, overwrite=args.overwrite,
                               plotter=pool.plotter(overrides))
        _print_summary(sc, params, result.summary)
        return 0
    if args.set or any(getattr(args, _dest(o), None) is not None for o in _all_options() if o not in MASTER_OPTIONS):
        raise SystemExit("coopfmu run SYSTEM.ssp|MODEL.fmu: --set and the scenario options apply to our scenarios "
                         f"({', '.join(scenario_names())}); use --param COMPONENT.VAR=VALUE (VAR=VALUE for an .fmu)")
    from master import run_system
    result = run_system(args.target, Path(args.out), stop_time=args.stop_time, step_size=args.step_size,
                        algorithm=args.algorithm, progress=progress, real_time=real_time,
                        parameter_overrides=_fmu_parameter_overrides(args.target, args.param),
                        keep_columns=False, overwrite=args.overwrite,
                        **{o: getattr(args, _dest(o)) for o in MASTER_OPTIONS})
    print(json.dumps({k: result.summary.get(k) for k in ("system", "algorithm", "feedthrough", "status", "steps",
                                                        "simulated_time_s", "wall_time_s", "real_time_factor")}))
    if result.summary.get("stopped_by"):
        print(result.summary["stopped_by"]["message"])
    return 0


def _fmu_parameter_overrides(target: str, items: Sequence[str]) -> dict[str, Any]:
    """``--param`` values by ``component.variable`` (:func:`master.ssp.parameter_overrides`)."""
    from foundation.values import ValueTypeError
    from master.ssp import parameter_overrides
    try:
        return parameter_overrides(target, items)
    except ValueTypeError as exc:
        raise P.ParameterError(str(exc)) from None


class OutputFileError(ValueError):
    """An output file that is not to be written: it exists (without ``--overwrite``), is a folder or is empty."""


def _check_output_file(path_text: str, overwrite: bool) -> Path:
    """The file an export writes: new, or an existing file with ``overwrite`` (the writer replaces it
    atomically, so the old file stays whole until the new one is complete), as ``--out`` folders follow."""
    if not path_text.strip():
        raise OutputFileError("the output file is empty: give a path, e.g. circle.ssp")
    path = Path(path_text)
    if path.is_dir():
        raise OutputFileError(f"{path} is a folder: give the .ssp file to write, e.g. {path / 'system.ssp'}")
    if path.exists() and not overwrite:
        raise OutputFileError(f"{path} exists: give --overwrite to replace it")
    return path


def cmd_export_ssp(args: argparse.Namespace) -> int:
    from master import write_ssp
    out = _check_output_file(args.out, args.overwrite)  # before anything is built
    sc = get_scenario(args.scenario)
    params = _scenario_params(sc, args)
    sc.check_run(params)  # an archive that cannot run is never written
    ensure_fmus(Path(args.fmu_dir), sc.fmu_models)
    print(write_ssp(out, sc.system(params, Path(args.fmu_dir))))
    return 0


def cmd_inspect(args: argparse.Namespace) -> int:
    from master.inspect import format_inspect, inspect
    print(format_inspect(inspect(args.target)))
    return 0


#: the main job: the circle task with both controllers (``coopfmu demo``)
DEMO_SCENARIO, DEMO_OPTION, DEMO_VALUES = "circle", "controller", ("baseline", "proposed")


def cmd_demo(args: argparse.Namespace) -> int:
    """The main job: build the FMUs, co-simulate the circle task with both controllers, compare.

    Re-running it into the same folder replaces the previous demo's files there (and only those); a folder
    holding anything else needs ``--overwrite`` (another run's files) or is refused (files no run wrote)."""
    from .compare import compare_runs
    sc = get_scenario(DEMO_SCENARIO)
    progress = None if sys.stderr.isatty() else False
    all_overrides = [[*args.set, f"{DEMO_OPTION}={value}"] for value in DEMO_VALUES]
    all_params = [sc.load_params(overrides) for overrides in all_overrides]
    for params in all_params:
        sc.check_run(params, args.stop_time)  # before the previous demo's files are replaced
    with RunFolder.claim(args.out, overwrite=args.overwrite, kind="demo", renew=True) as folder, \
            PlotPool.start(sc, all_params[0]) as pool:
        dirs = []
        for value, params, overrides in zip(DEMO_VALUES, all_params, all_overrides):
            with folder.subfolder(value) as run_folder:
                result = run_cosim(sc, params, run_folder, Path(args.fmu_dir), args.stop_time, progress=progress,
                                   plotter=pool.plotter(overrides))
            _print_summary(sc, params, result.summary)
            dirs.append(run_folder.path)
        compare_runs(dirs, folder.path)
    return 0


def cmd_build(args: argparse.Namespace) -> int:
    from fmus.build import build_all
    for name, (path, rebuilt) in build_all(Path(args.out), force=args.force).items():
        print(f"{'built  ' if rebuilt else 'current'} {path}")
    if args.with_c_observer:
        from fmus.c_build import build_c_observer
        print(f"built   {build_c_observer(Path(args.out))}")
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


def cmd_doctor(args: argparse.Namespace) -> int:
    from .doctor import run_doctor
    return run_doctor([Path(p) for p in args.fmus])


def cmd_compare(args: argparse.Namespace) -> int:
    from .campaign.store import is_campaign
    from .compare import compare_runs
    if len(args.dirs) == 1 and is_campaign(Path(args.dirs[0])):
        from .campaign.cli import compare_campaign
        compare_campaign(Path(args.dirs[0]), Path(args.out) if args.out else None)
        return 0
    compare_runs([Path(d) for d in args.dirs], Path(args.out) if args.out else None)
    return 0


OVERWRITE_HELP = "replace the files of a previous run in --out (never files no run wrote)"


def _add_reference_parser(sub: Any, names: list[str]) -> None:
    ref = sub.add_parser("reference", help="monolithic reference simulation (the ground truth)")
    ref.add_argument("scenario", choices=names)
    ref.add_argument("--out", required=True, type=folder_path,
                     help="output folder (results.csv, summary.json): new or empty (see --overwrite)")
    ref.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    ref.add_argument("--stop-time", type=positive_seconds, default=None, help="simulated time [s], a multiple of 9 ms")
    _add_scenario_options(ref)
    ref.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                     help="override a parameter of the scenario's foundation/data/*.toml (repeatable)")
    ref.set_defaults(func=cmd_reference)


def _add_demo_parser(sub: Any) -> None:
    demo = sub.add_parser("demo", help=f"build the FMUs, co-simulate the {DEMO_SCENARIO} task with each "
                                       f"{DEMO_OPTION} ({', '.join(DEMO_VALUES)}), write results, plots and "
                                       "the comparison")
    demo.add_argument("--out", default="results", type=folder_path,
                      help="output folder (default results/); a previous demo there is replaced")
    demo.add_argument("--overwrite", action="store_true",
                      help="also replace another run's files in --out (never files no run wrote)")
    demo.add_argument("--fmu-dir", default=str(DEFAULT_FMU_DIR))
    demo.add_argument("--stop-time", type=positive_seconds, default=None)
    demo.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    demo.set_defaults(func=cmd_demo)


def _add_run_parser(sub: Any, names: list[str]) -> None:
    run = sub.add_parser("run", help=f"co-simulate a scenario ({', '.join(names)}), any SSP system or one FMU")
    run.add_argument("target", help=f"a scenario ({', '.join(names)}), a .ssp archive / folder with "
                                    "SystemStructure.ssd, or one .fmu (all inputs at their start values, all "
                                    "outputs recorded)")
    run.add_argument("--out", required=True, type=folder_path,
                     help="output folder (results.csv, summary.json, plots): new or empty (see --overwrite)")
    run.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    run.add_argument("--stop-time", type=positive_seconds, default=None,
                     help="stop time [s] (default: the scenario's, the SSP's or the FMU's DefaultExperiment)")
    run.add_argument("--step-size", type=positive_seconds, default=None,
                     help="SSP systems and FMUs: base step [s], overriding the SSP's osp:FixedStepAlgorithm "
                          "(default: that, else the FMUs' DefaultExperiment stepSize; see master/README.md); "
                          "refused for a scenario, whose steps are parameters (--set)")
    run.add_argument("--algorithm", choices=ALGORITHMS, default=None,
                     help="master algorithm (default: the scenario's or the SSP's cf:Algorithm, else gauss-seidel)")
    run.add_argument("--real-time", nargs="?", type=positive_seconds, const=1.0, default=None, metavar="FACTOR",
                     help="pace the run to the wall clock (optionally FACTOR times faster); overruns are reported")
    _add_scenario_options(run)
    run.add_argument("--fmu-dir", default=str(DEFAULT_FMU_DIR), help="where our FMUs are built (default build/fmus)")
    run.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                     help="override a scenario parameter (repeatable)")
    run.add_argument("--param", action="append", default=[], metavar="COMPONENT.VAR=VALUE",
                     help="SSP systems: override an FMU parameter after the SSP bindings; for one .fmu: VAR=VALUE")
    run.set_defaults(func=cmd_run)


def _add_fmu_parsers(sub: Any, names: list[str]) -> None:
    """export-ssp, inspect, build, doctor, validate."""
    exp = sub.add_parser("export-ssp", help="write a scenario as a complete SSP archive (FMUs + parameters)")
    exp.add_argument("scenario", choices=names)
    exp.add_argument("out", help="the .ssp file to write: new (see --overwrite)")
    exp.add_argument("--overwrite", action="store_true",
                     help="replace an existing .ssp file (atomically: it stays whole until the new one is written)")
    _add_scenario_options(exp)
    exp.add_argument("--fmu-dir", default=str(DEFAULT_FMU_DIR))
    exp.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    exp.set_defaults(func=cmd_export_ssp)

    ins = sub.add_parser("inspect", help="components, variables, causality and units of an SSP or an FMU")
    ins.add_argument("target")
    ins.set_defaults(func=cmd_inspect)

    build = sub.add_parser("build", help="build every block as an FMI 2.0 co-simulation FMU")
    build.add_argument("--out", default="build/fmus", help="output folder (default build/fmus)")
    build.add_argument("--force", action="store_true", help="rebuild even if the FMUs are current")
    build.add_argument("--with-c-observer", action="store_true",
                       help="also compile the velocity observer written in C (CoopfmuCVelocityObserver.fmu, "
                            "fmus/c_observer/) with the machine's C compiler; see docs/third_party_block.md")
    build.set_defaults(func=cmd_build)

    doc = sub.add_parser("doctor", help="check what a host without Python needs to run our FMUs here")
    doc.add_argument("fmus", nargs="*", default=["build/fmus"], help="FMUs or folders of FMUs (default build/fmus)")
    doc.set_defaults(func=cmd_doctor)

    val = sub.add_parser("validate", help="fmpy validation plus coopfmu's checks (units, dependencies)")
    val.add_argument("dir", nargs="?", default="build/fmus", help="folder of FMUs, or one FMU")
    val.set_defaults(func=cmd_validate)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="coopfmu", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    names = scenario_names()
    _add_reference_parser(sub, names)
    _add_demo_parser(sub)
    _add_run_parser(sub, names)
    _add_fmu_parsers(sub, names)

    from .campaign.cli import add_sweep_parser
    add_sweep_parser(sub)

    cmp_ = sub.add_parser("compare", help="compare runs (performance indices, plots)")
    cmp_.add_argument("dirs", nargs="+", help="run folders holding summary.json and results.csv, or one "
                                               "campaign folder of coopfmu sweep")
    cmp_.add_argument("--out", default=None, help="folder for the comparison plot (default: the first run's parent)")
    cmp_.set_defaults(func=cmd_compare)
    return parser


def _usage_errors() -> dict[type, str]:
    """What the user asked for cannot be done (exit code 2), by error type: how the message starts."""
    return {P.ParameterError: "coopfmu: parameter error: ", OutputFolderError: "coopfmu: output folder: ",
            OutputFileError: "coopfmu: output file: ",
            SystemCheckError: "coopfmu: ", UnknownTargetError: "coopfmu run: ", CampaignError: "coopfmu: campaign error: ",
            PlotWorkersSettingError: "coopfmu: "}


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except RunInterrupted as exc:  # SIGINT/SIGTERM: the run's files are written; exit as a shell reports it
        print(f"coopfmu: run {exc}; results.csv and summary.json hold the completed steps", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:  # Ctrl-C outside a run's steps (building FMUs, plotting): no traceback
        print("coopfmu: interrupted (KeyboardInterrupt); what was written is kept", file=sys.stderr)
        return 128 + signal.SIGINT
    except Exception as exc:  # every error reaches the user with its type and message
        prefix = next((text for kind, text in _usage_errors().items() if isinstance(exc, kind)), None)
        if prefix is not None:
            print(f"{prefix}{exc}", file=sys.stderr)
            return 2
        from plant.robot import InverseKinematicsError
        kind = "unreachable trajectory" if isinstance(exc, InverseKinematicsError) else type(exc).__name__
        print(f"coopfmu: {kind}: {exc}", file=sys.stderr)
        return 1


def process_main() -> NoReturn:
    """The ``coopfmu`` command as a whole process (the console script, ``python -m coopfmu``): :func:`main`, then
    exit with its status.

    By then every file the command writes is written and closed. The interpreter's exit would run the cycle
    collector over every object the process still holds (matplotlib's, the models', the FMUs' modules): 0.12 s of
    the 0.15 s a circle run took to exit. Frozen (``gc.freeze``), they are left to the operating system like the rest
    of the process's memory; atexit handlers and the modules' teardown still run. Not in :func:`main`, which a
    longer-lived process may call many times: there frozen garbage would never be collected.
    """
    code = main()
    gc.freeze()
    sys.exit(code)


if __name__ == "__main__":
    process_main()
