"""coopfmu's FMI 2.0 binary (fmus/native/) as a careless or hostile host meets it.

* A C host (tests/c_host/fmi_probe.c, run with an empty environment) makes every misuse of the issue that asked for
  the binary -- calls out of sequence, a wrong GUID or fmuType, NULL pointers, unknown or mistyped value references,
  forbidden sets, double frees, a model that raises, a host that finalizes Python -- and each must give the
  documented status and message, with the process ending normally.
* One test per row of FMI 2.0's co-simulation calling-sequence table (FMI 2.0.4, section 4.2.4), transcribed
  below from the standard, not from the binary: the row's call in every state the binary can be in.
* Through fmpy (a Python host): fmi2Reset makes an instance that re-runs to the bit like a fresh one; a model's
  physics failure is fmi2Error for its instance only; FMU states from another FMU, truncated, forged, or carrying a
  pickle payload are refused and run nothing.
* Results unchanged: the circle and uncertain-length co-simulations with our binary equal those with pythonfmu's
  own binary (the FMUs as they were before), run here one after the other, to 1e-12.

The calling-sequence and misuse tests use tests/fmi_binary/coopfmu_test_sequence.py (a variable of every kind and
type, faults on purpose) built with our binary; a C compiler is needed, and a machine without one fails them.
"""
from __future__ import annotations

import json
import os
import pickle
import re
import shutil
import struct
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

from fmus import native_build
from test_native_host import ExtractedFmu

TESTS = Path(__file__).resolve().parent
REPO = TESTS.parent
PROBE_SOURCE = TESTS / "c_host" / "fmi_probe.c"
SEQUENCE_SCRIPT = TESTS / "fmi_binary" / "coopfmu_test_sequence.py"
DRIVER = TESTS / "fmu_driver.py"
FMI_OK, FMI_WARNING, FMI_DISCARD, FMI_ERROR, FMI_FATAL = range(5)
CATEGORIES = set(native_build.LOG_CATEGORIES)

# --- FMI 2.0.4, section 4.2.4, "FMI 2.0 for Co-Simulation": where each call is allowed ---------------------------
INST, INIT, SC, SIP, SF, SCAN, TERM, ERR, FATAL = ("instantiated", "initializationMode", "stepComplete",
                                                   "stepInProgress", "stepFailed", "stepCanceled", "terminated",
                                                   "error", "fatal")
_LIVE = {INST, INIT, SC, SF, SCAN, TERM, ERR}
_GET = {INIT, SC, SF, SCAN, TERM, ERR}          # footnotes 2, 7, 8 on INIT, SF, SCAN, ERR
_SET = {INST, INIT, SC}                         # footnotes 1, 3, 6
_STATUS = {SC, SIP, SF, TERM}
TABLE: dict[str, set[str]] = {
    "fmi2GetTypesPlatform": _LIVE | {SIP}, "fmi2GetVersion": _LIVE | {SIP},
    "fmi2SetDebugLogging": _LIVE | {SIP}, "fmi2Instantiate": set(),  # only "start, end": a new instance
    "fmi2FreeInstance": _LIVE, "fmi2SetupExperiment": {INST}, "fmi2EnterInitializationMode": {INST},
    "fmi2ExitInitializationMode": {INIT}, "fmi2Terminate": {SC, SF}, "fmi2Reset": _LIVE,
    "fmi2GetReal": _GET, "fmi2GetInteger": _GET, "fmi2GetBoolean": _GET, "fmi2GetString": _GET,
    "fmi2SetReal": _SET, "fmi2SetInteger": _SET, "fmi2SetBoolean": _SET, "fmi2SetString": _SET,
    "fmi2GetFMUstate": _LIVE, "fmi2SetFMUstate": _LIVE, "fmi2FreeFMUstate": _LIVE,
    "fmi2SerializedFMUstateSize": _LIVE, "fmi2SerializeFMUstate": _LIVE, "fmi2DeSerializeFMUstate": _LIVE,
    "fmi2GetDirectionalDerivative": _GET, "fmi2SetRealInputDerivatives": {INST, INIT, SC},
    "fmi2GetRealOutputDerivatives": {SC, SF, SCAN, TERM, ERR}, "fmi2DoStep": {SC}, "fmi2CancelStep": {SIP},
    "fmi2GetStatus": _STATUS, "fmi2GetRealStatus": _STATUS, "fmi2GetIntegerStatus": _STATUS,
    "fmi2GetBooleanStatus": _STATUS, "fmi2GetStringStatus": _STATUS,
}
#: the states the binary can be in: fmi2DoStep is synchronous (never fmi2Pending), so stepInProgress and
#: stepCanceled are never entered
REACHABLE = (INST, INIT, SC, SF, TERM, ERR, FATAL)
#: what an allowed call answers with valid arguments, where it is not fmi2OK
ALLOWED_STATUS = {"fmi2FreeInstance": -1,  # the probe: freed (a call on it afterwards is refused)
                  "fmi2GetStatus": FMI_DISCARD, "fmi2GetIntegerStatus": FMI_DISCARD,
                  "fmi2GetStringStatus": FMI_DISCARD,  # status kinds of asynchronous steps: none available
                  "fmi2GetDirectionalDerivative": FMI_ERROR, "fmi2SetRealInputDerivatives": FMI_ERROR,
                  "fmi2GetRealOutputDerivatives": FMI_ERROR}  # not provided, as the model description says


# --- the probe and its FMU -----------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def probe(tmp_path_factory) -> Path:
    tc = native_build.toolchain()
    assert tc.compiler and tc.fmi_include, f"cannot compile the C host here: {tc.problems}"
    exe = tmp_path_factory.mktemp("probe") / "fmi_probe"
    proc = subprocess.run([tc.compiler, "-O1", "-Wall", "-Wextra", "-Werror", f"-I{tc.fmi_include}", "-o", str(exe),
                           str(PROBE_SOURCE), "-ldl"], capture_output=True, text=True, encoding="utf-8")
    assert proc.returncode == 0, f"compiling {PROBE_SOURCE} failed:\n{proc.stderr}"
    return exe


class Fmu(ExtractedFmu):
    """An FMU built with our binary and extracted, as the probe takes it (its variables as ``name=vr,...``)."""

    def __init__(self, fmu: Path, root: Path):
        super().__init__(fmu, root)
        self.vars = ",".join(f"{v.name}={v.valueReference}" for v in self.md.modelVariables)


@pytest.fixture(scope="module")
def sequence_fmu(tmp_path_factory) -> Fmu:
    out = tmp_path_factory.mktemp("sequence_fmu")
    deps = {f"y_{t}": [f"u_{t}"] for t in ("Real", "Integer", "Boolean", "String")}
    path = native_build.build_script_fmu(SEQUENCE_SCRIPT, out, deps)
    assert native_build.has_loader(path)
    return Fmu(path, out)


class Probe:
    """One run of the probe: its calls, cells and messages."""

    def __init__(self, proc: subprocess.CompletedProcess):
        self.proc, self.stdout, self.stderr = proc, proc.stdout, proc.stderr
        self.logs = re.findall(r"^log (\S*) (\d) (\S+): (.*)$", proc.stdout, re.M)
        self.calls = [(name, int(status)) for name, status in re.findall(r"^call (\S+) (-?\d+)$", proc.stdout, re.M)]
        self.cells = {state: int(status) for state, status in re.findall(r"^cell (\S+) (-?\d+)$", proc.stdout, re.M)}

    def status(self, call: str, nth: int = 0) -> int:
        return [s for name, s in self.calls if name == call][nth]

    def after(self, call: str) -> str:
        """Everything the probe printed (stdout and stderr) before ``call`` reported its status."""
        line = next(k for k, text in enumerate(self.stdout.splitlines()) if text.startswith(f"call {call} "))
        return "\n".join(self.stdout.splitlines()[:line])


def run_probe(probe: Path, fmu: Fmu, mode: str, what: str) -> Probe:
    proc = subprocess.run(["env", "-i", str(probe), str(fmu.dir), fmu.model, fmu.md.guid, fmu.vars, mode, what],
                          capture_output=True, text=True, encoding="utf-8", errors="replace", timeout=120, cwd="/")
    out = Probe(proc)
    assert proc.returncode == 0 and proc.stdout.rstrip().endswith("end"), \
        f"{mode} {what}: the probe did not end normally (exit {proc.returncode})\n{proc.stdout}\n{proc.stderr[-3000:]}"
    bad = [log for log in out.logs if log[2] not in CATEGORIES]
    assert not bad, f"{mode} {what}: messages with a category the model description does not declare: {bad}"
    return out


# --- the calling-sequence table --------------------------------------------------------------------------------------
def test_the_model_description_declares_the_binarys_log_categories(sequence_fmu, built_fmus):
    from lxml import etree
    for path in [sequence_fmu.fmu, *built_fmus.values()]:
        with zipfile.ZipFile(path) as zf:
            root = etree.fromstring(zf.read("modelDescription.xml"))
        declared = {c.get("name") for c in root.findall("LogCategories/Category")}
        assert declared == CATEGORIES, f"{path.name}: LogCategories {sorted(declared)}"


@pytest.mark.parametrize("function", sorted(TABLE))
def test_calling_sequence_table_row(probe, sequence_fmu, function):
    """``function`` in every reachable state: allowed where FMI 2.0's table allows it (its own answer), else
    fmi2Error with a message naming the call and the state; in the fatal state nothing but fmi2FreeInstance."""
    out = run_probe(probe, sequence_fmu, "sequence", function)
    assert set(out.cells) == set(REACHABLE), out.stdout
    assert "transition 4" in out.stdout, "the first call after the host finalized Python must be fmi2Fatal"
    blocks = dict(re.findall(r"^state (\S+)\n(.*?)(?=^state |\Z)", out.stdout, re.M | re.S))
    for state in REACHABLE:
        text, status = blocks[state], out.cells[state]
        refusal = f"{function}: not allowed in state {state}"
        if function in ("fmi2GetTypesPlatform", "fmi2GetVersion"):
            assert status == FMI_OK, f"{function} in {state}"  # no instance: the same answer in every state
        elif function == "fmi2Instantiate":
            assert status == (FMI_ERROR if state == FATAL else FMI_OK), f"a new instance beside one in {state}"
        elif function == "fmi2FreeInstance":
            # allowed in every live state; in fatal (where FMI 2.0 allows nothing) the C side is freed all the same
            assert status == -1 and "refused: not an instance of this FMU" in out.stderr, f"{state}: not freed"
        elif state in TABLE[function] and state != FATAL:
            assert status == ALLOWED_STATUS.get(function, FMI_OK), f"{function} in {state}: status {status}\n{text}"
            assert refusal not in text, text
            if status == FMI_ERROR:
                assert "not provided" in text, text
        else:
            assert status == FMI_ERROR, f"{function} in {state}: status {status}, FMI 2.0 does not allow it\n{text}"
            assert re.search(rf"^log probe 3 logStatusError: {refusal} \(FMI 2\.0 allows it in: ", text, re.M), text


# --- misuse ----------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("scenario, reason", [
    ("wrong-guid", r"fmuGUID \{00000000-not-this-fmu\} is not this FMU's GUID {guid}"),
    ("null-guid", r"fmuGUID NULL is not this FMU's GUID {guid}"),
    ("model-exchange", r"fmuType 0 is not fmi2CoSimulation \(1\): this FMU implements co-simulation only"),
    ("null-instance-name", r"instanceName is NULL; FMI 2\.0 requires a non-empty name"),
    ("null-resource-location", r"fmuResourceLocation must be a file URI of the FMU's resources folder, got NULL"),
])
def test_instantiate_refuses_what_is_not_this_fmu(probe, sequence_fmu, scenario, reason):
    out = run_probe(probe, sequence_fmu, "misuse", scenario)
    assert out.status("instantiate") == -1, out.stdout
    pattern = r"^log \S* 3 logStatusError: fmi2Instantiate: " + reason.replace("{guid}", re.escape(sequence_fmu.md.guid))
    assert re.search(pattern, out.stdout, re.M), out.stdout


@pytest.mark.parametrize("scenario", ["null-logger", "null-functions", "null-environment"])
def test_missing_callbacks_are_handled(probe, sequence_fmu, scenario):
    """No logger (or no callbacks at all): the instance works and its messages go to stderr; a NULL
    componentEnvironment is passed back to the logger as it is."""
    out = run_probe(probe, sequence_fmu, "misuse", scenario)
    assert out.status("instantiate") == 0 and out.status("doStep-before-init") == FMI_ERROR, out.stdout
    message = "fmi2DoStep: not allowed in state instantiated"
    if scenario == "null-environment":
        assert re.search(rf"^log a 3 logStatusError: {message}", out.stdout, re.M), out.stdout
    else:
        assert f"coopfmu FMU a [logStatusError]: {message}" in out.stderr, out.stderr


def test_calls_out_of_sequence_and_forbidden_sets_are_errors(probe, sequence_fmu):
    out = run_probe(probe, sequence_fmu, "misuse", "state-machine")
    expected = {"doStep-instantiated": "fmi2DoStep: not allowed in state instantiated",
                "enter-again": "fmi2EnterInitializationMode: not allowed in state initializationMode",
                "setReal-fixed-parameter": "'p_Real' (value reference 1) is a fixed parameter: it can be set only "
                                           "before fmi2ExitInitializationMode",
                "setReal-output": "'y_Real' (value reference 4) is an output: FMI 2.0 does not allow setting it",
                "doStep-terminated": "fmi2DoStep: not allowed in state terminated"}
    for call, message in expected.items():
        assert out.status(call) == FMI_ERROR, (call, out.stdout)
        assert message in out.after(call).splitlines()[-1], (call, out.after(call))
    assert all(status == FMI_OK for name, status in out.calls if name in ("reset", "enter", "doStep", "terminate"))
    # an input before Initialization Mode: accepted, as fmpy sets input start values there (FMI 3.0 allows it)
    assert out.status("setReal-input-instantiated") == FMI_OK
    # y = p + t + u + steps with every start value 0.5: the refused fmi2DoStep never reached the model
    assert re.search(r"^value y_Real 1\.5$", out.stdout, re.M), out.stdout


def test_values_of_every_type_reach_the_model_and_come_back(probe, sequence_fmu):
    out = run_probe(probe, sequence_fmu, "misuse", "values")
    assert [s for _, s in out.calls] == [FMI_OK] * 5, out.stdout
    values = dict(re.findall(r"^value (\S+) (.*)$", out.stdout, re.M))
    # y = p + t + u + steps after one step: p set before initialization, u in it, t (tunable) after it
    assert values == {"y_Integer": str(40 + 100 + 1 + 1), "y_Boolean": str(int(True ^ True ^ True ^ True)),
                      "y_String": "xzy1", "y_Real": repr(10.0 + 10.0 + 0.5 + 1)}, values


def test_bad_arguments_are_errors_not_crashes(probe, sequence_fmu):
    out = run_probe(probe, sequence_fmu, "misuse", "arguments")
    expected = {"getReal-null-value": "value is NULL with nvr = 1", "getReal-null-vr": "vr is NULL with nvr = 1",
                "setReal-unknown-vr": "no variable has value reference 4000000",
                "getReal-integer-vr": "value reference 8 is 'y_Integer', an Integer variable, not Real",
                "doStep-zero-step": "communication step size must be > 0 s, got 0.0"}
    for call, message in expected.items():
        assert out.status(call) == FMI_ERROR and message in out.after(call).splitlines()[-1], (call, out.stdout)
    assert out.status("getReal-none") == FMI_OK  # nvr = 0 with NULL arrays: nothing to read


def test_freed_and_foreign_pointers_are_refused_without_a_crash(probe, sequence_fmu):
    out = run_probe(probe, sequence_fmu, "misuse", "freed")
    for call in ("getReal-freed", "doStep-freed", "doStep-garbage-pointer"):
        assert out.status(call) == FMI_ERROR, out.stdout
    assert out.stderr.count("not an instance of this FMU (never instantiated, or already freed)") == 5, out.stderr


def test_a_model_exception_is_an_error_of_its_instance_only(probe, sequence_fmu):
    out = run_probe(probe, sequence_fmu, "misuse", "model-error")
    assert out.status("a-doStep") == FMI_ERROR
    error = out.after("a-doStep").splitlines()[-1]
    assert re.match(r"log a 3 logStatusError: fmi2DoStep at t = 0\.0 s: RuntimeError: coopfmu test failure: the "
                    r"model failed on purpose at t=0", error), error
    assert out.status("a-doStep-again") == FMI_ERROR and "not allowed in state error" in out.after("a-doStep-again")
    assert [out.status("b-doStep", k) for k in (0, 1)] == [FMI_OK, FMI_OK] and out.status("b-getReal") == FMI_OK
    assert re.search(r"^value b\.y_Real 3\.5$", out.stdout, re.M)  # 3 x 0.5 + two steps
    assert out.status("a-reset") == FMI_OK and out.status("a-doStep-after-reset") == FMI_OK


def test_debug_logging_selects_the_categories(probe, sequence_fmu):
    out = run_probe(probe, sequence_fmu, "misuse", "debug-logging")
    assert out.status("logging-off-errors") == FMI_OK and out.status("doStep-silent") == FMI_ERROR
    assert not out.after("doStep-silent").count("log "), "logStatusError was turned off"
    traced = out.after("setupExperiment-traced").splitlines()[-1]
    assert traced == "log a 0 logCalls: fmi2SetupExperiment in state instantiated at t = 0.0 s", traced
    assert out.status("logging-unknown") == FMI_ERROR
    assert "categories[0] = logNothing is not a log category of this FMU" in out.after("logging-unknown")


def test_an_unusable_interpreter_is_fatal_for_every_instance(probe, sequence_fmu):
    out = run_probe(probe, sequence_fmu, "misuse", "fatal")
    assert "finalized 0" in out.stdout
    assert out.status("a-setupExperiment-after-finalize") == FMI_FATAL
    assert "the Python interpreter of this process has been finalized" in out.after("a-setupExperiment-after-finalize")
    assert out.status("b-getReal") == FMI_ERROR and "fmi2GetReal: not allowed in state fatal" in out.after("b-getReal")
    assert out.status("instantiate") == -1


@pytest.mark.parametrize("scenario", ["exit-live", "unload-live"])
def test_exit_with_a_live_instance_or_after_unloading_is_clean(probe, sequence_fmu, scenario):
    for _ in range(3):
        out = run_probe(probe, sequence_fmu, "misuse", scenario)
        assert out.status("doStep") == FMI_OK and out.proc.stderr == "", out.stderr


def test_instances_live_on_when_the_host_closes_and_reopens_the_library(probe, sequence_fmu):
    """A host may dlclose and dlopen the binary while an instance lives (ecos does when two components share one
    FMU): the binary holds itself loaded while an instance lives, so its registry still knows the first instance
    and both step; once none lives, closing the library unloads it (a process that runs many FMUs from fresh
    folders keeps no copy of each)."""
    out = run_probe(probe, sequence_fmu, "misuse", "reload-live")
    assert out.status("dlclose") == 0 and out.status("dlopen") == 0, out.stdout
    for call in ("a-enter", "a-doStep", "b-enter", "b-doStep"):
        assert out.status(call) == FMI_OK, (call, out.stdout, out.proc.stderr)
    assert out.status("dlclose-idle") == 0 and out.status("loaded-after-close") == 0, out.stdout
    assert out.proc.stderr == "", out.proc.stderr


_INTERRUPTED_HOST = """
import signal, sys
# Python's Ctrl-C handler, also when this host inherits SIGINT ignored (a job in the background of a CI shell)
signal.signal(signal.SIGINT, signal.default_int_handler)
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
md = read_model_description(sys.argv[1])
s = FMU2Slave(guid=md.guid, unzipDirectory=sys.argv[1], modelIdentifier=md.coSimulation.modelIdentifier,
              instanceName="x")
s.instantiate()
s.setInteger([next(v.valueReference for v in md.modelVariables if v.name == "mode")], [3])
s.setupExperiment(startTime=0.0)
s.enterInitializationMode()
s.exitInitializationMode()
try:
    try:
        s.doStep(0.0, 0.1)
    except FMICallException as exc:
        print("status", exc.status, flush=True)
    for _ in range(10000):
        pass
    print("not interrupted", flush=True)
except KeyboardInterrupt:
    print("interrupted", flush=True)
"""


def test_a_keyboard_interrupt_in_the_model_reaches_the_python_host(sequence_fmu):
    proc = subprocess.run([sys.executable, "-c", _INTERRUPTED_HOST, str(sequence_fmu.dir)], capture_output=True,
                          text=True, encoding="utf-8", timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "interrupted" in proc.stdout.split() and "not interrupted" not in proc.stdout, proc.stdout + proc.stderr


# --- through fmpy: reset, errors, FMU states --------------------------------------------------------------------------
def drive(calls: list[dict]) -> dict:
    proc = subprocess.run([sys.executable, str(DRIVER), "-"], input=json.dumps(calls), capture_output=True, text=True,
                          timeout=300, cwd=str(TESTS), encoding="utf-8")
    assert proc.returncode == 0, f"driver crashed ({proc.returncode}):\n{proc.stderr[-3000:]}"
    return json.loads(proc.stdout.splitlines()[-1])


def results(out: dict, op: str, id_: str) -> list[dict]:
    return [r for r in out["results"] if r["op"] == op and r["id"] == id_]


def inputs_of(path: Path, n: int) -> list[dict]:
    """Inputs moving off their start values, the same sequence for every run of one FMU."""
    md = read_model_description(str(path))
    inputs = [v for v in md.modelVariables if v.causality == "input" and v.type == "Real"]
    return [{v.name: float(v.start or 0.0) + 1e-4 * (j + 1) * k for j, v in enumerate(inputs)} for k in range(n)]


RESET_PARAMETERS = {"CoopfmuObjectContact": {"sensor1.noisy": True, "sensor2.noisy": True}}  # noise generators reset too


def test_reset_makes_an_instance_that_reruns_like_a_fresh_one_to_the_bit(built_fmus):
    calls = []
    for model, path in built_fmus.items():
        md = read_model_description(str(path))
        h, t0 = float(md.defaultExperiment.stepSize), float(md.defaultExperiment.startTime or 0.0)
        run = {"op": "run", "h": h, "t0": t0, "inputs": inputs_of(path, 25)}
        init = {"op": "init", "start": t0, "parameters": RESET_PARAMETERS.get(model, {})}
        calls += [{"op": "load", "id": f"{model}/reset", "fmu": str(path)}, dict(init, id=f"{model}/reset"),
                  dict(run, id=f"{model}/reset"), {"op": "reset", "id": f"{model}/reset"},
                  dict(init, id=f"{model}/reset"), dict(run, id=f"{model}/reset"),
                  {"op": "load", "id": f"{model}/fresh", "fmu": str(path)}, dict(init, id=f"{model}/fresh"),
                  dict(run, id=f"{model}/fresh")]
    out = drive(calls)
    failed = [r for r in out["results"] if not r["ok"]]
    assert not failed, failed[0]
    for model in built_fmus:
        first, again = (np.array(r["rows"]) for r in results(out, "run", f"{model}/reset"))
        fresh = np.array(results(out, "run", f"{model}/fresh")[0]["rows"])
        assert np.array_equal(again, fresh), f"{model}: a reset instance differs from a fresh one"
        assert np.array_equal(first, fresh), f"{model}: the first run differs from a fresh one"
        assert not np.array_equal(fresh[0], fresh[-1]), f"{model}: the run should move the outputs"


def _a_few_inputs_at_a_time(path: Path, n: int) -> list[dict]:
    """Inputs moving off their start values, a different few of them set at each step (at some steps none, at some
    all), as a master sets only the inputs whose sources changed."""
    md = read_model_description(str(path))
    inputs = [v for v in md.modelVariables if v.causality == "input" and v.type == "Real"]
    return [{v.name: float(v.start or 0.0) + 1e-4 * (j + 1) * k for j, v in enumerate(inputs)
             if k % 7 == 3 or (k % 5 and (j + k) % 3 == 0)} for k in range(n)]


def test_inputs_set_a_few_at_a_time_reach_the_model_as_through_pythonfmus_binary(built_fmus, tmp_path):
    """Our binary hands a coopfmu adapter every Real input whenever only Real inputs were set (fmus/bridge.py,
    ``_apply``), pythonfmu's hands the slave exactly those set: the outputs at every step agree to the bit, also
    after an FMU state taken between two sets is restored (the binary's arrays and the adapter's inputs come back
    together)."""
    theirs = _pythonfmu_copies(built_fmus, tmp_path / "pythonfmu")
    rows = {}
    for binary, folder in (("ours", None), ("pythonfmu", theirs)):
        calls = []
        for model, path in built_fmus.items():
            fmu, id_ = str(path if folder is None else folder / path.name), f"{model}/{binary}"
            h = float(read_model_description(str(path)).defaultExperiment.stepSize)
            inputs = _a_few_inputs_at_a_time(path, 30)
            calls += [{"op": "load", "id": id_, "fmu": fmu}, {"op": "init", "id": id_},
                      {"op": "run", "id": id_, "h": h, "inputs": inputs[:15]},
                      {"op": "get_state", "id": id_, "key": "s"},
                      {"op": "run", "id": id_, "h": h, "k0": 15, "inputs": inputs[15:]},
                      {"op": "set_state", "id": id_, "key": "s"},
                      {"op": "run", "id": id_, "h": h, "k0": 15, "inputs": inputs[15:][::-1]}]
        out = drive(calls)
        failed = [r for r in out["results"] if not r["ok"]]
        assert not failed, (binary, failed[0])
        rows[binary] = {model: [r["rows"] for r in results(out, "run", f"{model}/{binary}")] for model in built_fmus}
    for model in built_fmus:
        ours, pythonfmu = rows["ours"][model], rows["pythonfmu"][model]
        assert ours == pythonfmu, f"{model}: outputs differ from those through pythonfmu's binary"
        assert ours[1] != ours[2], f"{model}: the restored run should take other inputs"


#: EH_Ctrl under force sensing (``sensing_mode`` 2) with a squeeze: with no force at its inputs the force's direction,
#: hence the angular error, is undefined and the law cannot be evaluated
FORCE_SENSING = {"sensing_mode": 2, "squeeze_force_N": 10.0}


def test_a_physics_failure_is_an_error_of_that_instance_only(built_fmus):
    """EH_Ctrl under force sensing with its inputs held at their start values (no force, as the FMI Compliance
    Checker runs it): its law cannot be evaluated and the first call that needs it answers fmi2Error with the
    model's message; a second EH_Ctrl and an EH_Plant in the same process step on, exactly as they do alone."""
    ctrl, plant = built_fmus["EH_Ctrl"], built_fmus["EH_Plant"]
    h = float(read_model_description(str(ctrl)).defaultExperiment.stepSize)
    setup = [{"op": "load", "id": "fails", "fmu": str(ctrl)},
             {"op": "init", "id": "fails", "parameters": FORCE_SENSING},
             {"op": "load", "id": "ctrl", "fmu": str(ctrl)}, {"op": "init", "id": "ctrl"},
             {"op": "load", "id": "plant", "fmu": str(plant)}, {"op": "init", "id": "plant"}]
    others = [{"op": "run", "id": "ctrl", "h": h, "inputs": [{"eh_f1_x": -0.5}] * 20},
              {"op": "run", "id": "plant", "h": h, "inputs": inputs_of(plant, 20)}]
    out = drive(setup + [{"op": "run", "id": "fails", "h": h, "inputs": [{}] * 20, "continue": True}] + others)
    alone = drive(setup[2:] + others)
    failed = results(out, "run", "fails")[0]
    assert not failed["ok"] and failed["status"] == FMI_ERROR, failed
    messages = [m for m in out["logs"]["fails"] if m["status"] == FMI_ERROR]
    assert len(messages) == 1 and messages[0]["category"] == "logStatusError", messages
    # the driver reads the outputs at t0 before the first step: that read is the first call that needs the law
    assert messages[0]["message"].startswith("fmi2GetReal at t = 0.0 s: output 'eh_vr1_x' cannot be computed") \
        and "force on end effector 1 is 0 N" in messages[0]["message"], messages[0]
    for id_ in ("ctrl", "plant"):
        ran = results(out, "run", id_)[0]
        assert ran["ok"] and ran["rows"] == results(alone, "run", id_)[0]["rows"], id_
    assert not out["logs"]["ctrl"] and not out["logs"]["plant"]


def test_an_output_the_model_cannot_compute_is_an_error_when_read_the_others_are_not(built_fmus):
    """EH_Ctrl under force sensing with no force: the direction of the force is undefined, so its feedthrough
    outputs cannot be computed; its state-only outputs can, and are read first, as a master reads them."""
    forces = {f"eh_f{i}_{a}": 0.0 for i in (1, 2) for a in "xy"}
    out = drive([{"op": "load", "id": "c", "fmu": str(built_fmus["EH_Ctrl"])},
                 {"op": "init", "id": "c", "parameters": FORCE_SENSING},
                 {"op": "set", "id": "c", "values": forces},
                 {"op": "get", "id": "c", "names": ["eh_dhat", "eh_phihat1", "eh_rate_d"]},
                 {"op": "get", "id": "c", "names": ["eh_vr1_x"]}])
    state_only, feedthrough = out["results"][-2:]
    assert state_only["ok"] and state_only["values"]["eh_dhat"] > 0.0, state_only
    assert not feedthrough["ok"] and feedthrough["status"] == FMI_ERROR, feedthrough
    [message] = out["logs"]["c"]
    assert message["category"] == "logStatusError" and "output 'eh_vr1_x' cannot be computed" in message["message"] \
        and "force on end effector 1 is 0 N" in message["message"], message


# --- FMU states from a host's bytes ------------------------------------------------------------------------------------
def split_state(data: bytes) -> dict:
    """The fields of a serialized FMU state, read as docs/importing.md documents the format."""
    pos = 0

    def take(n):
        nonlocal pos
        chunk, pos = data[pos:pos + n], pos + n
        return chunk

    def u32():
        return struct.unpack("<I", take(4))[0]

    out = {"magic": take(8), "version": u32(), "model": take(u32()), "guid": take(u32())}
    out["layout"], out["fmi_state"] = take(8), take(4)
    out["time"], out["terminated"] = take(16), take(1)
    counts = [u32() for _ in range(4)]
    out["counts"] = counts
    out["values"] = take(8 * counts[0] + 4 * counts[1] + counts[2])
    strings = []
    for _ in range(counts[3]):
        strings.append(take(u32()))
    out["strings"], out["model_state"] = strings, take(u32())
    out["checksum"] = take(8)
    assert pos == len(data), (pos, len(data))
    return out


def join_state(p: dict, counts: list[int] | None = None) -> bytes:
    """Bytes of ``split_state``'s fields with a checksum that matches them (what a forger would compute)."""
    def s(b):
        return struct.pack("<I", len(b)) + b
    body = (p["magic"] + struct.pack("<I", p["version"]) + s(p["model"]) + s(p["guid"]) + p["layout"]
            + p["fmi_state"] + p["time"] + p["terminated"] + struct.pack("<4I", *(counts or p["counts"]))
            + p["values"] + b"".join(s(x) for x in p["strings"]) + s(p["model_state"]))
    h = 1469598103934665603
    for byte in body:
        h = ((h ^ byte) * 1099511628211) % 2 ** 64
    return body + struct.pack("<Q", h)


class _RunsCode:
    def __init__(self, marker: str):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_hostile_state_bytes_are_refused_and_run_nothing(built_fmus, tmp_path):
    plant, contact = built_fmus["CoopfmuPlant"], built_fmus["CoopfmuObjectContact"]
    saved = tmp_path / "plant.state"
    drive([{"op": "load", "id": "p", "fmu": str(plant)}, {"op": "init", "id": "p"},
           {"op": "run", "id": "p", "h": 0.001, "inputs": inputs_of(plant, 5)},
           {"op": "get_state", "id": "p", "key": "s"}, {"op": "serialize", "id": "p", "key": "s", "file": str(saved)}])
    good = saved.read_bytes()
    parts = split_state(good)
    assert parts["magic"] == b"COOPFMUS" and parts["model"] == b"CoopfmuPlant" and good == join_state(parts)
    marker = tmp_path / "the_payload_ran"
    payload = pickle.dumps(_RunsCode(str(marker)))
    flipped = bytearray(good)
    flipped[len(good) // 2] ^= 0x40
    other_guid = dict(parts, guid=b"00000000-0000-0000-0000-000000000000")
    cases = {
        "truncated": (plant, good[:-9], "the checksum does not match"),
        "header only": (plant, good[:40], "truncated state"),
        "flipped byte": (plant, bytes(flipped), "the checksum does not match"),
        "another FMU's": (contact, good, "a state of model CoopfmuPlant"),
        "another build's": (plant, join_state(other_guid), "a state of model CoopfmuPlant (GUID 00000000-"),
        "forged counts": (plant, join_state(parts, [parts["counts"][0] + 1, *parts["counts"][1:]]), "forged state"),
        "pickle as the state": (plant, payload, "not a coopfmu FMU state"),
        "pickle as the model's part": (plant, join_state(dict(parts, model_state=payload)), "not a coopfmu state"),
        "wrong structure": (plant, join_state(dict(parts, model_state=b"CFS1" + b"l\x00\x00\x00\x00")),
                            "the state does not fit this instance"),
    }
    for name, (fmu, data, reason) in cases.items():
        blob = tmp_path / f"{name}.bin"
        blob.write_bytes(data)
        out = drive([{"op": "load", "id": "x", "fmu": str(fmu)}, {"op": "init", "id": "x"},
                     {"op": "deserialize", "id": "x", "file": str(blob), "as": "s"}])
        last = out["results"][-1]
        assert not last["ok"] and last["status"] == FMI_ERROR, (name, last)
        text = " ".join(m["message"] for m in out["logs"]["x"])
        assert "fmi2DeSerializeFMUstate" in text and reason in text, (name, text)
    assert not marker.exists(), "a pickle payload in a state's bytes ran"
    # and the good bytes restore, into another process
    ok = drive([{"op": "load", "id": "x", "fmu": str(plant)}, {"op": "init", "id": "x"},
                {"op": "deserialize", "id": "x", "file": str(saved), "as": "s"},
                {"op": "set_state", "id": "x", "key": "s"}])
    assert all(r["ok"] for r in ok["results"]), ok["results"]


# --- results unchanged ---------------------------------------------------------------------------------------------------
def _pythonfmu_copies(built_fmus: dict[str, Path], folder: Path) -> Path:
    """The same FMUs with pythonfmu's own linux64 binary (build stamps copied: coopfmu run uses them as they are)."""
    folder.mkdir()
    for model, path in built_fmus.items():
        native_build.with_pythonfmu_binary(path, folder / path.name, model)
        shutil.copy2(path.with_suffix(".build.json"), folder / f"{model}.build.json")
        assert not native_build.has_loader(folder / path.name)
    return folder


def _results(folder: Path) -> tuple[list[str], np.ndarray]:
    import csv
    with open(folder / "results.csv", encoding="utf-8", newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], np.array([[float(x) for x in row] for row in rows[1:]])


@pytest.mark.parametrize("scenario, args", [("circle", ["--controller", "proposed"]),
                                            ("uncertain-length", ["--initial-length", "0.7"])])
def test_co_simulations_equal_pythonfmus_binary(built_fmus, tmp_path, scenario, args):
    """The whole run with our binary and with pythonfmu's (the binary before it), one after the other: the same
    Python code behind both, so the results agree to 1e-12 (they are bit-identical today)."""
    folders = {"ours": next(iter(built_fmus.values())).parent, "pythonfmu": _pythonfmu_copies(built_fmus,
                                                                                            tmp_path / "pythonfmu")}
    runs = {}
    for name, folder in folders.items():
        out = tmp_path / f"run_{name}"
        proc = subprocess.run([sys.executable, "-m", "coopfmu.cli", "run", scenario, "--fmu-dir", str(folder),
                               "--out", str(out), *args], capture_output=True, text=True, encoding="utf-8",
                              timeout=900, cwd=str(REPO))
        assert proc.returncode == 0, f"{name}: {proc.stdout[-2000:]}\n{proc.stderr[-3000:]}"
        runs[name] = _results(out)
    (header, ours), (header_p, theirs) = runs["ours"], runs["pythonfmu"]
    assert header == header_p and ours.shape == theirs.shape and ours.shape[0] > 1000
    scale = np.maximum(1.0, np.abs(theirs))
    worst = np.max(np.abs(ours - theirs) / scale)
    assert worst <= 1e-12, f"{scenario}: our binary and pythonfmu's differ by {worst:.3g} (relative)"
