"""Plot workers (coopfmu/plot_workers.py): the figures a command's worker processes draw are the bytes this process
draws; their faults reach the caller as the same errors (or a clear one for a dead worker); they never outlive the
command."""
from __future__ import annotations

import itertools
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from coopfmu import plot_workers as pw
from coopfmu.cosim import run_cosim
from coopfmu.results import CsvRecorder, read_csv
from coopfmu.scenarios import get_scenario
from coopfmu.scenarios.base import PlotError
from foundation.signals import circle as sig
from foundation.signals import column
from foundation.signals.uncertain_length import CTRL, OBJECT

CIRCLE = get_scenario("circle")
#: a short circle run: 56 steps of 9 ms
SHORT_STOP_S = 0.504
WAIT_S = 30.0  # how long a test waits for a process to do what it must (a hang fails, never a slow machine)


def _pool(sc, workers: int) -> pw.PlotPool:
    return pw.PlotPool.start(sc, sc.load_params([]), environ={pw.ENV: str(workers)})


def _png_bytes(folder: Path, names) -> dict[str, bytes]:
    return {name: (folder / name).read_bytes() for name in names}


@pytest.fixture(scope="module")
def circle_run(built_fmus, tmp_path_factory) -> Path:
    """A short circle co-simulation's folder (results.csv, summary.json; no plots)."""
    folder = tmp_path_factory.mktemp("workers") / "proposed"
    run_cosim(CIRCLE, CIRCLE.load_params([]), folder, next(iter(built_fmus.values())).parent, SHORT_STOP_S,
              progress=False, plots=False)
    return folder


def _copy_run(run: Path, to: Path, summary: bool = True) -> Path:
    to.mkdir(parents=True)
    shutil.copyfile(run / "results.csv", to / "results.csv")
    if summary:
        shutil.copyfile(run / "summary.json", to / "summary.json")
    return to


@pytest.mark.parametrize("workers", [2, 0])
def test_the_commands_plots_are_the_bytes_this_process_draws(built_fmus, tmp_path, workers):
    """run_cosim with a pool's plotter (COOPFMU_PLOT_WORKERS=2, =0) writes the PNGs sc.plot_run writes."""
    params = CIRCLE.load_params([])
    folder = tmp_path / "proposed"
    with _pool(CIRCLE, workers) as pool:
        assert len(pool.workers) == workers
        result = run_cosim(CIRCLE, params, folder, next(iter(built_fmus.values())).parent, SHORT_STOP_S,
                           progress=False, plotter=pool.plotter([]))
    names = CIRCLE.plot_names(params)
    assert result.summary["plots"] == names
    saved = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
    assert saved["plots_drawn_by"] == ("2 worker processes" if workers else "this process: COOPFMU_PLOT_WORKERS=0")
    drawn = _png_bytes(folder, names)
    CIRCLE.plot_run(folder, params)
    assert _png_bytes(folder, names) == drawn


def test_uncertain_length_figures_drawn_by_workers_are_the_bytes_this_process_draws(tmp_path):
    """A scenario of three figures, dealt two and one, from a synthetic results.csv."""
    sc = get_scenario("uncertain-length")
    params = sc.load_params([])
    t = np.linspace(0.0, 2.0, 201)
    series = {column(CTRL, "eh_dhat"): 0.7 - 0.1 * t, column(CTRL, "eh_eps1"): 0.01 * np.sin(t),
              column(CTRL, "eh_eps2"): -0.01 * np.sin(t), column(OBJECT, "eh_fint"): 5.0 + np.cos(t),
              column(CTRL, "eh_fint_model"): 5.0 + 0.9 * np.cos(t)}
    with CsvRecorder(tmp_path / "results.csv", list(series)) as rec:
        for k, tk in enumerate(t):
            rec.write(tk, [v[k] for v in series.values()])
    with _pool(sc, 2) as pool:
        drawn = pool.plotter([]).draw(tmp_path, params)
    names = sc.plot_names(params)
    assert [p.name for p in drawn] == names and len(names) == 3
    by_workers = _png_bytes(tmp_path, names)
    assert [p.name for p in sc.plot_run(tmp_path, params, only=names[1:])] == names[1:]
    sc.plot_run(tmp_path, params, only=names[:1])
    assert _png_bytes(tmp_path, names) == by_workers
    assert sc.plot_run(tmp_path, params, read_csv(tmp_path / "results.csv"))  # all of them, in order
    assert _png_bytes(tmp_path, names) == by_workers
    with pytest.raises(ValueError, match="no figure nothing.png"):
        sc.plot_run(tmp_path, params, only=["nothing.png"])


def _drop_columns(run: Path, to: Path, names) -> Path:
    """A copy of ``run`` whose results.csv lacks the columns ``names``."""
    _copy_run(run, to)
    lines = (run / "results.csv").read_text(encoding="utf-8").splitlines()
    header = lines[0].split(",")
    keep = [k for k, name in enumerate(header) if name not in names]
    assert len(keep) == len(header) - len(names), f"{names} not all in {header}"
    rows = [",".join(line.split(",")[k] for k in keep) for line in lines]
    (to / "results.csv").write_text("\n".join(rows) + "\n", encoding="utf-8")
    return to


def test_a_plot_error_in_a_worker_is_the_error_this_process_raises(circle_run, tmp_path):
    """A column only joint_velocity draws (one worker) and one only normal_force draws (the other) are missing:
    this process stops at normal_force, the second figure; so does the pool, whichever worker answers first."""
    params = CIRCLE.load_params([])
    missing = [sig.column(sig.observer_component("A465"), sig.joint("qhatdot", 0)),
               sig.column(sig.CONTACT_COMPONENT, sig.contact_port(params.robot("A255").index, "lambda"))]
    bad = _drop_columns(circle_run, tmp_path / "bad", missing)
    with pytest.raises(PlotError) as here:
        CIRCLE.plot_run(bad, params)
    assert "results.csv" in str(here.value) and missing[1] in str(here.value)
    with _pool(CIRCLE, 2) as pool:
        assert [len(g) for g in pw.deal(CIRCLE.plot_names(params), CIRCLE.plot_costs, 2)] == [2, 2]
        with pytest.raises(PlotError) as there:
            pool.plotter([]).draw(bad, params)
        assert type(there.value) is PlotError and str(there.value) == str(here.value)
        drawn = pool.plotter([]).draw(circle_run, params)  # the pool answers the next job
    assert [p.name for p in drawn] == CIRCLE.plot_names(params)


def _open_for_writing(fifo: Path, held: list) -> None:
    """Open ``fifo`` for writing once a reader has it open (a worker is inside its job); keep it in ``held``."""
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        try:
            held.append(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))
            return
        except OSError:  # ENXIO: no reader yet
            time.sleep(0.01)
    raise AssertionError(f"no plot worker opened {fifo} within {WAIT_S} s")


def _stalled_run(circle_run: Path, to: Path) -> Path:
    """A run folder whose summary.json is a FIFO: a worker drawing it waits, inside its job, for a writer."""
    _copy_run(circle_run, to, summary=False)
    os.mkfifo(to / "summary.json")
    return to


def test_a_worker_killed_inside_its_job_is_a_clear_error(circle_run, tmp_path):
    """One worker (with two, the other could still be on its way into the FIFO when it is closed: it would wait)."""
    params = CIRCLE.load_params([])
    run = _stalled_run(circle_run, tmp_path / "stalled")
    held: list[int] = []
    with _pool(CIRCLE, 1) as pool:
        victim = pool.workers[0].proc

        def kill_inside_the_job() -> None:
            _open_for_writing(run / "summary.json", held)
            victim.send_signal(signal.SIGKILL)
            victim.wait()
            os.close(held.pop())

        killer = threading.Thread(target=kill_inside_the_job)
        killer.start()
        try:
            with pytest.raises(pw.PlotWorkerError) as exc:
                pool.plotter([]).draw(run, params)
        finally:
            killer.join(WAIT_S)
    text = str(exc.value)
    assert f"plot worker 1 (pid {victim.pid}) was killed by SIGKILL (exit status -9) while drawing" in text
    assert str(run) in text and "stderr" in text


def _exited(pid: int) -> bool:
    """The process ``pid`` has ended (gone, or a zombie its new parent has not reaped yet)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text(encoding="utf-8")
    except OSError:
        return True
    return stat.rsplit(")", 1)[1].split()[0] == "Z"


def _wait_exited(pids) -> list[int]:
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline and not all(map(_exited, pids)):
        time.sleep(0.02)
    return [pid for pid in pids if not _exited(pid)]


PARENT = textwrap.dedent("""
    import sys
    from pathlib import Path
    from coopfmu import plot_workers as pw
    from coopfmu.scenarios import get_scenario
    sc = get_scenario("circle")
    params = sc.load_params([])
    pool = pw.PlotPool.start(sc, params, environ={pw.ENV: "2"})
    print(" ".join(str(w.proc.pid) for w in pool.workers), flush=True)
    pool.plotter([]).draw(Path(sys.argv[1]), params)   # stalls inside the workers' jobs
""")


def test_workers_end_when_their_parent_is_killed_inside_a_job(circle_run, tmp_path):
    """SIGKILL to the parent while its workers draw (PR_SET_PDEATHSIG): no worker is left behind."""
    run = _stalled_run(circle_run, tmp_path / "stalled")
    parent = subprocess.Popen([sys.executable, "-c", PARENT, str(run)], stdout=subprocess.PIPE, text=True,
                              encoding="utf-8")
    pids = [int(p) for p in parent.stdout.readline().split()]
    held: list[int] = []
    try:
        assert len(pids) == 2
        _open_for_writing(run / "summary.json", held)
        parent.kill()
        parent.wait()
        assert _wait_exited(pids) == [], "plot workers outlived their parent"
    finally:
        for fd in held:
            os.close(fd)
        for pid in pids:
            if not _exited(pid):
                os.kill(pid, signal.SIGKILL)
        parent.stdout.close()


def _worker_children() -> list[int]:
    """This process's children (zombies too) that run coopfmu.plot_workers."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            ppid = int(stat.read_text(encoding="utf-8").rsplit(")", 1)[1].split()[1])
            cmdline = (stat.parent / "cmdline").read_bytes()
        except (OSError, ValueError, IndexError):
            continue
        zombie = not cmdline and "python" in stat.read_text(encoding="utf-8")
        if ppid == os.getpid() and (b"coopfmu.plot_workers" in cmdline or zombie):
            found.append(int(stat.parent.name))
    return found


def test_workers_exit_at_eof_and_are_waited_for_when_a_run_fails(tmp_path):
    with _pool(CIRCLE, 2) as pool:
        procs = [w.proc for w in pool.workers]
        assert sorted(_worker_children()) == sorted(p.pid for p in procs)
    assert [p.returncode for p in procs] == [0, 0]  # they ended at EOF, by themselves
    with pytest.raises(RuntimeError, match="the run failed"):
        with _pool(CIRCLE, 2) as pool:
            procs = [w.proc for w in pool.workers]
            raise RuntimeError("the run failed")
    assert all(p.returncode is not None for p in procs) and _worker_children() == []
    from coopfmu.cli import main
    assert main(["run", "circle", "--stop-time", "0.5", "--out", str(tmp_path / "r")]) == 2  # SystemCheckError
    assert _worker_children() == []


def test_how_many_workers(monkeypatch):
    """One usable core: none (this process draws); two: two; COOPFMU_PLOT_WORKERS decides; one per figure at most."""
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0})
    assert pw.worker_count({}) == (0, "1 usable core")
    with pw.PlotPool.start(CIRCLE, CIRCLE.load_params([]), environ={}) as pool:
        assert pool.workers == [] and pool.drawn_by == "this process: 1 usable core"
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 3})
    assert pw.worker_count({}) == (2, "2 usable cores")
    assert pw.worker_count({pw.ENV: "0"}) == (0, "COOPFMU_PLOT_WORKERS=0")
    assert pw.worker_count({pw.ENV: " 1 "}) == (1, "COOPFMU_PLOT_WORKERS=1")
    for bad in ("-1", "two", "1.5"):
        with pytest.raises(pw.PlotWorkersSettingError, match=f"COOPFMU_PLOT_WORKERS='{bad}'.*whole number"):
            pw.worker_count({pw.ENV: bad})
    sc = get_scenario("uncertain-length")
    pool = pw.PlotPool.start(sc, sc.load_params([]), environ={pw.ENV: "9"})
    try:
        assert len(pool.workers) == len(sc.plot_names(sc.load_params([]))) == 3
        assert pool.drawn_by == "3 worker processes"
    finally:
        pool.close(kill=True)


def test_figures_are_dealt_to_balance_the_workers():
    """Each figure to one worker; the busiest worker's load is the least any split gives (4 figures: all splits)."""
    names = CIRCLE.plot_names(CIRCLE.load_params([]))
    costs = CIRCLE.plot_costs
    groups = pw.deal(names, costs, 2)
    assert sorted(itertools.chain(*groups)) == sorted(names)
    assert all(g == [n for n in names if n in g] for g in groups)  # each in the order plot_run writes them
    best = min(max(sum(costs[n] for n, w in zip(names, split) if w == k) for k in (0, 1))
               for split in itertools.product((0, 1), repeat=len(names)))
    assert max(sum(costs[n] for n in g) for g in groups) == pytest.approx(best)
    assert sorted(pw.deal(names, costs, 9)) == sorted([n] for n in names)
    assert pw.deal(["a.png", "b.png", "c.png"], {}, 2) == [["a.png", "c.png"], ["b.png"]]  # missing costs count 1


def test_what_a_worker_writes_to_stderr_reaches_this_process_stderr_once(capfd):
    """A plot's warnings, written by a worker, are relayed after its answer, as drawing here would print them."""
    with _pool(CIRCLE, 1) as pool:
        worker = pool.workers[0]
        os.write(worker.stderr.fileno(), "UserWarning: a plot's warning – ü\n".encode("utf-8"))
        worker.relay_stderr()
        worker.relay_stderr()
    assert capfd.readouterr().err == "UserWarning: a plot's warning – ü\n"


def _has_loaded(pid: int, library: str) -> bool:
    """Whether process ``pid`` has mapped a shared library whose path contains ``library``."""
    return library in Path(f"/proc/{pid}/maps").read_text(encoding="utf-8", errors="replace")


def test_workers_import_one_after_the_other():
    """The second worker imports nothing beyond the standard library until the first has imported (or is gone):
    both importing beside a run would take three cores of two. Held here by stopping the first at its start."""
    pool = _pool(CIRCLE, 2)
    try:
        first, second = (w.proc.pid for w in pool.workers)
        os.kill(first, signal.SIGSTOP)
        time.sleep(2.0)  # far longer than the second needs to import numpy when nothing holds it
        assert not _has_loaded(second, "_multiarray_umath"), "the second worker imported before the first had"
        os.kill(first, signal.SIGKILL)  # gone before it imported: the second goes on
        deadline = time.monotonic() + WAIT_S
        while not _has_loaded(second, "ft2font") and time.monotonic() < deadline:
            time.sleep(0.05)
        assert _has_loaded(second, "ft2font"), "the second worker never imported matplotlib after the first died"
    finally:
        pool.close(kill=True)
