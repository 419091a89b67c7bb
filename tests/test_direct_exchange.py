"""The binary's own exchange with a coopfmu adapter (fmus/native/coopfmu_exchange.c) against the bridge's Python
(fmus/bridge.py, ``Bridge.step`` / ``Bridge.refresh``), with faults put into the adapter's ``exchange_step`` and
``exchange_outputs`` (tests/exchange_fault_host.py): every FMI status, output value, KeyboardInterrupt and message
must be the same on both paths, and the direct path must not enter the bridge's step or refresh at all unless
something went wrong.
"""
from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

HOST = Path(__file__).resolve().parent / "exchange_fault_host.py"
FMI_OK, FMI_DISCARD, FMI_ERROR = 0, 2, 3
#: what each fault must end in: (the call it hits, its outcome, the first line of the message it logs or None)
OUTPUT_FAULTS = {
    "none": None,
    "outputs-numpy": None,  # float subclasses: written as they are
    "outputs-list-subclass": None,  # read in the bridge, as plain floats all the same
    "outputs-raise": None,  # the bridge reads the outputs one by one, and each can be computed
    "outputs-short": (FMI_ERROR, r": error: pack_into expected \d+ items for packing \(got \d+\)$"),
    "outputs-not-a-number": (FMI_ERROR, r": error: required argument is not a float$"),
    "outputs-interrupt": ("KeyboardInterrupt", r": KeyboardInterrupt: $"),
}
STEP_FAULTS = {
    "step-raise": (FMI_ERROR, r"^fmi2DoStep at t = [0-9.]+ s: RuntimeError: coopfmu test: step failed$"),
    "step-false": (FMI_DISCARD, None),
    "step-no-truth": (FMI_ERROR, r"^fmi2DoStep at t = [0-9.]+ s: ValueError: coopfmu test: no truth value"),
    "step-interrupt": ("KeyboardInterrupt", r"^fmi2DoStep at t = [0-9.]+ s: KeyboardInterrupt: $"),
}


@pytest.fixture(scope="module")
def cases(built_fmus):
    """EH_Ctrl (feedthrough outputs: computed by fmi2GetReal) and CoopfmuPlant (outputs of the state only:
    computed by fmi2DoStep), every fault on both paths."""
    out = {}
    for model, faults in (("EH_Ctrl", [*OUTPUT_FAULTS, *STEP_FAULTS]), ("CoopfmuPlant", list(OUTPUT_FAULTS))):
        proc = subprocess.run([sys.executable, str(HOST), str(built_fmus[model]), *faults], capture_output=True,
                              text=True, encoding="utf-8", timeout=600)
        assert proc.returncode == 0, proc.stderr[-3000:]
        out[model] = json.loads(proc.stdout.splitlines()[-1])
    return out


def _all_cases():
    for model, faults in (("EH_Ctrl", {**OUTPUT_FAULTS, **STEP_FAULTS}), ("CoopfmuPlant", OUTPUT_FAULTS)):
        for fault, expected in faults.items():
            yield model, fault, expected


@pytest.mark.parametrize("model, fault, expected", list(_all_cases()))
def test_the_direct_exchange_ends_every_entry_as_the_bridge_does(cases, model, fault, expected):
    direct, bridge = cases[model][fault]["direct"], cases[model][fault]["bridge"]
    # json text: NaN outputs compare equal too, and -0.0 differs from 0.0
    assert json.dumps(direct["outcome"]) == json.dumps(bridge["outcome"]), (direct["outcome"], bridge["outcome"])
    assert direct["logs"] == bridge["logs"]
    assert bridge["bridge_calls"]["step"] > 0, "the bridge path did not run the bridge's step"
    statuses = [status for _call, status, _values in direct["outcome"]]
    if expected is None:  # nothing went wrong: the bridge's step and refresh were never entered
        assert set(statuses) == {FMI_OK} and direct["logs"] == [], direct
        assert direct["bridge_calls"] == {"step": 0, "refresh": 0}, direct["bridge_calls"]
        return
    outcome, message = expected
    hit = statuses.index(outcome)  # the fault hits the second call of the method: the first step went through
    assert set(statuses[:hit]) == {FMI_OK} and direct["outcome"][hit][0].startswith(("doStep 1", "getReal 1"))
    if message is not None:
        first = direct["logs"][0]
        assert first["status"] == FMI_ERROR and first["category"] == "logStatusError", first
        assert re.search(message, first["first_line"]), first
