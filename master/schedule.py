"""The compiled exchange schedule: the step loop of :class:`~master.algorithm.FixedStepAlgorithm` planned once.

At every tick the generic exchange (:mod:`master.algorithm`) decides, value by value, which inputs are due, which
outputs are needed and which components step, and calls through :class:`~master.fmu.FmuInstance`'s batches and
fmpy's per-call wrappers.  All of that but two facts is the same at every tick of one *phase* ``m mod D`` (every
exchange period and every component's step divides the macro step ``D``): which inputs are due, which outputs are
needed (a consumer's period divides the tick, or recorded at a macro-step boundary), which components step, what
they hand on.  :class:`CompiledSchedule` plans each phase once into a short program of operations that hold
preallocated ctypes arrays and the FMU's own ``fmi2SetReal``/``fmi2GetReal``/``fmi2DoStep`` function pointers, and
keeps every value in one flat list.  Only the two data-dependent facts are decided at run time, exactly as the
generic exchange decides them: an input is set only when its value changed, an output is read only when its FMU
stepped or one of its direct inputs changed since its last read.  So the FMI calls, their order and their arguments
are those of the generic exchange (tests/test_schedule.py holds values and call counts equal).

Statuses: ``fmi2OK`` and ``fmi2Warning`` go on; ``fmi2Discard`` from ``fmi2DoStep`` goes to the algorithm's discard
handling (retry in halves, or the model ended); any other status, and a call that fails in ctypes, raises the
:class:`~master.errors.MasterError` :class:`~master.fmu.FmuInstance` raises for it, so master/README.md's outcome
table holds unchanged.  Every call is counted in the instance's ``counts`` (``summary["fmu_calls"]``), as the
generic path counts.

Values of every FMI type are exchanged (converted as :meth:`~master.fmu.FmuInstance.get_batch` converts them);
only Real values are checked for NaN/Inf.  Scope: systems with no algebraic loop while stepping; the others step
with the generic exchange (:func:`why_not_compiled` says why).
"""
from __future__ import annotations

import ctypes
import math
import operator
from typing import Any, Callable, Sequence

from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import fmi2ValueReference

from .fmu import _CTYPE

# The algorithm, its runtimes and its nodes (master.algorithm's FixedStepAlgorithm, Runtime, _In, _Out) are typed
# Any here: algorithm.py imports this module, and master's modules import in one direction (tests/test_layers.py).
__all__ = ["CompiledSchedule", "why_not_compiled"]

#: the value of an input no call has set yet: unequal to every value, so the first due exchange sets it
_UNSET = object()
_CALL_FAILED = (OSError, ctypes.ArgumentError)


def why_not_compiled(alg: Any) -> str | None:
    """Why ``alg`` (set up) cannot step with a compiled schedule, or ``None``: it can."""
    if alg.loops["step"]:
        return "an algebraic loop while stepping (solved by iteration in the generic exchange)"
    for node in [*alg.outs, *alg.ins]:
        if node.var.type not in _CTYPE:
            return f"{node.key} is {node.var.type}, not one of {sorted(_CTYPE)}"
    return None


#: FMI type -> the Python values of the values a ctypes array holds (Real and Integer: as they are)
_FROM_C: dict[str, Callable[[list], list] | None] = {
    "Real": None, "Integer": None, "Boolean": lambda xs: [x != 0 for x in xs],
    "String": lambda xs: [(x or b"").decode("utf-8", "replace") for x in xs]}
#: FMI type -> the values a ctypes array takes for Python values (Real: as they are)
_TO_C: dict[str, Callable[[list], list] | None] = {
    "Real": None, "Integer": lambda xs: [int(x) for x in xs], "Boolean": lambda xs: [1 if x else 0 for x in xs],
    "String": lambda xs: [str(x).encode("utf-8") for x in xs]}


class _Fmi:
    """One instance's raw calls and its call counts.  fmpy sets each function's ``argtypes`` and ``restype``
    on the library object (``slave.dll``) when it loads it; its per-call wrappers (status check, call logger)
    are what the schedule leaves out and does itself."""

    __slots__ = ("inst", "component", "dll", "do_step", "counts")

    def __init__(self, inst: Any):
        slave = inst.slave
        self.inst, self.component, self.counts, self.dll = inst, slave.component, inst.counts, slave.dll
        self.do_step = slave.dll.fmi2DoStep

    def failed(self, call: str, why: int | BaseException) -> Exception:
        """The error :class:`~master.fmu.FmuInstance` raises for a status above fmi2Warning or a failed call."""
        exc = FMICallException(call, why) if isinstance(why, int) else why
        return self.inst._fail(call, exc)


def _gather(slots: Sequence[int]) -> Callable[[list], tuple]:
    """A function giving the values at ``slots`` of a list as a tuple, in C (``operator.itemgetter``)."""
    if len(slots) == 1:
        (k,) = slots
        return lambda values: (values[k],)
    return operator.itemgetter(*slots)


def _span(slots: Sequence[int]) -> slice | None:
    """``slots`` as a slice when they are consecutive (the flat list is laid out so that most are), else None."""
    if slots and list(slots) == list(range(slots[0], slots[0] + len(slots))):
        return slice(slots[0], slots[0] + len(slots))
    return None


class _Transfer:
    """One FMI get or set call of variables of one component and type: preallocated value-reference and value
    arrays (all the variables, or a subset written into ``sub_vr``), the typed function, the conversion."""

    __slots__ = ("fmi", "type", "n", "vrs", "vr_arr", "sub_vr", "arr", "function", "call", "kind", "convert",
                 "values", "stale")

    def __init__(self, fmi: _Fmi, kind: str, variables: Sequence[Any], values: list, stale: list):
        self.fmi, self.kind, self.values, self.stale = fmi, kind, values, stale
        self.type, self.n = variables[0].type, len(variables)
        self.vrs = [v.vr for v in variables]
        self.vr_arr = (fmi2ValueReference * self.n)(*self.vrs)
        self.sub_vr = (fmi2ValueReference * self.n)()
        self.arr = (_CTYPE[self.type] * self.n)()
        self.call = f"fmi2{kind.capitalize()}{self.type}"
        self.function = getattr(fmi.dll, self.call)
        self.convert = (_FROM_C if kind == "get" else _TO_C)[self.type]

    def _call(self, vr: Any, n: int) -> None:
        fmi = self.fmi
        fmi.counts[self.kind] += 1
        try:
            status = self.function(fmi.component, vr, n, self.arr)
        except _CALL_FAILED as e:
            raise fmi.failed(self.call, e) from e
        if status > 1:
            raise fmi.failed(self.call, status)


class _SetInputs(_Transfer):
    """Set the due inputs of one component and type that changed (the generic ``_set_inputs``)."""

    __slots__ = ("rt", "in_slots", "src_slots", "scales", "deps", "all_deps", "sources", "current", "in_span",
                 "deps_span", "trues")

    def __init__(self, fmi: _Fmi, rt: Any, inputs: Sequence[Any], slot: dict[Any, int],
                 values: list, stale: list):
        super().__init__(fmi, "set", [i.var for i in inputs], values, stale)
        self.rt = rt
        self.in_slots = [slot[i] for i in inputs]
        self.src_slots = [slot[i.source] for i in inputs]
        # the generic source_value: factor * v + offset with 1 and 0 for what is not given (same arithmetic)
        self.scales = None
        if any(i.factor is not None or i.offset is not None for i in inputs):
            self.scales = [None if i.factor is None and i.offset is None else
                           (1.0 if i.factor is None else i.factor, 0.0 if i.offset is None else i.offset)
                           for i in inputs]
        self.deps = [[slot[o] for o in i.dependents["step"]] for i in inputs]
        self.all_deps = sorted({s for d in self.deps for s in d})
        self.sources, self.current = _gather(self.src_slots), _gather(self.in_slots)
        self.in_span, self.deps_span = _span(self.in_slots), _span(self.all_deps)
        self.trues = [True] * len(self.all_deps)

    def __call__(self, m: int) -> None:
        if self.rt.ended:  # FMI 2.0: after fmi2Terminated only values may be read
            return
        values = self.values
        new = self.sources(values)
        if self.scales is not None:
            new = tuple(v if sc is None else sc[0] * v + sc[1] for v, sc in zip(new, self.scales))
        old = self.current(values)
        if new == old:
            return
        if not any(map(operator.eq, new, old)):  # all changed (_UNSET equals no value): the common case in C
            self.arr[:] = new if self.convert is None else self.convert(new)
            if self.in_span is not None:
                values[self.in_span] = new
            else:
                for k, v in zip(self.in_slots, new):
                    values[k] = v
            if self.deps_span is not None:
                self.stale[self.deps_span] = self.trues
            else:
                for s in self.all_deps:
                    self.stale[s] = True
            self._call(self.vr_arr, self.n)
            return
        changed = [k for k in range(self.n) if new[k] != old[k]]
        for j, k in enumerate(changed):
            self.sub_vr[j] = self.vrs[k]
            self.arr[j] = new[k] if self.convert is None else self.convert([new[k]])[0]
            values[self.in_slots[k]] = new[k]
            for s in self.deps[k]:
                self.stale[s] = True
        self._call(self.sub_vr, len(changed))


class _GetOutputs(_Transfer):
    """Read the needed outputs of one component and type: those stale (the exchange) or all (``always``: what
    a component hands on right after its step); the values are those at tick ``m + ahead``."""

    __slots__ = ("alg", "nodes", "slots", "always", "ahead", "real", "span", "falses")

    def __init__(self, fmi: _Fmi, alg: Any, outputs: Sequence[Any], slot: dict[Any, int],
                 values: list, stale: list, always: bool, ahead: int):
        super().__init__(fmi, "get", [o.var for o in outputs], values, stale)
        self.alg, self.nodes, self.always, self.ahead = alg, list(outputs), always, ahead
        self.real = self.type == "Real"
        self.slots = [slot[o] for o in outputs]
        self.span, self.falses = _span(self.slots), [False] * self.n

    def __call__(self, m: int) -> None:
        picked = None if self.always else self._stale_positions()
        if picked == []:
            return
        if picked is None:
            vals = self._get(self.vr_arr, self.n)
        else:
            for j, k in enumerate(picked):
                self.sub_vr[j] = self.vrs[k]
            vals = self._get(self.sub_vr, len(picked))
        if self.real and not math.isfinite(sum(vals)):  # a NaN or Inf makes the sum one (then each is checked)
            self._check(vals, picked, m + self.ahead)
        values, stale = self.values, self.stale
        if picked is None and self.span is not None:
            values[self.span], stale[self.span] = vals, self.falses
            return
        for s, v in zip(self.slots if picked is None else [self.slots[k] for k in picked], vals):
            values[s] = v
            stale[s] = False

    def _stale_positions(self) -> list[int] | None:
        """Positions of the stale outputs; None: all of them."""
        if self.span is not None:
            flags = self.stale[self.span]
            if all(flags):
                return None
            return [k for k, flag in enumerate(flags) if flag]
        picked = [k for k, s in enumerate(self.slots) if self.stale[s]]
        return None if len(picked) == self.n else picked

    def _get(self, vr: Any, n: int) -> list[Any]:
        self._call(vr, n)
        return self.arr[:n] if self.convert is None else self.convert(self.arr[:n])

    def _check(self, vals: list[float], picked: list[int] | None, m: int) -> None:
        nodes = self.nodes if picked is None else [self.nodes[k] for k in picked]
        for o, v in zip(nodes, vals):
            self.alg._check_value(o, v, m)


class _DoStep:
    """``fmi2DoStep`` of one component from ``t_m`` over its step; its outputs are stale afterwards."""

    __slots__ = ("fmi", "alg", "rt", "t0", "h", "step_s", "out_slots", "stale")

    def __init__(self, fmi: _Fmi, alg: Any, rt: Any, slot: dict[Any, int], stale: list):
        self.fmi, self.alg, self.rt, self.stale = fmi, alg, rt, stale
        self.t0, self.h = alg.system.start_time, alg.system.base_step
        self.step_s = rt.d * alg.h  # the generic path's step length, the same product
        self.out_slots = [slot[o] for o in rt.outs.values()]

    def __call__(self, m: int) -> None:
        fmi, t = self.fmi, self.t0 + m * self.h  # System.time_at(m)
        inst = fmi.inst
        inst.time = t
        fmi.counts["doStep"] += 1
        try:
            status = fmi.do_step(fmi.component, t, self.step_s, 1)
        except _CALL_FAILED as e:
            raise fmi.failed("fmi2DoStep", e) from e
        if status > 1:
            if status != 2:
                raise fmi.failed("fmi2DoStep", status)
            inst.discard_count += 1
            self.alg._discarded(self.rt, m)
        else:
            inst.time = t + self.step_s
        for s in self.out_slots:
            self.stale[s] = True


class CompiledSchedule:
    """The step ticks of a set-up :class:`~master.algorithm.FixedStepAlgorithm`, one program per phase
    ``m mod D`` (module docstring).  :meth:`load` takes the values the generic initialization left in the
    nodes; :meth:`tick` is the generic ``step_tick``; :meth:`value_of` reads a node's current value."""

    def __init__(self, alg: Any):
        self.alg = alg
        nodes = self._layout(alg)
        self.slot: dict[Any, int] = {node: k for k, node in enumerate(nodes)}
        self.nodes = nodes
        self.values: list[Any] = [_UNSET] * len(nodes)
        self.stale: list[bool] = [True] * len(nodes)
        self.fmis = {name: _Fmi(rt.inst) for name, rt in alg.rts.items()}
        self._ops: dict[tuple, Any] = {}
        self.programs: list[list[Callable[[int], None]]] = [self._program(p) for p in range(alg.D)]

    @staticmethod
    def _layout(alg: Any) -> list[Any]:
        """Every node once, in the order the exchange's groups hold them: a group's values, and the outputs its
        inputs feed directly, then lie side by side in the flat list (slices, not loops, at run time)."""
        order: dict[Any, None] = {}
        for st in alg.plans["step"]:
            for g in [*st.set_groups, *st.get_groups]:
                order.update(dict.fromkeys(g.nodes))
                for i in g.nodes if g in st.set_groups else ():
                    order.update(dict.fromkeys(i.dependents["step"]))
        order.update(dict.fromkeys([*alg.outs, *alg.ins]))
        return list(order)

    def _program(self, p: int) -> list[Callable[[int], None]]:
        """The operations of a tick ``m`` with ``m mod D == p``: the due steps, then the exchange at ``m + 1``."""
        alg, ops = self.alg, []
        for rt in alg.stepping:
            if p % rt.d:
                continue
            fmi = self.fmis[rt.name]
            for g in rt.la_in_groups:
                ops += self._sets(g.nodes, p)
            ops.append(self._op(("step", rt.name), lambda: _DoStep(fmi, alg, rt, self.slot, self.stale)))
            for g in rt.la_out_groups:
                ops.append(self._get(g.nodes, True, rt.d))
        q = p + 1
        boundary = q % alg.D == 0
        for st in alg.plans["step"]:
            for g in st.set_groups:
                ops += self._sets(g.nodes, q)
            for g in st.get_groups:
                needed = [o for o in g.nodes if o.needed(q, boundary)]
                if needed:
                    ops.append(self._get(needed, False, 1))
        return ops

    def _op(self, key: tuple, make: Callable[[], Any]) -> Any:
        """The operation ``key`` names, made once: phases that move the same values share it (so a long macro
        step of many phases holds as many operations as there are different ones, not one per phase)."""
        op = self._ops.get(key)
        if op is None:
            op = self._ops[key] = make()
        return op

    def _get(self, outputs: Sequence[Any], always: bool, ahead: int) -> _GetOutputs:
        fmi = self.fmis[outputs[0].rt.name]
        return self._op(("get", always, ahead, *map(id, outputs)),
                        lambda: _GetOutputs(fmi, self.alg, outputs, self.slot, self.values, self.stale, always, ahead))

    def _sets(self, inputs: Sequence[Any], q: int) -> list[_SetInputs]:
        due = [i for i in inputs if q % i.period == 0]
        if not due:
            return []
        fmi = self.fmis[due[0].rt.name]
        return [self._op(("set", *map(id, due)),
                         lambda: _SetInputs(fmi, due[0].rt, due, self.slot, self.values, self.stale))]

    def load(self) -> None:
        """Take over the values and staleness the generic exchange holds (after initialization)."""
        for k, node in enumerate(self.nodes):
            has = getattr(node, "has_value", True)
            self.values[k] = node.value if has and node.value is not None else _UNSET
            self.stale[k] = getattr(node, "stale", False)

    def tick(self, m: int) -> None:
        for op in self.programs[m % self.alg.D]:
            op(m)

    def run(self, m_begin: int, m_end: int) -> None:
        """Ticks ``m_begin`` .. ``m_end - 1`` (a macro step's)."""
        for m in range(m_begin, m_end):
            self.tick(m)

    def reader(self, nodes: Sequence[Any]) -> Callable[[], list[Any]]:
        """A function returning the current values of ``nodes``, in that order (one C-level gather)."""
        values, get = self.values, operator.itemgetter(*[self.slot[node] for node in nodes])
        if len(nodes) == 1:
            return lambda: [get(values)]
        return lambda: list(get(values))

    def value_of(self, node: Any) -> Callable[[], Any]:
        """A function returning ``node``'s current value."""
        values, k = self.values, self.slot[node]
        return lambda: values[k]
