"""Results you can trust (issue 17): one run owns its output folder, every ending writes a true summary, a
write fault loses nothing already written, the run's size is bounded before time zero, values are exact,
the last row an FMU computed is kept, and messages say what is wrong.

Faults are real: a second process writing into the same folder, signals sent to a child, a file size limit
(``ulimit -f``, RLIMIT_FSIZE) on the child, FMUs and archives damaged as a download or another tool would.
Each test names the defect of the issue it pins.
"""
from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent / "master_fmus"))
import master_test_support as support  # noqa: E402

from master import (  # noqa: E402
    ComponentSpec, MasterError, Observer, OutputFolderError, ParameterValue, RunFolder, SystemCheckError, SystemSpec,
    run_system, write_ssp,
)
from master.run_folder import MANIFEST  # noqa: E402
from master.system import MAX_BASE_STEPS  # noqa: E402

MODES = support.C_FAULT_MODES
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def fmus(tmp_path_factory, c_fmus):
    return {**support.build_all(tmp_path_factory.mktemp("results_fmus")), **c_fmus}


def summary_of(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text(encoding="utf-8"))


def rows_of(out: Path) -> tuple[list[str], np.ndarray]:
    """Header and rows of results.csv, which must end with a whole line and hold whole rows only."""
    text = (out / "results.csv").read_text(encoding="utf-8")
    assert text.endswith("\n") and "\0" not in text
    lines = text.split("\n")[:-1]
    header = lines[0].split(",")
    rows = [line.split(",") for line in lines[1:]]
    assert all(len(r) == len(header) for r in rows)
    return header, np.array(rows, dtype=float).reshape(-1, len(header))


def blocking_system(fmus, marker: Path, **extra) -> SystemSpec:
    """A ramp and the Python FMU 'bad' that blocks in its do_step from t = 0.3 s until ``marker.release``."""
    bad = ComponentSpec("bad", str(fmus["faulty"]), parameters=[ParameterValue("mode", "", 7), ParameterValue(
        "fail_at", "", 0.25), ParameterValue("marker", "", str(marker))])
    ramp = ComponentSpec("src", str(fmus["ramp"]), parameters=[ParameterValue("slope", "", 1.0)])
    return SystemSpec(components=[*extra.get("first", []), ramp, bad], stop_time=1.0, step_size=0.1)


def master_run(*args: str, **kwargs):
    return subprocess.run([sys.executable, "-m", "master", "run", *args, "--no-progress"], capture_output=True,
                          text=True, encoding="utf-8", timeout=kwargs.pop("timeout", 120), cwd=ROOT, **kwargs)


# ---- 1. one run owns its folder ----------------------------------------------------------------------------

def test_a_second_run_into_the_same_folder_refuses_at_once(fmus, tmp_path):
    """Two runs into one --out at once both exited 0 and left a results.csv full of NUL bytes."""
    marker, out = tmp_path / "blocked", tmp_path / "out"
    ssp = write_ssp(tmp_path / "blocking.ssp", blocking_system(fmus, marker))
    first, _ = support.start([sys.executable, "-m", "master", "run", str(ssp), "--out", str(out), "--no-progress"])
    try:
        support.wait_for(marker.exists, "the first run to block")
        t0 = time.monotonic()
        second = master_run(str(fmus["cfault"]), "--out", str(out))
        assert second.returncode == 2 and time.monotonic() - t0 < 20
        assert "another run is writing into this folder" in second.stderr and str(out) in second.stderr
        Path(f"{marker}.release").touch()
        assert first.wait(60) == 0
    finally:
        first.kill()
    header, data = rows_of(out)
    assert header == ["time", "src.y", "bad.y"] and len(data) == 11  # only the first run's rows
    assert summary_of(out)["status"] == "completed"


def test_a_folder_holding_a_previous_run_needs_overwrite_which_removes_only_its_files(fmus, tmp_path):
    """A run into a folder that held a circle run overwrote silently and kept the old circle.ssp and PNGs."""
    out = tmp_path / "out"
    with RunFolder.claim(out, kind="run") as previous:  # what a scenario run leaves: an SSP, plots, results
        for name in ("circle.ssp", "paths_yz.png", "results.csv", "summary.json"):
            previous.file(name).write_text("previous run", encoding="utf-8")
    with pytest.raises(OutputFolderError, match=r"holds a previous run .*circle.ssp.*--overwrite"):
        run_system(fmus["cfault"], out)
    assert (out / "circle.ssp").read_text(encoding="utf-8") == "previous run"  # refused: nothing touched
    run_system(fmus["cfault"], out, overwrite=True)
    assert sorted(p.name for p in out.iterdir()) == sorted([MANIFEST, "results.csv", "summary.json"])
    assert summary_of(out)["status"] == "completed"


def test_a_run_killed_while_it_replaced_a_file_still_owns_the_temporary_file(fmus, tmp_path):
    """A SIGKILL while summary.json (or the SSP) was replaced leaves NAME.xxxx.tmp; it is the run's own, so a
    rerun with --overwrite (a resumed campaign's run) removes it instead of refusing the folder."""
    out = tmp_path / "out"
    with RunFolder.claim(out, kind="run") as previous:
        previous.file("summary.json").write_text("{}", encoding="utf-8")
        (out / "summary.json.k2j3h4.tmp").write_text("half", encoding="utf-8")  # what atomic_output leaves
    run_system(fmus["cfault"], out, overwrite=True)
    assert sorted(p.name for p in out.iterdir()) == sorted([MANIFEST, "results.csv", "summary.json"])
    (out / "results.csv.tmp").write_text("not a temporary file of atomic_output", encoding="utf-8")
    (out / "notes.tmp").write_text("mine", encoding="utf-8")
    with pytest.raises(OutputFolderError, match=r"no run recorded \(notes.tmp, results.csv.tmp\)"):
        run_system(fmus["cfault"], out, overwrite=True)


def test_files_no_run_wrote_are_never_removed(fmus, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine", encoding="utf-8")
    for overwrite in (False, True):
        with pytest.raises(OutputFolderError, match="no coopfmu run wrote it"):
            run_system(fmus["cfault"], out, overwrite=overwrite)
    assert [p.name for p in out.iterdir()] == ["notes.txt"]  # refused: left as it was
    with RunFolder.claim(tmp_path / "run", kind="run") as previous:
        previous.file("results.csv").write_text("x", encoding="utf-8")
    (tmp_path / "run" / "notes.txt").write_text("mine", encoding="utf-8")
    with pytest.raises(OutputFolderError, match=r"files that no run recorded \(notes.txt\)"):
        run_system(fmus["cfault"], tmp_path / "run", overwrite=True)
    assert (out / "notes.txt").is_file() and (tmp_path / "run" / "results.csv").read_text(encoding="utf-8") == "x"


def test_a_killed_rerun_leaves_no_summary_of_the_run_before(fmus, tmp_path):
    """A rerun into a folder that held a previous run left that run's summary.json ('completed', all steps)
    beside the new, killed run's results.csv."""
    marker, out = tmp_path / "blocked", tmp_path / "out"
    run_system(fmus["cfault"], out)
    assert summary_of(out)["status"] == "completed"
    ssp = write_ssp(tmp_path / "blocking.ssp", blocking_system(fmus, marker))
    proc, _ = support.start([sys.executable, "-m", "master", "run", str(ssp), "--out", str(out), "--overwrite",
                             "--no-progress"])
    try:
        support.wait_for(marker.exists, "the rerun to block")
        proc.kill()
        proc.wait(30)
    finally:
        proc.kill()
    assert not (out / "summary.json").exists()
    header, data = rows_of(out)
    assert header == ["time", "src.y", "bad.y"] and len(data) == 4  # t0 and the three steps before the block


@pytest.mark.parametrize("command", [["master", "run"], ["coopfmu", "run"]])
def test_an_empty_out_is_an_error(fmus, tmp_path, command):
    """--out "" wrote into the current directory."""
    proc = subprocess.run([sys.executable, "-m", *command, str(fmus["cfault"]), "--out", ""], capture_output=True,
                          text=True, encoding="utf-8", timeout=60, cwd=tmp_path)
    assert proc.returncode == 2 and "--out: expected a folder, got an empty path" in proc.stderr
    assert list(tmp_path.iterdir()) == []


def test_the_demo_renews_its_own_folder_and_only_that(built_fmus, tmp_path, capsys):
    """python3 -m coopfmu demo --out results, run twice, replaces the first demo's files; a folder holding a
    file no run wrote is refused (and keeps it); a run into the demo's folder needs --overwrite."""
    from coopfmu.cli import main

    out, fmu_dir = tmp_path / "results", str(next(iter(built_fmus.values())).parent)
    demo = ["demo", "--out", str(out), "--stop-time", "0.09", "--fmu-dir", fmu_dir]
    assert main(demo) == 0
    first = {p.name: p.stat().st_mtime_ns for p in (out / "baseline").iterdir()}
    assert main(demo) == 0
    assert {p.name for p in out.iterdir()} == {MANIFEST, "baseline", "proposed", "comparison.json", "comparison.png"}
    assert {p.name for p in (out / "baseline").iterdir()} == set(first)
    assert all((out / "baseline" / n).stat().st_mtime_ns > t for n, t in first.items() if n != MANIFEST)
    assert summary_of(out / "proposed")["status"] == "completed"
    capsys.readouterr()
    assert main(["run", "circle", "--out", str(out), "--stop-time", "0.09", "--fmu-dir", fmu_dir]) == 2
    assert "holds a previous demo" in capsys.readouterr().err
    (out / "notes.txt").write_text("mine", encoding="utf-8")
    assert main(demo) == 2 and "notes.txt" in capsys.readouterr().err
    assert (out / "notes.txt").is_file() and (out / "comparison.json").is_file()


# ---- 2. every ending writes a true summary --------------------------------------------------------------

def test_a_second_signal_while_the_fmus_are_freed_skips_the_freeing_not_the_summary(fmus, tmp_path):
    """A second signal 5-30 ms after the first lost summary.json (the handlers were restored before the FMUs
    were freed) and showed a raw KeyboardInterrupt. Here the first SIGINT lands inside a step, the second while
    the C FMU 'slow' sleeps 4 s in fmi2Terminate."""
    marker, out = tmp_path / "blocked", tmp_path / "out"
    slow = ComponentSpec("slow", str(fmus["cfault"]), parameters=[ParameterValue("mode", "", MODES["slow_teardown"]),
                                                                   ParameterValue("sleep_s", "", 4.0)])
    ssp = write_ssp(tmp_path / "blocking.ssp", blocking_system(fmus, marker, first=[slow]))
    proc, lines = support.start([sys.executable, "-m", "coopfmu", "run", str(ssp), "--out", str(out)])
    try:
        support.wait_for(marker.exists, "the FMU to block")
        proc.send_signal(signal.SIGINT)
        support.wait_for_line(lines, "received: stopping after the current step")
        Path(f"{marker}.release").touch()
        time.sleep(1.5)  # the step ends at once; 'slow' now sleeps in fmi2Terminate
        proc.send_signal(signal.SIGINT)
        assert proc.wait(60) == 130
    finally:
        proc.kill()
    s = summary_of(out)
    assert s["status"] == "interrupted" and s["steps"] == 4 and "SIGINT" in s["error"]
    assert all(v.startswith("left loaded: a second signal") for v in s["teardown"].values()), s["teardown"]
    err = "".join(lines.queue)
    assert "Traceback" not in err and "KeyboardInterrupt" not in err
    rows_of(out)
    assert not list(out.glob("*.tmp"))


def test_an_interrupted_scenario_run_has_the_scenario_keys(built_fmus, tmp_path):
    """An interrupted run's summary lacked the scenario keys the cosim.py docstring promises."""
    from coopfmu.cosim import run_cosim
    from coopfmu.scenarios import get_scenario

    def interrupt(step, n, t):
        if step == 3:
            raise KeyboardInterrupt

    sc = get_scenario("circle")
    fmu_dir = next(iter(built_fmus.values())).parent
    with pytest.raises(KeyboardInterrupt):
        run_cosim(sc, sc.load_params(["controller=proposed"]), tmp_path / "out", fmu_dir, stop_time_s=0.09,
                  progress=interrupt)
    s = summary_of(tmp_path / "out")
    assert s["status"] == "interrupted" and s["steps"] == 3
    assert (s["scenario"], s["kind"], s["controller"]) == ("circle", "co-simulation", "proposed")


def test_a_signal_while_the_ssp_is_written_leaves_no_tmp_file(fmus, tmp_path, monkeypatch):
    """A signal while circle.ssp was written left circle.ssp.tmp."""
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(zipfile.ZipFile, "write", interrupted)
    with pytest.raises(KeyboardInterrupt):
        write_ssp(tmp_path / "system.ssp", SystemSpec(components=[ComponentSpec("c", str(fmus["cfault"]))]))
    assert list(tmp_path.iterdir()) == []


# ---- 3. write faults ------------------------------------------------------------------------------------

def _file_size_limit(limit_bytes: int):
    def preexec() -> None:
        support.default_signals()
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))
    return preexec


def test_a_failed_write_ends_the_run_failed_with_whole_rows_and_a_summary(fmus, tmp_path):
    """ulimit -f: the run left a partial last row, no summary.json, the FMUs not freed and its temporary
    folder behind, and 'File too large' named no file."""
    out, tmp = tmp_path / "out", tmp_path / "tmp"
    tmp.mkdir()
    limit = 400_000
    proc = master_run(str(fmus["cfault"]), "--step-size", "1e-5", "--stop-time", "2", "--out", str(out),
                      preexec_fn=_file_size_limit(limit), env={**os.environ, "TMPDIR": str(tmp)})
    assert proc.returncode == 1, proc.stderr
    s = summary_of(out)
    results = out / "results.csv"
    assert s["status"] == "failed" and s["stopped_by"]["file"] == str(results)
    assert f"cannot write {results}: [Errno 27] File too large" in s["error"] and str(results) in proc.stderr
    assert s["teardown"] == {"cfault": "terminated and freed"}
    header, data = rows_of(out)
    assert results.stat().st_size <= limit and len(data) == s["results_rows"] > 1000
    np.testing.assert_allclose(data[:, 0], np.arange(len(data)) * 1e-5, rtol=0, atol=1e-12)
    assert list(tmp.iterdir()) == []  # the FMU's unpacked copy is removed


def test_when_the_summary_cannot_be_written_either_stderr_says_so(fmus, tmp_path):
    """60 components: results.csv and summary.json are both larger than the limit (the FMU's binary is not)."""
    out, tmp = tmp_path / "out", tmp_path / "tmp"
    tmp.mkdir()
    spec = SystemSpec(components=[ComponentSpec(f"c{i:02d}", str(fmus["cfault"])) for i in range(60)],
                      stop_time=10.0, step_size=0.1)
    with zipfile.ZipFile(write_ssp(tmp_path / "many.ssp", spec)) as zf:  # a folder: nothing to unpack
        zf.extractall(tmp_path / "many")
    proc = master_run(str(tmp_path / "many"), "--out", str(out), preexec_fn=_file_size_limit(18_000),
                      env={**os.environ, "TMPDIR": str(tmp)})
    assert proc.returncode == 1
    assert f"master: cannot write {out / 'summary.json'}" in proc.stderr and "File too large" in proc.stderr
    assert "cannot write" in proc.stderr and str(out / "results.csv") in proc.stderr
    assert not (out / "summary.json").exists() and not list(out.glob("*.tmp"))
    rows_of(out)
    assert list(tmp.iterdir()) == []


# ---- 4. bounded by design -------------------------------------------------------------------------------

@pytest.mark.parametrize("command,target,argv,longer_step", [
    (["coopfmu", "run"], "circle", ["--stop-time", "1e300"], "cosimulation.plant_contact_step_s (--set)"),
    (["master", "run"], "cfault", ["--stop-time", "1e12"], "--step-size"),
    (["coopfmu", "run"], "cfault", ["--stop-time", "1", "--step-size", "1e-12"], "--step-size"),
])
def test_a_run_past_the_step_limit_is_refused_before_time_zero(fmus, tmp_path, command, target, argv, longer_step):
    """coopfmu run circle --stop-time 1e300 was killed by the kernel at 23.7 GB; run Dahlquist.fmu
    --stop-time 1e12 asked for 72.8 TiB; neither named --stop-time. A scenario's step is its parameter (it refuses
    --step-size), so its message names that parameter."""
    target = str(fmus[target]) if target in fmus else target
    proc = subprocess.run([sys.executable, "-m", *command, target, "--out", str(tmp_path / "out"), *argv],
                          capture_output=True, text=True, encoding="utf-8", timeout=120, cwd=ROOT)
    assert proc.returncode == 2, proc.stderr
    assert f"more than the {MAX_BASE_STEPS:.0e} steps a run may take" in proc.stderr
    assert f"give a shorter --stop-time or a longer {longer_step}" in proc.stderr, proc.stderr


def test_without_kept_columns_a_run_holds_no_rows_in_memory(fmus, tmp_path):
    """The master preallocated every column for the stop time; now only a caller that asks keeps them."""
    res = run_system(fmus["cfault"], tmp_path / "out", keep_columns=False)
    assert {k: len(v) for k, v in res.columns.items()} == {"time": 0}
    assert res.summary["results_rows"] == 11 and len(rows_of(tmp_path / "out")[1]) == 11


def test_kept_columns_are_the_rows_of_the_file_across_chunks(fmus, tmp_path):
    """The recorder keeps columns in chunks of 4096 rows as they come (not preallocated for the stop time):
    10001 rows, joined, are the file's rows, with the FMU's types."""
    res = run_system(fmus["cfault"], tmp_path / "out", step_size=1e-4)
    header, data = rows_of(tmp_path / "out")
    assert len(res.time) == len(data) == 10001 and res["cfault.steps"].dtype == np.int64
    for k, name in enumerate(header):
        np.testing.assert_array_equal(res[name], data[:, k])
    np.testing.assert_array_equal(res["cfault.steps"], np.arange(10001))


# ---- 5. exact values ------------------------------------------------------------------------------------

@pytest.mark.parametrize("param,message", [
    ("mode=2147483648", "cfault.mode: value 2147483648 is outside the 32-bit range of an FMI 2.0 Integer"),
    ("mode=-2147483649", "value -2147483649 is outside the 32-bit range"),
    ("fail_at=nan", "cfault.fail_at: value nan is not a finite number"),
    ("fail_at=inf", "cfault.fail_at: value inf is not a finite number"),
    ("mode=9", "cfault.mode: value 9 is above the variable's declared max = 8.0"),
    ("max_step_s=-1", "cfault.max_step_s: value -1.0 s is below the variable's declared min = 0.0 s"),
    ("sleep_s=-0.5", "cfault.sleep_s: value -0.5 s is below the variable's declared min = 0.0 s"),  # its type's
])
def test_values_the_variable_cannot_hold_are_refused_before_time_zero(fmus, tmp_path, param, message):
    """--param Int32_input=2147483648 silently wrapped to -2147483648; --param X=nan was accepted."""
    proc = subprocess.run([sys.executable, "-m", "coopfmu", "run", str(fmus["cfault"]), "--param", param,
                           "--out", str(tmp_path / "out")], capture_output=True, text=True, encoding="utf-8",
                          timeout=60, cwd=ROOT)
    assert proc.returncode == 2 and message in proc.stderr, proc.stderr
    assert not (tmp_path / "out" / "results.csv").exists()
    assert summary_of(tmp_path / "out")["status"] == "failed"


def test_the_extreme_32_bit_integers_are_run(fmus):
    for value in (-2**31, 2**31 - 1):
        spec = SystemSpec(components=[ComponentSpec("count", str(fmus["select"]), use_start_values="all",
                                                    parameters=[ParameterValue("i", "", value)])],
                          stop_time=0.2, step_size=0.1)
        assert list(run_system(spec, None)["count.n_out"]) == [value] * 3


def test_step_size_for_a_scenario_is_refused_not_ignored(tmp_path):
    """coopfmu run circle --step-size 0.004 was silently ignored."""
    proc = subprocess.run([sys.executable, "-m", "coopfmu", "run", "circle", "--step-size", "0.004", "--out",
                           str(tmp_path / "out")], capture_output=True, text=True, encoding="utf-8", timeout=60,
                          cwd=ROOT)
    assert proc.returncode == 2 and "--step-size applies to SSP systems and FMUs" in proc.stderr
    assert "circle.toml" in proc.stderr and not (tmp_path / "out").exists()


# ---- 6. the last row an FMU computed --------------------------------------------------------------------

@pytest.mark.parametrize("fail_at", [0.4, 0.4 - 1e-13])
def test_an_fmu_that_ends_at_the_end_of_a_step_keeps_that_row_as_fmpy_does(fmus, tmp_path, fail_at):
    """Stair (fmi2Discard + terminated, fmi2LastSuccessfulTime = 9.0 at the end of the step): fmpy records
    t = 9.0, we stopped at 8.99. The C FMU ends its model at fail_at: 1e-13 s before 0.4 s it does so in the
    step to 0.4 s, reporting the end of that step within the grid's round-off (Stair's case; the row at 0.4 s
    was lost); at 0.4 s itself in the step from 0.4 s (the row at 0.4 s is a normal one)."""
    import fmpy

    spec = SystemSpec(components=[ComponentSpec("stair", str(fmus["cfault"]), parameters=[
        ParameterValue("mode", "", MODES["terminate"]), ParameterValue("fail_at", "", fail_at)])],
        stop_time=1.0, step_size=0.1)
    res = run_system(spec, tmp_path / "out")
    s = res.summary
    assert s["status"] == "terminated" and s["steps"] == 4 and s["stopped_by"]["time_s"] == fail_at
    header, data = rows_of(tmp_path / "out")
    assert header == ["time", "stair.y", "stair.steps"] and len(data) == 5
    np.testing.assert_array_equal(res["stair.y"], data[:, 1])
    ref = fmpy.simulate_fmu(str(fmus["cfault"]), stop_time=1.0, output_interval=0.1,
                            start_values={"mode": MODES["terminate"], "fail_at": fail_at})
    # fmpy's last row is the one it forces at fmi2LastSuccessfulTime: the same values
    np.testing.assert_allclose(data[-1, :2], [ref["time"][-1], ref["y"][-1]], rtol=0, atol=1e-12)
    np.testing.assert_allclose(data[:, 1], [*ref["y"][:4], ref["y"][-1]], rtol=0, atol=1e-12)


def test_an_fmu_that_ends_inside_a_step_keeps_the_rows_before_it(fmus):
    spec = SystemSpec(components=[ComponentSpec("stair", str(fmus["cfault"]), parameters=[
        ParameterValue("mode", "", MODES["terminate"]), ParameterValue("fail_at", "", 0.45)])],
        stop_time=1.0, step_size=0.1)
    res = run_system(spec, None)
    assert res.summary["status"] == "terminated" and list(res.time) == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4])


# ---- 8. messages ------------------------------------------------------------------------------------------

def test_an_unknown_target_lists_the_scenarios(tmp_path):
    """coopfmu run nosuch said 'system file not found' without listing the scenarios."""
    from coopfmu.scenarios import scenario_names

    proc = subprocess.run([sys.executable, "-m", "coopfmu", "run", "nosuch", "--out", str(tmp_path / "out")],
                          capture_output=True, text=True, encoding="utf-8", timeout=60, cwd=ROOT)
    assert proc.returncode == 2 and "'nosuch' is neither a scenario" in proc.stderr
    assert all(name in proc.stderr for name in scenario_names()) and not (tmp_path / "out").exists()


@pytest.mark.parametrize("version", ["1.0", "3.0"])
def test_an_fmu_of_another_fmi_version_is_named_as_such(fmus, tmp_path, version):
    """An FMI 1.0 or 3.0 FMU got XSD errors instead of 'FMI 3.0 is not supported'."""
    other = support._rewrite_model_description(fmus["cfault"], tmp_path / "other.fmu", rb'fmiVersion="2.0"',
                                               f'fmiVersion="{version}"'.encode())
    with pytest.raises(SystemCheckError) as info:
        run_system(other, None)
    (problem,) = [str(p) for p in info.value.problems]
    assert problem == (f"{other}: other: FMI {version} is not supported; this master runs FMI 2.0 co-simulation "
                       "FMUs")


def test_a_truncated_ssp_is_called_truncated(fmus, tmp_path):
    """A truncated .ssp was reported as lacking SystemStructure.ssd, listing an inner FMU's files. Many tools
    store the FMUs of an archive uncompressed (they are compressed already): cut after one, the archive ends
    in that FMU's own zip directory, which zipfile takes for the archive's."""
    made = write_ssp(tmp_path / "made.ssp", SystemSpec(components=[ComponentSpec("c", str(fmus["cfault"]))],
                                                       stop_time=1.0, step_size=0.1))
    stored = tmp_path / "system.ssp"
    with zipfile.ZipFile(made) as src, zipfile.ZipFile(stored, "w", zipfile.ZIP_STORED) as dst:
        for item in src.infolist():  # the SSD first, then the FMU, uncompressed
            dst.writestr(item.filename, src.read(item.filename))
    assert run_system(stored, None).summary["status"] == "completed"
    data = stored.read_bytes()
    inner = data.rfind(b"PK\x05\x06", 0, data.rfind(b"PK\x05\x06"))  # the FMU's end of central directory
    cut = tmp_path / "cut.ssp"
    cut.write_bytes(data[: inner + 22])
    with zipfile.ZipFile(cut) as zf:  # zipfile does take the FMU's directory for the archive's
        assert "modelDescription.xml" in zf.namelist()
    with pytest.raises(SystemCheckError, match=r"cut.ssp: truncated or corrupt archive"):
        run_system(cut, None)
    half = tmp_path / "half.ssp"
    half.write_bytes(data[: len(data) // 3])
    with pytest.raises(SystemCheckError, match=r"half.ssp: truncated or corrupt archive"):
        run_system(half, None)


# ---- the observer seam --------------------------------------------------------------------------------

class _Collect(Observer):
    """A user's observer: a parameter and an output at every communication point, and how the run ended."""

    def __init__(self):
        self.rows, self.ended = [], None

    def simulation_initialized(self, run):
        self.read = run.reader(["g.k", "g.y"])
        self.n_steps = run.n_steps
        self.rows.append((run.start_time, *self.read()))

    def step_complete(self, step, time_s):
        self.rows.append((time_s, *self.read()))

    def run_ended(self, summary):
        self.ended = summary["status"]


def test_a_users_observer_gets_the_values_the_recorder_gets(fmus):
    spec = SystemSpec(components=[ComponentSpec("src", str(fmus["ramp"]), parameters=[ParameterValue("slope", "", 2.0)]),
                                  ComponentSpec("g", str(fmus["gain"]), parameters=[ParameterValue("k", "", 3.0)])],
                      connections=[support_connection("src.y", "g.u")], stop_time=0.5, step_size=0.1)
    mine = _Collect()
    res = run_system(spec, None, observers=[mine], record=["g.y"])
    t, k, y = np.array(mine.rows).T
    assert mine.n_steps == 5 and mine.ended == "completed"
    np.testing.assert_array_equal(t, res.time)
    np.testing.assert_array_equal(k, 3.0)
    np.testing.assert_array_equal(y, res["g.y"])
    np.testing.assert_allclose(y, 3.0 * 2.0 * t, rtol=1e-15)


def test_an_observer_that_fails_fails_the_run_with_whole_files(fmus, tmp_path):
    class Broken(Observer):
        def step_complete(self, step, time_s):
            if step == 4:
                raise RuntimeError("the observer's disk is gone")

    with pytest.raises(RuntimeError, match="disk is gone") as info:
        run_system(fmus["cfault"], tmp_path / "out", observers=[Broken()])
    s = summary_of(tmp_path / "out")
    assert s["status"] == "failed" and "RuntimeError: the observer's disk is gone" in s["error"]
    assert s["teardown"] == {"cfault": "terminated and freed"} and info.value.result.summary["steps"] == 4
    assert len(rows_of(tmp_path / "out")[1]) == 5


def support_connection(a: str, b: str):
    from master import ConnectionSpec
    (ae, ac), (be, bc) = a.split(".", 1), b.split(".", 1)
    return ConnectionSpec(ae, ac, be, bc)


def test_the_one_results_writer_quotes_names_only_when_csv_needs_it(tmp_path):
    """Two CSV writers (the master's and the references') quoted headers differently."""
    from coopfmu.results import CsvRecorder
    from master import ResultsWriter

    names = ["a b", "a,b", 'say "x"', "q[1]"]
    with CsvRecorder(tmp_path / "ref.csv", names) as ref, ResultsWriter(tmp_path / "m.csv", ["time", *names]) as m:
        ref.write(0.1, [1, 2.5, -0.0, 1e-300])
        m.write_row([0.1, 1, 2.5, -0.0, 1e-300])
    text = (tmp_path / "ref.csv").read_text(encoding="utf-8")
    assert text == 'time,a b,"a,b","say ""x""",q[1]\n0.1,1.0,2.5,-0.0,1e-300\n'
    assert (tmp_path / "m.csv").read_text(encoding="utf-8") == text
