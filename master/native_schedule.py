"""The compiled exchange schedule stepped in C: :class:`NativeSchedule`.

:class:`~master.schedule.CompiledSchedule` plans each phase of the step loop into operations and runs them in
Python, one ctypes call per FMI call.  :class:`NativeSchedule` keeps that plan and hands the operations, lowered to
C structures, to ``cf_run`` of ``master/native/exchange.c`` (:mod:`master.native_exchange`): a macro step's ticks
are one call from Python, and the FMI calls are made from C.  The values live in one C array of doubles.

What is not the plain case stops ``cf_run`` at that operation, and this module handles it exactly as the Python
schedule does, then resumes after it: a status above fmi2Warning raises the same
:class:`~master.errors.MasterError`; fmi2Discard from ``fmi2DoStep`` goes to the algorithm's discard handling;
a non-finite output raises the algorithm's error for it.  Call counts and each instance's ``time`` are copied back
after every call.  Scope: systems whose exchanged values are Real, Integer or Boolean (held as doubles: exact for all three;
:func:`why_not_native`); a system with a String connection steps with the Python schedule.
"""
from __future__ import annotations

import ctypes
from typing import Any, Callable, Sequence

import numpy as np

from .native_exchange import load_library, unavailable
from .schedule import CompiledSchedule, _DoStep, _GetOutputs, _SetInputs, _UNSET

__all__ = ["NativeSchedule", "why_not_native"]

_P = ctypes.POINTER
_I32, _U8, _F64, _UINT = ctypes.c_int32, ctypes.c_uint8, ctypes.c_double, ctypes.c_uint
_DONE, _STATUS, _DISCARD, _NONFINITE = 0, 1, 2, 3
_KIND = {_SetInputs: 0, _GetOutputs: 1, _DoStep: 2}
#: the FMI types the C loop exchanges (held as doubles) and how a value of each is given back to Python
_TYPES = {"Real": (0, None), "Integer": (1, int), "Boolean": (2, bool)}


class _Fmu(ctypes.Structure):
    _fields_ = [("component", ctypes.c_void_p), ("set_real", ctypes.c_void_p), ("get_real", ctypes.c_void_p),
                ("do_step", ctypes.c_void_p), ("set_integer", ctypes.c_void_p), ("set_boolean", ctypes.c_void_p),
                ("get_integer", ctypes.c_void_p), ("get_boolean", ctypes.c_void_p), ("n_set", ctypes.c_int64), ("n_get", ctypes.c_int64),
                ("n_do_step", ctypes.c_int64), ("time", _F64), ("ended", _I32), ("timed", _I32),
                ("call_ns", ctypes.c_int64)]


class _Op(ctypes.Structure):
    _fields_ = [("kind", _I32), ("type", _I32), ("fmu", _I32), ("n", _I32), ("always", _I32), ("vrs", _P(_UINT)),
                ("slots", _P(_I32)), ("src", _P(_I32)), ("scaled", _P(_U8)), ("factor", _P(_F64)),
                ("offset", _P(_F64)), ("dep_start", _P(_I32)), ("deps", _P(_I32)), ("step_s", _F64),
                ("sub_vr", _P(_UINT)), ("buf", _P(_F64)), ("ibuf", _P(ctypes.c_int)), ("picked", _P(_I32))]


class _Plan(ctypes.Structure):
    _fields_ = [("fmus", _P(_Fmu)), ("ops", _P(_Op)), ("program_start", _P(_I32)), ("op_index", _P(_I32)),
                ("D", _I32), ("t0", _F64), ("h", _F64), ("values", _P(_F64)), ("known", _P(_U8)),
                ("stale", _P(_U8)), ("stop_tick", ctypes.c_int64), ("stop_position", _I32),
                ("stop_status", _I32)]


def why_not_native(alg: Any) -> str | None:
    """Why ``alg``'s compiled schedule cannot step in C, or ``None``: it can."""
    for node in [*alg.outs, *alg.ins]:
        if node.var.type not in _TYPES:
            return f"{node.key} is {node.var.type} (the C step loop exchanges Real, Integer and Boolean values)"
    return unavailable()


def _array(ctype: Any, values: Sequence[Any]) -> Any:
    """A C array of ``values`` (one element at least, so that a pointer to it is never NULL)."""
    return (ctype * max(1, len(values)))(*values)


class NativeSchedule(CompiledSchedule):
    """A :class:`~master.schedule.CompiledSchedule` whose ticks run in C (module docstring)."""

    def __init__(self, alg: Any):
        super().__init__(alg)
        self.lib = load_library()
        self._keep: list[Any] = []  # every C array the structures point into
        n = len(self.nodes)
        self.c_values, self.c_known, self.c_stale = (_F64 * n)(), (_U8 * n)(), (_U8 * n)()
        self.array = np.ctypeslib.as_array(self.c_values)
        names = list(self.fmis)
        self.fmu_index = {name: k for k, name in enumerate(names)}
        self.c_fmus = (_Fmu * len(names))(*[self._fmu(self.fmis[name]) for name in names])
        self.unique = list({id(op): op for program in self.programs for op in program}.values())
        self._position = {id(op): k for k, op in enumerate(self.unique)}  # an operation's place in c_ops
        self.c_ops = (_Op * len(self.unique))(*[self._op_struct(op) for op in self.unique])
        starts, index = [0], []
        for program in self.programs:
            index += [self._position[id(op)] for op in program]
            starts.append(len(index))
        self.plan = _Plan(self.c_fmus, self.c_ops, _array(_I32, starts), _array(_I32, index), alg.D,
                          alg.system.start_time, alg.system.base_step, self.c_values, self.c_known, self.c_stale)
        self._keep += [self.plan.program_start, self.plan.op_index]
        self._address = ctypes.addressof(self.plan)
        self._synced = [(0, 0, 0) for _ in names]

    @staticmethod
    def _fmu(fmi: Any) -> _Fmu:
        address = lambda f: ctypes.cast(f, ctypes.c_void_p).value  # noqa: E731
        dll = fmi.dll
        return _Fmu(fmi.component, *[address(getattr(dll, f"fmi2{name}")) for name in (
            "SetReal", "GetReal", "DoStep", "SetInteger", "SetBoolean", "GetInteger", "GetBoolean")])

    def _op_struct(self, op: Any) -> _Op:
        """``op`` as the C loop reads it (its arrays kept alive in ``_keep``)."""
        arrays: dict[str, Any] = {}
        if isinstance(op, _DoStep):
            fmu, n, slots = self.fmu_index[op.rt.name], len(op.out_slots), op.out_slots
            arrays.update(slots=_array(_I32, slots))
        else:
            fmu, n = self.fmu_index[op.fmi.inst.name], op.n
            arrays.update(vrs=_array(_UINT, op.vrs), sub_vr=_array(_UINT, [0] * n), buf=_array(_F64, [0.0] * n),
                          ibuf=_array(ctypes.c_int, [0] * n), picked=_array(_I32, [0] * n))
        if isinstance(op, _SetInputs):
            arrays.update(slots=_array(_I32, op.in_slots), src=_array(_I32, op.src_slots),
                          dep_start=_array(_I32, np.cumsum([0] + [len(d) for d in op.deps]).tolist()),
                          deps=_array(_I32, [s for d in op.deps for s in d]))
            if op.scales is not None:
                arrays.update(scaled=_array(_U8, [sc is not None for sc in op.scales]),
                              factor=_array(_F64, [sc[0] if sc else 0.0 for sc in op.scales]),
                              offset=_array(_F64, [sc[1] if sc else 0.0 for sc in op.scales]))
        elif isinstance(op, _GetOutputs):
            arrays.update(slots=_array(_I32, op.slots))
        self._keep += list(arrays.values())
        return _Op(kind=_KIND[type(op)], type=_TYPES[getattr(op, "type", "Real")][0], fmu=fmu, n=n,
                   always=int(getattr(op, "always", False)), step_s=getattr(op, "step_s", 0.0), **arrays)

    # -- values ------------------------------------------------------------------------------------------------
    def load(self) -> None:
        """Take over the values and staleness the generic exchange holds (after initialization)."""
        super().load()
        for k, value in enumerate(self.values):
            known = value is not _UNSET
            self.c_values[k] = float(value) if known else 0.0
            self.c_known[k] = known
            self.c_stale[k] = self.stale[k]

    def reader(self, nodes: Sequence[Any]) -> Callable[[], list[Any]]:
        """A function returning the current values of ``nodes``, in that order (one gather from the C array)."""
        array, index = self.array, np.array([self.slot[node] for node in nodes], dtype=np.intp)
        typed = [(j, _TYPES[node.var.type][1]) for j, node in enumerate(nodes) if node.var.type != "Real"]
        if not typed:
            return lambda: array[index].tolist()

        def read() -> list[Any]:
            row = array[index].tolist()
            for j, convert in typed:
                row[j] = convert(row[j])
            return row

        return read

    def value_of(self, node: Any) -> Callable[[], Any]:
        values, k, convert = self.c_values, self.slot[node], _TYPES[node.var.type][1]
        if convert is None:
            return lambda: values[k]
        return lambda: convert(values[k])

    # -- stepping ----------------------------------------------------------------------------------------------
    def tick(self, m: int) -> None:
        self.run(m, m + 1)

    def run(self, m_begin: int, m_end: int) -> None:
        """Ticks ``m_begin`` .. ``m_end - 1`` (a macro step's, from the algorithm): in C, with every stop handled
        here as the Python schedule handles it, then resumed after the operation that stopped."""
        m, position = m_begin, 0
        while True:
            result = self.lib.cf_run(self._address, m, m_end, position)
            self._sync()
            if result == _DONE:
                return
            m, position = self.plan.stop_tick, self.plan.stop_position
            self._handle(result, self.programs[m % self.alg.D][position], m)
            position += 1

    def _handle(self, result: int, op: Any, m: int) -> None:
        """What the Python schedule does where the C loop stopped at ``op`` of tick ``m``."""
        status = self.plan.stop_status
        if result == _STATUS:
            raise op.fmi.failed("fmi2DoStep" if isinstance(op, _DoStep) else op.call, status)
        if result == _NONFINITE:
            picked = [k for k, s in enumerate(op.slots) if op.always or self.c_stale[s]]
            buf = self.c_ops[self._position[id(op)]].buf
            op._check([buf[j] for j in range(len(picked))], picked, m + op.ahead)
            raise RuntimeError(f"the C exchange found a non-finite value in {op.call} that the check did not")
        if result != _DISCARD:
            raise RuntimeError(f"the C exchange stopped with an unknown result {result}")
        inst = op.fmi.inst
        inst.discard_count += 1
        self.alg._discarded(op.rt, m)  # retried from Python, kept (the model ended) or raised
        for s in op.out_slots:
            self.c_stale[s] = 1
        fmu = self.c_fmus[self.fmu_index[op.rt.name]]
        fmu.time = inst.time
        for name, k in self.fmu_index.items():
            self.c_fmus[k].ended = int(self.alg.rts[name].ended)

    def _sync(self) -> None:
        """Copy the C loop's call counts (as increments) and step times back to the instances."""
        for k, fmi in enumerate(self.fmis.values()):
            f = self.c_fmus[k]
            counts = (f.n_set, f.n_get, f.n_do_step)
            last = self._synced[k]
            if counts != last:
                c = fmi.counts
                c["set"] += counts[0] - last[0]
                c["get"] += counts[1] - last[1]
                if counts[2] != last[2]:
                    c["doStep"] += counts[2] - last[2]
                    fmi.inst.time = f.time
                self._synced[k] = counts

    # -- measuring (benchmarks/bench_cosim.py) -------------------------------------------------------------------
    def time_calls(self, on: bool = True) -> None:
        """Add the wall time of every FMI call the C loop makes to :meth:`call_seconds` (off by default)."""
        for f in self.c_fmus:
            f.timed = int(on)

    def call_seconds(self) -> float:
        """Wall time inside the FMI calls the C loop made while :meth:`time_calls` was on [s]."""
        return sum(f.call_ns for f in self.c_fmus) * 1e-9
