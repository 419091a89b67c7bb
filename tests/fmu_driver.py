"""Run a JSON list of FMI 2.0 calls on built FMUs with fmpy, in a process of its own, and print the results.

The tests run this script in a subprocess (pythonfmu FMUs load an embedded interpreter into the importing
process, and an fmi2Fatal leaves every instance of the process unusable). It blocks the import of the host's
coopfmu packages (``plant``, ``fmus``, ...), so whatever the FMUs compute comes from the code they ship.

Usage::

    python tests/fmu_driver.py CALLS.json     # or "-" to read the calls from stdin

Every call is an object with an ``op``; instance calls name the instance with ``id``:

====================  ====================================================================================
``load``              ``fmu`` path; instantiates it as ``id`` (``logging``: loggingOn, default true)
``init``              setupExperiment(``start``) + enterInitializationMode + set ``parameters`` + exit
``setup`` / ``enter`` / ``exit``   the three steps of ``init`` one by one
``set``               ``values`` {name: value}, typed from the model description
``get``               ``names`` (default: all outputs) -> ``values`` {name: value}
``get_vr`` / ``set_vr``  raw ``kind`` ("Real", ...), ``vrs`` (and ``values``) -> ``values`` list
``step``              doStep(``t``, ``h``)
``run``               for k in range(len(``inputs``)): set inputs[k], record ``outputs`` at
                      t_k = ``t0`` + (``k0`` + k) ``h``, doStep(t_k, h); then record the final outputs ->
                      ``rows`` (len(inputs) + 1 lists, in the order of ``outputs``)
``get_state``         getFMUstate, kept as ``key``;  ``set_state`` / ``free_state`` use it
``serialize``         serializeFMUstate(state ``key``) -> kept as bytes ``key`` (and written to ``file``)
``deserialize``       deSerializeFMUstate(bytes ``key`` or ``file``) -> state ``as``
``reset``             fmi2Reset (the instance is as fmi2Instantiate made it)
``free``              terminate + freeInstance (``delete``: then remove the extracted FMU folder)
``modules``           top-level names in sys.modules of our packages and the FMUs' vendored packages
====================  ====================================================================================

The driver stops at the first failing call (after an fmi2Fatal nothing may be called), unless the call says
``"continue": true``, and prints one JSON object on the last line of stdout::

    {"results": [{"op": ..., "ok": true, ...}, ..., {"op": ..., "ok": false, "error": "...",
                  "status": 4}],
     "logs": {"<id>": [{"status": 3, "category": "logStatusError", "message": "..."}]}}
"""
from __future__ import annotations

import json
import os
import shutil
import sys
import traceback
from pathlib import Path
from typing import Any

from fmpy import extract, read_model_description
from fmpy import fmi2 as _fmi2
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

OUR_PACKAGES = ("plant", "controller", "observer", "fmus", "coopfmu", "master")


class _BlockHostPackages:
    """Make the host's coopfmu packages unimportable here: an FMU must run on the code it ships."""

    @staticmethod
    def find_spec(fullname, path=None, target=None):
        if fullname.split(".")[0] in OUR_PACKAGES:
            raise ModuleNotFoundError(f"fmu_driver: the host package {fullname!r} is blocked: the FMU must use "
                                      f"the copy it ships under resources/coopfmu_<hash>/", name=fullname)
        return None


sys.meta_path.insert(0, _BlockHostPackages())


class Instance:
    def __init__(self, fmu: str, name: str, logging: bool, logs: list[dict[str, Any]], unzipped: dict[str, str]):
        self.md = read_model_description(fmu)
        if fmu not in unzipped:
            unzipped[fmu] = extract(fmu)
        self.unzip_dir = unzipped[fmu]
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.outputs = [v.name for v in self.md.modelVariables if v.causality == "output"]

        def logger(_env, _name, status, category, message):
            logs.append({"status": int(status), "category": category.decode(errors="replace") if category else None,
                         "message": message.decode(errors="replace") if message else ""})

        # keep the ctypes callbacks alive as long as the instance
        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(_fmi2.calloc)
        self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(_fmi2.free)
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzip_dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate(loggingOn=logging, callbacks=self.callbacks)
        self.states: dict[str, Any] = {}
        self.freed = False
        self.failed = False

    def set(self, values: dict[str, Any]) -> None:
        by_kind: dict[str, tuple[list[int], list[Any]]] = {}
        for name, value in values.items():
            var = self.vars.get(name)
            if var is None:
                raise KeyError(f"driver: {name!r} is not a variable of {self.md.modelName}")
            vrs, vals = by_kind.setdefault(var.type, ([], []))
            vrs.append(var.valueReference)
            vals.append(value)
        for kind, (vrs, vals) in by_kind.items():
            getattr(self.fmu, f"set{kind}")(vrs, vals)

    def get(self, names: list[str]) -> list[Any]:
        values: dict[str, Any] = {}
        by_kind: dict[str, list[str]] = {}
        for name in names:
            var = self.vars.get(name)
            if var is None:
                raise KeyError(f"driver: {name!r} is not a variable of {self.md.modelName}")
            by_kind.setdefault(var.type, []).append(name)
        for kind, group in by_kind.items():
            got = getattr(self.fmu, f"get{kind}")([self.vars[n].valueReference for n in group])
            values.update(zip(group, got))
        return [values[n] for n in names]


def _modules() -> list[str]:
    tops = {name.split(".")[0] for name in sys.modules}
    return sorted(t for t in tops if t in OUR_PACKAGES or t.startswith("coopfmu_"))


def run(calls: list[dict[str, Any]]) -> dict[str, Any]:
    instances: dict[str, Instance] = {}
    logs: dict[str, list[dict[str, Any]]] = {}
    unzipped: dict[str, str] = {}
    blobs: dict[str, bytes] = {}
    results: list[dict[str, Any]] = []
    for call in calls:
        op = call["op"]
        result: dict[str, Any] = {"op": op, "id": call.get("id"), "ok": True}
        results.append(result)
        try:
            inst = instances.get(call.get("id"))
            if op == "load":
                logs[call["id"]] = []
                instances[call["id"]] = Instance(call["fmu"], call["id"], call.get("logging", True),
                                                 logs[call["id"]], unzipped)
            elif op == "init":
                inst.fmu.setupExperiment(startTime=call.get("start", 0.0))
                inst.fmu.enterInitializationMode()
                inst.set(call.get("parameters", {}))
                inst.fmu.exitInitializationMode()
            elif op == "setup":
                inst.fmu.setupExperiment(startTime=call.get("start", 0.0))
            elif op == "enter":
                inst.fmu.enterInitializationMode()
            elif op == "exit":
                inst.fmu.exitInitializationMode()
            elif op == "set":
                inst.set(call["values"])
            elif op == "get":
                names = call.get("names") or inst.outputs
                result["values"] = dict(zip(names, inst.get(names)))
            elif op == "get_vr":
                result["values"] = list(getattr(inst.fmu, f"get{call['kind']}")(call["vrs"]))
            elif op == "set_vr":
                getattr(inst.fmu, f"set{call['kind']}")(call["vrs"], call["values"])
            elif op == "step":
                inst.fmu.doStep(call["t"], call["h"])
            elif op == "run":
                names = call.get("outputs") or inst.outputs
                t0, h, k0 = call.get("t0", 0.0), call["h"], call.get("k0", 0)
                rows = []
                for k, inputs in enumerate(call["inputs"]):
                    if inputs:
                        inst.set(inputs)
                    rows.append(inst.get(names))
                    inst.fmu.doStep(t0 + (k0 + k) * h, h)
                rows.append(inst.get(names))
                result["outputs"], result["rows"] = names, rows
            elif op == "get_state":
                inst.states[call["key"]] = inst.fmu.getFMUstate()
            elif op == "set_state":
                inst.fmu.setFMUstate(inst.states[call["key"]])
            elif op == "free_state":
                inst.fmu.freeFMUstate(inst.states.pop(call["key"]))
            elif op == "serialize":
                data = bytes(inst.fmu.serializeFMUstate(inst.states[call["key"]]))
                blobs[call["key"]] = data
                if call.get("file"):
                    Path(call["file"]).write_bytes(data)
                result["size"] = len(data)
            elif op == "deserialize":
                data = Path(call["file"]).read_bytes() if call.get("file") else blobs[call["key"]]
                inst.states[call["as"]] = inst.fmu.deSerializeFMUstate(data)
            elif op == "reset":
                inst.fmu.reset()
            elif op == "free":
                inst.fmu.terminate()
                inst.fmu.freeInstance()
                inst.freed = True
                if call.get("delete"):  # as an importer cleaning up: remove the extracted FMU
                    fmu = next(f for f, d in unzipped.items() if d == inst.unzip_dir)
                    shutil.rmtree(unzipped.pop(fmu))
            elif op == "modules":
                result["modules"] = _modules()
            else:
                raise ValueError(f"driver: unknown op {op!r}")
        except Exception as exc:  # reported, not raised: the test decides whether the failure was expected
            result.update(ok=False, error=f"{type(exc).__name__}: {exc}", status=getattr(exc, "status", None),
                          traceback=traceback.format_exc(limit=3))
            if inst is not None:
                inst.failed = True
            if not call.get("continue"):
                break
    else:
        for inst in instances.values():
            if not inst.freed:
                if not inst.failed:  # FMI 2.0: an instance in the error state may only be freed
                    inst.fmu.terminate()
                inst.fmu.freeInstance()
    return {"results": results, "logs": logs}


def main(argv: list[str]) -> int:
    source = argv[1] if len(argv) > 1 else "-"
    text = sys.stdin.read() if source == "-" else Path(source).read_text(encoding="utf-8")
    out = run(json.loads(text))
    sys.stdout.flush()
    print("\n" + json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))  # a normal exit: our binary leaves nothing behind that could crash it
