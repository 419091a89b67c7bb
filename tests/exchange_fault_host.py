"""A host for tests/test_direct_exchange.py: one of our block FMUs, a fault put into its coopfmu adapter's exchange,
three steps with a read of every output after each, once per fault and path, each with an instance of its own;
prints one JSON object on the last line of stdout: {fault: {path: {"outcome", "logs", "bridge_calls"}}}.

    python tests/exchange_fault_host.py MODEL.fmu FAULT...

The paths: ``direct`` (the binary calls the adapter's exchange_step / exchange_outputs itself,
fmus/native/coopfmu_exchange.c) and ``bridge`` (``Bridge.exchange_entries`` answers None: fmus/bridge.py's
``step`` and ``refresh`` run, as for any other pythonfmu slave). A first instance loads the FMU's shipped packages;
the fault and the call counters go onto their classes before each instance under test is created, and come off
after it ran.
"""
from __future__ import annotations

import json
import signal
import sys
from typing import Any, Callable

import numpy as np
from fmpy import extract, read_model_description
from fmpy import fmi2 as _fmi2
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

# A Python host's Ctrl-C: Python installs its handler only when SIGINT is not ignored at start, and a job started
# in the background of a non-interactive shell (a CI runner's, say) inherits SIGINT ignored; the binary's
# PyErr_SetInterrupt then rightly does nothing. This host is the interactive case the tests are about.
signal.signal(signal.SIGINT, signal.default_int_handler)

N_STEPS = 3
FAULT_AT = 2  # the fault hits the second call of the patched method


class _NoTruth:
    def __bool__(self) -> bool:
        raise ValueError("coopfmu test: no truth value on purpose")


def _from_call(n: int, make: Callable[..., Any]) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """A method that behaves as ``original`` until its ``n``-th call, and as ``make(original(...))`` from then."""
    def wrap(original: Callable[..., Any]) -> Callable[..., Any]:
        calls = [0]

        def method(self, *args):
            calls[0] += 1
            return original(self, *args) if calls[0] < n else make(lambda: original(self, *args))
        return method
    return wrap


def _raise(exc_type: type[BaseException], *args: Any) -> Callable[[Callable[[], Any]], Any]:
    def make(_call: Callable[[], Any]) -> Any:
        raise exc_type(*args)  # a new exception each time: a raised one keeps its traceback, and it would grow
    return make


class _Floats(list):
    """A list subclass: what an adapter hands on when some outputs could not be computed."""


#: fault name -> (adapter method, how it changes it)
FAULTS: dict[str, tuple[str, Callable[[Callable[..., Any]], Callable[..., Any]]] | None] = {
    "none": None,
    "outputs-short": ("exchange_outputs", _from_call(FAULT_AT, lambda call: tuple(call())[:-1])),
    "outputs-list-subclass": ("exchange_outputs", _from_call(FAULT_AT, lambda call: _Floats(call()))),
    "outputs-numpy": ("exchange_outputs", _from_call(1, lambda call: [np.float64(v) for v in call()])),
    "outputs-not-a-number": ("exchange_outputs", _from_call(FAULT_AT, lambda call: ["x", *call()[1:]])),
    "outputs-raise": ("exchange_outputs", _from_call(FAULT_AT, _raise(ValueError, "coopfmu test: outputs failed"))),
    "outputs-interrupt": ("exchange_outputs", _from_call(FAULT_AT, _raise(KeyboardInterrupt))),
    "step-raise": ("exchange_step", _from_call(FAULT_AT, _raise(RuntimeError, "coopfmu test: step failed"))),
    "step-false": ("exchange_step", _from_call(FAULT_AT, lambda call: call() and False)),
    "step-no-truth": ("exchange_step", _from_call(FAULT_AT, lambda call: call() and _NoTruth())),
    "step-interrupt": ("exchange_step", _from_call(FAULT_AT, _raise(KeyboardInterrupt))),
}


def shipped_class(module: str, name: str) -> type:
    [cls] = {getattr(m, name) for key, m in list(sys.modules.items()) if key.endswith("." + module)}
    return cls


class Patches:
    """Methods replaced on classes, and put back."""

    def __init__(self) -> None:
        self._saved: list[tuple[type, str, Any]] = []

    def set(self, cls: type, name: str, method: Any) -> None:
        self._saved.append((cls, name, vars(cls)[name]))
        setattr(cls, name, method)

    def undo(self) -> None:
        for cls, name, original in reversed(self._saved):
            setattr(cls, name, original)
        self._saved.clear()


def counted(patches: Patches, cls: type, name: str, counts: dict[str, int]) -> None:
    original = getattr(cls, name)
    counts[name] = 0

    def method(self, *args):
        counts[name] += 1
        return original(self, *args)
    patches.set(cls, name, method)


class Host:
    def __init__(self, fmu: str):
        self.md = read_model_description(fmu)
        self.unzip_dir = extract(fmu)
        self.logs: list[dict[str, Any]] = []

        def logger(_env, name, status, category, message):
            self.logs.append({"instance": name.decode(), "status": int(status), "category": category.decode(),
                              "first_line": message.decode(errors="replace").splitlines()[0]})

        # kept alive as long as the instances
        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(_fmi2.calloc)
        self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(_fmi2.free)
        self.instance("loader")  # imports the FMU's packages into this process
        self.bridge, self.adapter = shipped_class("bridge", "Bridge"), shipped_class("adapter", "Adapter")

    def instance(self, name: str) -> FMU2Slave:
        slave = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzip_dir,
                          modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        slave.instantiate(loggingOn=True, callbacks=self.callbacks)
        return slave

    def case(self, fault: str, path: str) -> dict[str, Any]:
        patches, counts = Patches(), {}
        for name in ("step", "refresh"):
            counted(patches, self.bridge, name, counts)
        if path == "bridge":
            patches.set(self.bridge, "exchange_entries", lambda self: None)
        if FAULTS[fault] is not None:
            method, change = FAULTS[fault]
            patches.set(self.adapter, method, change(getattr(self.adapter, method)))
        name = f"{fault}/{path}"
        try:
            outcome = self.run(self.instance(name))
        finally:
            patches.undo()
        logs = [{k: v for k, v in m.items() if k != "instance"} for m in self.logs if m["instance"] == name]
        return {"outcome": outcome, "logs": logs, "bridge_calls": counts}

    def run(self, fmu: FMU2Slave) -> list[Any]:
        h = float(self.md.defaultExperiment.stepSize)
        inputs = [v for v in self.md.modelVariables if v.causality == "input" and v.type == "Real"]
        outputs = [v.valueReference for v in self.md.modelVariables if v.causality == "output"]
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        outcome: list[Any] = []

        def call(what: str, fn: Callable[[], Any]) -> None:
            try:
                try:
                    outcome.append([what, 0, fn()])
                except FMICallException as exc:
                    outcome.append([what, int(exc.status), None])
                for _ in range(1000):  # the binary's PyErr_SetInterrupt lands here at the latest
                    pass
            except KeyboardInterrupt:
                outcome.append([what, "KeyboardInterrupt", None])

        for k in range(N_STEPS):
            if k % 2 == 0:  # every Real input pending (the list the binary builds), then none (None)
                call(f"setReal {k}", lambda: fmu.setReal([v.valueReference for v in inputs],
                                                         [float(v.start) for v in inputs]))
            call(f"doStep {k}", lambda: fmu.doStep(k * h, h))
            call(f"getReal {k}", lambda: [float(x) for x in fmu.getReal(outputs)])
        return outcome


if __name__ == "__main__":
    host = Host(sys.argv[1])
    print(json.dumps({fault: {path: host.case(fault, path) for path in ("direct", "bridge")}
                      for fault in sys.argv[2:]}))
