"""Campaigns (issue 12): a grid on a local Dask cluster gives exactly the figures of the same runs done
alone, a failing run is a failed row while the others finish, a killed campaign resumes without redone,
duplicate or partial rows, ``--scheduler`` against a scheduler started here gives the same rows, and bad
input fails before any run.

Runs stop at 0.504 s (56 controller samples) of the circle task to keep the suite fast; the run made
to fail has a contact stiffness of 1e9 N/m, which the parameter loader accepts (>= 0) but which the
plant's fixed 1 ms RK4 step cannot integrate: the object's contact mode, sqrt(k/m) = sqrt(1e9/0.4) =
5e4 rad/s, times the step is 50, far outside RK4's stability limit of about 2.8, so the run fails in its
first steps.
"""
from __future__ import annotations

import csv
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from coopfmu.campaign import CampaignError, sweep
from coopfmu.campaign.execute import _row, dask_client, execute
from coopfmu.campaign.plan import make_plan, split_values
from coopfmu.campaign.store import RunsTable, open_campaign
from coopfmu.cosim import DEFAULT_FMU_DIR, ensure_fmus, run_cosim
from coopfmu.scenarios import get_scenario

ROOT = Path(__file__).resolve().parents[1]
STOP_S = 0.504
STIFFNESS = "object.normal_stiffness_N_per_m"
GRID = ["controller=baseline,proposed", f"{STIFFNESS}=1e4,4e4"]
UNSTABLE_STIFFNESS = 1e9


def _rows(folder: Path) -> list[dict[str, str]]:
    with open(folder / "runs.csv", encoding="utf-8", newline="") as f:
        return list(csv.DictReader(f))


def _env() -> dict[str, str]:
    """Child processes import this worktree's packages, as the test process does."""
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}


@pytest.fixture(scope="module")
def fmu_dir() -> Path:
    ensure_fmus(DEFAULT_FMU_DIR)
    return DEFAULT_FMU_DIR.resolve()


@pytest.fixture(scope="module")
def local_grid(tmp_path_factory, fmu_dir):
    """2 controllers x 3 stiffnesses (one unstable) on a local cluster of 2 worker processes."""
    out = tmp_path_factory.mktemp("grid") / "campaign"
    params = ["controller=baseline,proposed", f"{STIFFNESS}=1e4,4e4,{UNSTABLE_STIFFNESS:g}"]
    result = sweep("circle", params, out=out, stop_time_s=STOP_S, workers=2, fmu_dir=fmu_dir, progress=False)
    return result, _rows(out)


def test_grid_rows_equal_single_runs_exactly(local_grid, tmp_path, fmu_dir):
    result, rows = local_grid
    sc = get_scenario("circle")
    ok = [r for r in rows if r["status"] == "ok"]
    assert len(rows) == 6 and len(ok) == 4
    for row in ok:
        alone = run_cosim(sc, sc.load_params({"controller": row["controller"], STIFFNESS: float(row[STIFFNESS])}),
                          tmp_path / row["run_id"], fmu_dir=fmu_dir, stop_time_s=STOP_S, progress=False, plots=False)
        figures = sc.figures(alone.summary)
        assert figures, "the circle scenario has figures"
        for name in result.plan.figure_names:
            cell = row[name]
            if name in figures:
                assert float(cell) == figures[name], (row["run_id"], name)  # bit for bit: same run
            else:
                assert cell == ""
    # the stiffer contact really changes the run: the grid is not comparing a run with itself
    by = {(r["controller"], float(r[STIFFNESS])): float(r["A465.force_index_n"]) for r in ok}
    assert by[("proposed", 1e4)] != by[("proposed", 4e4)]


def test_failed_run_is_recorded_while_the_others_finish(local_grid):
    result, rows = local_grid
    failed = [r for r in rows if r["status"] == "failed"]
    assert {float(r[STIFFNESS]) for r in failed} == {UNSTABLE_STIFFNESS} and len(failed) == 2
    for r in failed:
        assert "MasterError" in r["error"] and "fmi2DoStep" in r["error"], r["error"]
        assert all(r[name] == "" for name in result.plan.figure_names)
    assert result.report.ok == 4 and result.report.failed == 2


def test_workers_reuse_unpacked_fmus(local_grid):
    result, _ = local_grid
    n_fmus = len(get_scenario("circle").fmu_models)
    # each of the 2 workers unpacks each FMU once, and once more after each failed run (a failure may be
    # fmi2Fatal, which FMI 2.0 makes final for every instance of that binary): fewer than once per run
    failed = result.report.failed
    assert 0 < result.report.fmu_extractions <= (2 + failed) * n_fmus < 6 * n_fmus


def test_each_run_folder_holds_its_results(local_grid):
    result, rows = local_grid
    import json
    for r in rows:
        folder = result.folder / r["run_dir"]
        summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
        assert (folder / "results.csv").is_file()
        if r["status"] == "ok":
            assert float(r["A255.force_index_n"]) == summary["robots"]["A255"]["force_index_n"]
    pngs = sorted(p.name for p in result.folder.glob("*.png"))
    assert f"A465.force_index_n__vs__{STIFFNESS}.png" in pngs


def test_kill_then_resume_completes_without_redone_duplicate_or_partial_rows(tmp_path, fmu_dir):
    out = tmp_path / "campaign"
    args = ["sweep", "circle", "--param", "controller=baseline,proposed", "--param", f"{STIFFNESS}=1e4,2e4,4e4",
            "--stop-time", str(STOP_S), "--workers", "2", "--fmu-dir", str(fmu_dir), "--out", str(out)]
    proc = subprocess.Popen([sys.executable, "-m", "coopfmu", *args], cwd=ROOT, env=_env(),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 90
        while not ((out / "runs.csv").is_file() and len(_rows(out)) >= 1):
            assert proc.poll() is None, "the campaign ended before it could be killed"
            assert time.monotonic() < deadline, "no row within 90 s"
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        try:  # the workers notice their parent's death and exit; make sure of it
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    before = (out / "runs.csv").read_bytes()
    kept = before[: before.rfind(b"\n") + 1]  # a row being written at the kill may be cut: it is dropped
    n_kept = len(_rows(out)) if before.endswith(b"\n") else len(_rows(out)) - 1
    assert 1 <= n_kept < 6

    result = sweep("circle", ["controller=baseline,proposed", f"{STIFFNESS}=1e4,2e4,4e4"], out=out,
                   stop_time_s=STOP_S, workers=2, fmu_dir=fmu_dir, resume=True, progress=False)
    after = (out / "runs.csv").read_bytes()
    assert after.startswith(kept)  # the finished rows are untouched
    rows = _rows(out)
    ids = [r["run_id"] for r in rows]
    assert len(ids) == len(set(ids)) == 6 == len(result.plan.runs)
    assert set(ids) == {r.run_id for r in result.plan.runs}
    assert result.report.skipped == n_kept and result.report.ok == 6 - n_kept, [r["error"] for r in rows]  # nothing redone
    assert all(r["status"] == "ok" and r["A465.force_index_n"] for r in rows)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_for_port(port: int, timeout_s: float = 60.0) -> None:
    """Until something listens on the loopback ``port`` (a scheduler is started before a sweep uses it: a
    refused port fails the sweep at once)."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            return
        except OSError:
            assert time.monotonic() < deadline, f"no scheduler listening on port {port} after {timeout_s} s"
            time.sleep(0.1)


def test_scheduler_address_gives_the_same_rows(local_grid, tmp_path, fmu_dir):
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    dask = [sys.executable, "-m", "dask"]
    env = _env()
    procs = [subprocess.Popen([*dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                              cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              start_new_session=True)]
    try:
        _wait_for_port(port)
        procs.append(subprocess.Popen([*dask, "worker", address, "--nworkers", "2", "--nthreads", "1",
                                       "--no-dashboard"], cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL, start_new_session=True))
        out = tmp_path / "remote"
        result = sweep("circle", GRID, out=out, stop_time_s=STOP_S, scheduler=address, fmu_dir=fmu_dir,
                       progress=False, connect_timeout_s=30)
    finally:
        for p in reversed(procs):
            try:
                os.killpg(p.pid, signal.SIGTERM)
                p.wait(15)
            except (ProcessLookupError, subprocess.TimeoutExpired):
                os.killpg(p.pid, signal.SIGKILL)
    local = {r["run_id"]: r for r in local_grid[1]}
    rows = _rows(out)
    assert len(rows) == 4 and result.report.ok == 4
    for r in rows:
        same = local[r["run_id"]]  # the same run ids: the same parameter values
        for name in result.plan.figure_names:
            assert r[name] == same[name], name


# --- bad input: a clear message before any run starts ------------------------------------------------------
BAD_INPUTS = [
    (["no.such_key=1,2"], {}, "unknown parameter 'no.such_key'"),
    ([f"{STIFFNESS}=stiff,2e4"], {}, "expects float"),
    ([f"{STIFFNESS}=-1,2e4"], {}, "out of range"),
    (["controller=baseline,tanh"], {}, "not one of"),
    ([f"{STIFFNESS}="], {}, "empty value list"),
    ([f"{STIFFNESS}=1e4,,2e4"], {}, "empty value"),
    ([f"{STIFFNESS}=1e4:"], {"samples": 3}, "malformed range"),
    ([f"{STIFFNESS}=5e4:1e4"], {"samples": 3}, "LOW must be < HIGH"),
    ([f"{STIFFNESS}=1e4:5e4"], {}, "needs --samples"),
    (["controller=a:b"], {"samples": 2}, "only a number can be sampled"),
    ([f"{STIFFNESS}=-5:5"], {"samples": 2}, "out of range"),
    # a swept key is checked by the typed field it feeds, as --set is: an efficiency is in (0, 1]
    (["robots.A255.motor.gear_efficiency=0.9,50"], {},
     r"robots.A255.motor.gear_efficiency = 50.0 is out of range \(expected \(0, 1\]\)"),
    (["robots.A465.motor.gear_efficiency=0.5:1.5"], {"samples": 2}, r"expected \(0, 1\]"),
]


@pytest.mark.parametrize("params,kw,message", BAD_INPUTS)
def test_bad_input_fails_before_any_run(tmp_path, params, kw, message):
    out = tmp_path / "never"
    with pytest.raises(CampaignError, match=message):
        sweep("circle", params, out=out, stop_time_s=STOP_S, workers=1, progress=False, **kw)
    assert not out.exists()


def test_unreachable_scheduler_fails_at_once(tmp_path):
    """A loopback port nobody listens on is refused at once: the sweep fails well within its 10 s wait (it
    used to take all of it), before anything is written."""
    out = tmp_path / "never"
    t0 = time.monotonic()
    with pytest.raises(CampaignError, match="no Dask scheduler reachable.*refused"):
        sweep("circle", GRID, out=out, stop_time_s=STOP_S, scheduler=f"tcp://127.0.0.1:{_free_port()}",
              connect_timeout_s=10, progress=False)
    assert time.monotonic() - t0 < 5
    assert not out.exists()


@pytest.mark.parametrize("argv,message", [
    (["--scheduler", "bogus://x"], "unknown protocol 'bogus'"),
    (["--scheduler", f"tcp://127.0.0.1:{_free_port()}"], "Connection refused"),
    (["--connect-timeout", "-5"], "argument --connect-timeout: must be a finite number > 0, got '-5'"),
    (["--workers", "0"], "argument --workers: must be at least 1"),
    (["--samples", "x"], "argument --samples: expected an integer"),
    (["--stop-time", "nan"], "argument --stop-time: must be a finite number > 0"),
])
def test_sweep_options_fail_once_quickly_naming_the_option(tmp_path, argv, message):
    """A bad scheduler address or option value: one message naming it, exit code 2, no traceback, no hang (a
    bogus address used to print its error, hang 20 s, then a Client.__del__ traceback)."""
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "coopfmu", "sweep", "circle", "--param", "controller=baseline",
                           "--stop-time", str(STOP_S), *argv, "--out", str(tmp_path / "c")], cwd=ROOT, env=_env(),
                          capture_output=True, text=True, encoding="utf-8", timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert message in proc.stderr and "Traceback" not in proc.stderr, proc.stderr
    assert time.monotonic() - t0 < 15  # the interpreter and the plan; no connection wait
    assert not (tmp_path / "c").exists()


def test_cli_reports_bad_input_with_exit_code_2(tmp_path, capsys):
    from coopfmu.cli import main
    code = main(["sweep", "circle", "--param", f"{STIFFNESS}=1e4,oops", "--out", str(tmp_path / "x")])
    assert code == 2
    err = capsys.readouterr().err
    assert "campaign error" in err and STIFFNESS in err and "oops" in err


# --- plan and store, without runs -----------------------------------------------------------------------
def test_plan_is_a_full_factorial_grid_crossed_with_seeded_samples():
    sc = get_scenario("circle")
    plan = make_plan(sc, ["controller=baseline,proposed", "simulation.force_noise_seed=1:1000",
                          "object.friction_coefficient=0.3:0.8"], samples=3, seed=7, stop_time_s=STOP_S)
    again = make_plan(sc, ["controller=baseline,proposed", "simulation.force_noise_seed=1:1000",
                           "object.friction_coefficient=0.3:0.8"], samples=3, seed=7, stop_time_s=STOP_S)
    other = make_plan(sc, ["controller=baseline,proposed", "simulation.force_noise_seed=1:1000",
                           "object.friction_coefficient=0.3:0.8"], samples=3, seed=8, stop_time_s=STOP_S)
    assert [r.run_id for r in plan.runs] == [r.run_id for r in again.runs]
    assert {r.run_id for r in plan.runs}.isdisjoint(r.run_id for r in other.runs)
    assert len(plan.runs) == 6
    points = {(r.values["simulation.force_noise_seed"], r.values["object.friction_coefficient"]) for r in plan.runs}
    assert len(points) == 3  # both controllers meet the same 3 random points
    for seed, mu in points:
        assert isinstance(seed, int) and 1 <= seed <= 1000 and 0.3 <= mu <= 0.8


def test_run_id_depends_on_values_not_on_spelling():
    sc = get_scenario("circle")
    a = make_plan(sc, [f"{STIFFNESS}=1e4", "controller=baseline"], stop_time_s=STOP_S)
    b = make_plan(sc, ["controller.variant=baseline", f"{STIFFNESS}=10000"], stop_time_s=STOP_S)
    c = make_plan(sc, [f"{STIFFNESS}=1e4", "controller=baseline"], stop_time_s=2 * STOP_S)
    assert a.runs[0].run_id == b.runs[0].run_id != c.runs[0].run_id


def test_split_values_keeps_lists_together():
    assert split_values("[1, 2, 3],[4,5,6], 7") == ["[1, 2, 3]", "[4,5,6]", "7"]
    assert split_values('"a,b",c') == ['"a,b"', "c"]


def test_a_row_cut_by_a_kill_is_dropped_on_resume(tmp_path):
    sc = get_scenario("circle")
    plan = make_plan(sc, ["controller=baseline,proposed"], stop_time_s=STOP_S)
    table = open_campaign(tmp_path, plan, resume=False)
    table.append(_row(plan, plan.runs[0], tmp_path, {"status": "failed", "error": "boom, with a comma\nand a line"}))
    whole = (tmp_path / "runs.csv").read_bytes()
    with open(tmp_path / "runs.csv", "ab") as f:
        f.write(whole.splitlines(keepends=True)[-1][:17])  # a partial second row, as a kill could leave
    reopened = open_campaign(tmp_path, plan, resume=True)
    assert (tmp_path / "runs.csv").read_bytes() == whole
    assert reopened.finished_ids == {plan.runs[0].run_id}
    assert reopened.rows[0]["error"] == "boom, with a comma | and a line"
    with pytest.raises(CampaignError, match="already has a row"):
        reopened.append({"run_id": plan.runs[0].run_id, "status": "ok"})
    with pytest.raises(CampaignError, match="already holds a campaign"):
        open_campaign(tmp_path, plan, resume=False)
    different = make_plan(sc, ["controller=baseline"], stop_time_s=STOP_S)
    with pytest.raises(CampaignError, match="plans other runs"):
        open_campaign(tmp_path, different, resume=True)


@pytest.mark.parametrize("edit,message", [
    (lambda row, other: row.replace(f"{row.split(',')[0]},", "r000000000000,", 1), "'r000000000000' is not a run"),
    (lambda row, other: row.replace(",20000.0,", ",12345.0,", 1), r"'12345.0' \(the plan: '20000.0'\)"),
    (lambda row, other: other, "appears twice"),
])
def test_resume_refuses_an_edited_or_foreign_row_naming_its_line(tmp_path, edit, message):
    """Issue 17: --resume accepted a runs.csv whose rows were edited (a changed id and mass): 7 rows for 6
    planned runs. Every row must be a run of the plan, once, with the plan's values."""
    sc = get_scenario("circle")
    plan = make_plan(sc, ["controller=baseline,proposed", f"{STIFFNESS}=1e4,2e4"], stop_time_s=STOP_S)
    table = open_campaign(tmp_path, plan, resume=False)
    for run in plan.runs[:2]:
        table.append(_row(plan, run, tmp_path, {"status": "failed", "error": "x"}))
    lines = (tmp_path / "runs.csv").read_text(encoding="utf-8").splitlines(keepends=True)
    assert ",20000.0," in lines[2]
    lines[2] = edit(lines[2], lines[1])
    (tmp_path / "runs.csv").write_text("".join(lines), encoding="utf-8")
    with pytest.raises(CampaignError, match=rf"runs\.csv: line 3: .*{message}"):
        open_campaign(tmp_path, plan, resume=True)


def test_a_new_campaign_needs_an_empty_folder(tmp_path):
    sc = get_scenario("circle")
    plan = make_plan(sc, ["controller=baseline,proposed"], stop_time_s=STOP_S)
    (tmp_path / "notes.txt").write_text("mine", encoding="utf-8")
    with pytest.raises(CampaignError, match="is not empty .*notes.txt"):
        open_campaign(tmp_path, plan, resume=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]


def test_a_worker_that_dies_is_replaced_and_its_run_failed(tmp_path, fmu_dir):
    sc = get_scenario("circle")
    plan = make_plan(sc, ["controller=baseline,proposed", f"{STIFFNESS}=1e4,2e4"], stop_time_s=STOP_S)
    victim = plan.runs[1].run_id
    with dask_client(workers=2) as client:
        table = open_campaign(tmp_path, plan, resume=False)
        report = execute(plan, table, client, tmp_path, fmu_dir, progress=False, run_fn=_die_on_second_run)
        client.wait_for_workers(2, timeout=30)  # the nanny started a new worker
    rows = {r["run_id"]: r for r in _rows(tmp_path)}
    assert rows[victim]["status"] == "failed" and "KilledWorker" in rows[victim]["error"]
    assert [r["status"] for k, r in rows.items() if k != victim] == ["ok"] * 3
    assert report.failed == 1 and report.ok == 3


def _die_on_second_run(scenario_name, overrides, run_dir, fmu_dir, stop_time_s):
    """Stands in for a run whose FMU crashes its process (the worker exits without a Python exception)."""
    from coopfmu.campaign.execute import run_in_worker
    if overrides.get("controller.variant") == "baseline" and overrides.get(STIFFNESS) == 2e4:
        os._exit(70)
    return run_in_worker(scenario_name, overrides, run_dir, fmu_dir, stop_time_s)


def test_compare_reads_a_campaign_folder(local_grid, tmp_path):
    """``coopfmu compare CAMPAIGN`` compares exactly the ok runs, labelled by their parameters, with the
    figures runs.csv holds for them, and names the failed ones."""
    from coopfmu.campaign.cli import compare_campaign, format_runs_table

    result, rows = local_grid
    comparison = compare_campaign(result.folder, tmp_path, print_table=False)
    ok = [r for r in rows if r["status"] == "ok"]
    labels = [f"controller={r['controller']}, {STIFFNESS}={r[STIFFNESS]}" for r in ok]
    assert [run["label"] for run in comparison["runs"]] == labels
    for label, row in zip(labels, ok):
        for robot in ("A465", "A255"):
            for key in ("position_index_m", "force_index_n"):
                assert comparison["indices"][robot][key][label] == float(row[f"{robot}.{key}"]), (label, key)
    table = format_runs_table(result.plan, rows)
    assert all(f"failed {r['run_id']}: " in table for r in rows if r["status"] == "failed")
