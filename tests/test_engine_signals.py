"""SIGINT and SIGTERM sent to the engine runners (``python -m coopfmu.ecos_run|libcosim_run|omsimulator_run``)
end a run as our master ends it (issue 17, item 2): status ``interrupted`` naming the signal, exit code 128 + N,
``summary.json`` written, ``results.csv`` holding exactly the rows of the completed steps, nothing ``.tmp``
left, and OMSimulator (a child process of its runner) not left running."""
from __future__ import annotations

import json
import os
import signal
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent / "master_fmus"))
import master_test_support as support  # noqa: E402

from master import ComponentSpec, ParameterValue, SystemSpec, write_ssp  # noqa: E402

H = 0.1
STOP_S = 10_000.0  # 100 000 steps: far longer than the few seconds before the signal


@pytest.fixture(scope="module")
def long_ramp_ssp(tmp_path_factory):
    fmus = support.build_all(tmp_path_factory.mktemp("signal_fmus"))
    tmp = tmp_path_factory.mktemp("signal_ssp")
    ramp = ComponentSpec("src", str(fmus["ramp"]), parameters=[ParameterValue("slope", "Real", 1.0)])
    return write_ssp(tmp / "ramp.ssp", SystemSpec(components=[ramp], stop_time=STOP_S, step_size=H))


def _data_rows(out: Path) -> int:
    path = out / "results.csv"
    return max(0, path.read_bytes().count(b"\n") - 1) if path.is_file() else 0


def _children(pid: int, program: str) -> list[int]:
    """The child processes of ``pid`` that run ``program`` (not, e.g., an ldconfig an import starts)."""
    path = Path(f"/proc/{pid}/task/{pid}/children")
    found = []
    for child in path.read_text(encoding="utf-8").split() if path.is_file() else []:
        try:
            command = Path(f"/proc/{child}/cmdline").read_bytes().split(b"\0")[0].decode()
        except OSError:
            continue
        if Path(command).name == program:
            found.append(int(child))
    return found


def _alive(pid: int) -> bool:
    try:
        status = Path(f"/proc/{pid}/status").read_text(encoding="utf-8")
    except OSError:
        return False
    return "\nState:\tZ" not in status


def _check_interrupted(proc, out: Path, signum: int) -> dict:
    assert proc.returncode == 128 + signum, proc.stderr.read() if proc.stderr else ""
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert summary["status"] == "interrupted" and signal.Signals(signum).name in summary["error"], summary
    assert not [p.name for p in out.iterdir() if ".tmp" in p.name]
    lines = (out / "results.csv").read_text(encoding="utf-8").split("\n")
    assert lines[-1] == "", "results.csv ends with a whole row"
    rows = np.array([line.split(",") for line in lines[1:-1]], dtype=float).reshape(-1, len(lines[0].split(",")))
    np.testing.assert_allclose(rows[:, 0], np.arange(len(rows)) * H, rtol=0, atol=1e-9)  # t0 + k h, none missing
    return summary


@pytest.mark.parametrize("module,signum", [("coopfmu.ecos_run", signal.SIGINT), ("coopfmu.ecos_run", signal.SIGTERM),
                                           ("coopfmu.libcosim_run", signal.SIGTERM)])
def test_signal_ends_an_in_process_engine_run_after_the_step(long_ramp_ssp, tmp_path, module, signum):
    out = tmp_path / "out"
    proc, _ = support.start([sys.executable, "-m", module, str(long_ramp_ssp), "--out", str(out)])
    try:
        support.wait_for(lambda: _data_rows(out) > 3, f"{module} to write rows", timeout_s=120)
        proc.send_signal(signum)  # as Ctrl-C (SIGINT) or a job scheduler (SIGTERM) sends it
        proc.wait(timeout=120)
    finally:
        proc.kill()
    summary = _check_interrupted(proc, out, signum)
    rows = _data_rows(out)
    assert 3 < rows < STOP_S / H and summary["steps"] == rows - 1  # every completed step's row, no more


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_signal_to_the_omsimulator_runner_stops_omsimulator(long_ramp_ssp, tmp_path, omsimulator, signum):
    out = tmp_path / "out"
    proc, _ = support.start([sys.executable, "-m", "coopfmu.omsimulator_run", str(long_ramp_ssp), "--out", str(out),
                             "--omsimulator", str(omsimulator), "--stop-time", repr(STOP_S * 100)])
    children: list[int] = []
    try:
        support.wait_for(lambda: children.extend(_children(proc.pid, "OMSimulator")) or children,
                         "OMSimulator to start", timeout_s=120)
        proc.send_signal(signum)  # to the runner only: it sends the signal on to OMSimulator
        proc.wait(timeout=120)
        support.wait_for(lambda: not any(map(_alive, children)), "OMSimulator to end", timeout_s=10)
    finally:
        proc.kill()
        for pid in children:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
    summary = _check_interrupted(proc, out, signum)
    assert len(children) == 1  # OMSimulator itself
    assert summary["steps"] == 0 and _data_rows(out) == 0  # OMSimulator's own CSV was never converted
    assert os.path.exists(out / "omsimulator.log")


def test_ctrl_c_in_a_python_caller_lets_the_ecos_child_write_its_summary(long_ramp_ssp, tmp_path):
    """``run_ecos`` from Python, interrupted there: the child runner ends its run interrupted, never killed
    before its summary is written."""
    out = tmp_path / "out"
    caller = (f"from coopfmu.ecos_run import run_ecos; run_ecos({str(long_ramp_ssp)!r}, {str(out)!r}, "
              f"stop_time_s={STOP_S * 100!r})")  # 10^7 steps: running long after the caller's grace second
    proc, _ = support.start([sys.executable, "-c", caller])
    try:
        support.wait_for(lambda: _data_rows(out) > 3, "the ecos child to write rows", timeout_s=120)
        proc.send_signal(signal.SIGINT)  # to the caller only
        proc.wait(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode in (-signal.SIGINT, 128 + signal.SIGINT)  # the caller's KeyboardInterrupt went on
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert summary["status"] == "interrupted" and "SIGINT" in summary["error"]
    assert summary["steps"] == _data_rows(out) - 1


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_signal_ends_a_reference_run_after_the_sample(tmp_path, signum):
    """``coopfmu reference`` shares the runners' ending (coopfmu.results.run_guarded): interrupted, its summary."""
    out = tmp_path / "out"
    proc, _ = support.start([sys.executable, "-m", "coopfmu", "reference", "circle", "--out", str(out),
                             "--stop-time", "1300.005"])
    try:
        support.wait_for(lambda: _data_rows(out) > 3, "the reference to write rows", timeout_s=120)
        proc.send_signal(signum)
        proc.wait(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 128 + signum
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert summary["status"] == "interrupted" and signal.Signals(signum).name in summary["error"], summary
    assert summary["samples_written"] == _data_rows(out) > 3
    assert not [p.name for p in out.iterdir() if ".tmp" in p.name]
    lines = (out / "results.csv").read_text(encoding="utf-8").split("\n")
    assert lines[-1] == "" and all(len(row.split(",")) == len(lines[0].split(",")) for row in lines[1:-1])
