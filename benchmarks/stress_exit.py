"""Stress the process exit: many fresh processes, each a short circle co-simulation; every one must exit 0.

About 2 in 100 ``coopfmu run circle`` processes used to abort after writing everything (``corrupted double-linked
list``, exit 134). The cause was pythonfmu 0.7.0's binary, which our former loader kept loaded to the end:
its library destructor ``finalizePythonInterpreter`` assigns to its static ``std::shared_ptr<PyState>`` after the C++
static destructors (run first by ``exit``) have destroyed it and freed the 128-byte block it points to
(valgrind: "Invalid read of size 4 ... in finalizePythonInterpreter ... Address ... is 8 bytes inside a block of
size 128 free'd ... by __run_exit_handlers"). The decrement lands on the free-list pointer glibc keeps in that
block, and whether glibc later notices depends on how the heap happens to be laid out: a few exits in a hundred.
Our binary (fmus/native/) never loads pythonfmu's binary and has no library destructor.

    python benchmarks/stress_exit.py [--runs 300] [--jobs 2] [--stop-time 0.099] [--binary ours|pythonfmu]

``--binary pythonfmu`` runs the same FMUs with pythonfmu's own linux64 binary, for comparison. Prints every
failure (exit status and the end of its stderr), the count, and the wall time; exits 1 if any run failed.
"""
from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # this checkout's packages, not an installed copy


def fmu_folder(kind: str, work: Path) -> Path:
    """Our FMUs built once (every run then finds them current), or copies with pythonfmu's binary."""
    from fmus.build import build_all
    from fmus.native_build import has_loader, with_pythonfmu_binary

    ours = work / "fmus"
    built = build_all(ours)
    if not all(has_loader(path) for path, _ in built.values()):
        raise SystemExit(f"the FMUs in {ours} were built without our binary (no C compiler?)")
    if kind == "ours":
        return ours
    copies = work / "fmus_pythonfmu"
    copies.mkdir()
    for model, (path, _) in built.items():
        with_pythonfmu_binary(path, copies / path.name, model)
        shutil.copy2(path.with_suffix(".build.json"), copies / f"{model}.build.json")
    return copies


def one_run(k: int, fmus: Path, work: Path, stop_time: str) -> tuple[int, int, str]:
    out = work / f"run{k}"
    proc = subprocess.run([sys.executable, "-m", "coopfmu.cli", "run", "circle", "--stop-time", stop_time,
                           "--fmu-dir", str(fmus), "--out", str(out)], capture_output=True, text=True,
                          encoding="utf-8", errors="replace", cwd=str(ROOT))
    complete = (out / "summary.json").is_file() and (out / "results.csv").is_file()
    shutil.rmtree(out, ignore_errors=True)
    return k, proc.returncode if complete else (proc.returncode or -999), proc.stderr[-1500:]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=int, default=300)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--stop-time", default="0.099", help="simulated span of each run [s] (a multiple of 9 ms)")
    parser.add_argument("--binary", choices=("ours", "pythonfmu"), default="ours")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="coopfmu_stress_") as tmp:
        work = Path(tmp)
        fmus = fmu_folder(args.binary, work)
        t0 = time.perf_counter()
        with ThreadPoolExecutor(max_workers=args.jobs) as pool:
            runs = list(pool.map(lambda k: one_run(k, fmus, work, args.stop_time), range(args.runs)))
        wall_s = time.perf_counter() - t0
    failed = [(k, code, err) for k, code, err in runs if code != 0]
    for k, code, err in failed:
        print(f"run {k}: exit {code}\n{err}\n")
    print(f"{args.binary} binary: {args.runs - len(failed)} of {args.runs} processes exited 0 "
          f"({len(failed)} failed), circle to {args.stop_time} s each, {args.jobs} at a time, "
          f"{wall_s:.0f} s wall time ({wall_s / args.runs:.2f} s per process)")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
