"""The co-simulation algorithm (libcosim's ``algorithm`` / ``fixed_step_algorithm``): the exchange plan and
the steps.

:class:`Algorithm` is what the execution (:mod:`master.run`) needs of an algorithm, chosen once by name
(:func:`make_algorithm`): :meth:`~Algorithm.setup` (the exchange plan for the instances),
:meth:`~Algorithm.initialize` (Initialization Mode, consistent values at ``t0``), :meth:`~Algorithm.do_step`
(one macro step), :meth:`~Algorithm.delay_table`, and :meth:`~Algorithm.reader` -- the one way observers
get values (they never reach into the plan).  :class:`GaussSeidel` and :class:`Jacobi` are the two fixed-step
algorithms of :class:`FixedStepAlgorithm`; they differ only in which values a component's inputs take before
its step (the delay table below).  Everything here is generic FMI 2.0 co-simulation; nothing knows what the
FMUs model.

Time grid
---------
Base step ``h`` (SSP ``osp:FixedStepAlgorithm baseStepSize``), component
``i`` steps ``h_i = d_i*h`` (``osp:StepSizeHint``), macro step ``H = D*h`` with
``D = lcm(d_i)``.  Time is always computed from an integer tick counter,
``t_m = t0 + m*h`` -- never accumulated with ``+=``.  Component ``i`` calls
``fmi2DoStep(t_m, d_i*h)`` at the ticks ``m`` that are multiples of ``d_i``.  One
CSV row is written per macro step (``m`` multiple of ``D``), including ``t0``.

Communication points are consistent ("algebraic pass")
-----------------------------------------------------
At ``t0`` (in Initialization Mode, and again after ``fmi2ExitInitializationMode``)
and after every tick, the master runs an *exchange*: it walks the variable
graph -- output -> input along connections, input -> output inside an FMU where
``ModelStructure`` declares a direct dependency (``dependencies`` absent = on
all inputs, ``""`` = none; in Initialization Mode ``InitialUnknowns`` is used
where it lists the output) -- in topological order, setting each input from its
source output and then reading the outputs that depend on it.  So all values at
a communication point are consistent: a chain of direct-feedthrough FMUs passes
a value through in the *same* instant, with no delay, under every algorithm.
Calls are minimal: an input is set only when its value changed, an output is
read only if its FMU stepped or one of its direct inputs changed since the
last read.  A cycle of direct-feedthrough edges (a true algebraic loop) is
solved by fixed-point iteration: set loop inputs, read loop outputs, until every
loop output changes by at most ``LOOP_ATOL + LOOP_RTOL*|y|`` (1e-12 + 1e-9|y|),
at most ``LOOP_MAX_ITER`` = 100 sweeps; otherwise :class:`MasterError` names the
loop's variables.

Delays: which value does an input hold *during* a step?
-------------------------------------------------------
FMI 2.0 co-simulation inputs are held constant over ``fmi2DoStep`` (we do not
pass input derivatives).  For a connection ``j.y -> i.u`` and a step of ``i``
from ``t_k`` to ``t_{k+1}``:

============  ===============================================  ====================  =========
algorithm     link                                              ``u`` during the step  delay
============  ===============================================  ====================  =========
jacobi        every link                                        ``y_j(t_k)``          1 step
gauss-seidel  ``j`` before ``i`` in the order, same step size   ``y_j(t_{k+1})``      0
gauss-seidel  ``j`` after ``i`` (or ``j == i``), same step size ``y_j(t_k)``          1 step
both          ``j``, ``i`` with different step sizes            ``y_j(T)``, held      see below
============  ===============================================  ====================  =========

"1 step" = the receiver's step ``h_i``: the effect of ``y_j`` on ``i``'s *state*
lags by one step (zero-order hold of the start value).  Values at the
communication points are still consistent (algebraic pass above), so an output
of ``i`` that depends *directly* on ``u`` shows ``y_j`` with no delay; the delay
only enters through ``i``'s state.  Example, ramp -> gain -> gain -> hold (hold:
``y(t_{k+1}) = u`` held during the step, no feedthrough): the gains' outputs
equal ``2*ramp(t_k)``, ``6*ramp(t_k)`` at every ``t_k`` under both algorithms; the
hold shows ``6*ramp(t_{k-1})`` under Jacobi and ``6*ramp(t_k)`` under Gauss-Seidel.

Gauss-Seidel order: topological order of the component graph (edges
source -> receiver, only between components with the same step size); a
feedback cycle is broken at the first component (declaration order) whose
outputs read inside the cycle have no direct feedthrough -- e.g. a plant whose
outputs are states -- so that what it hands on after its step is final.  Before
stepping ``i`` the master sets ``i``'s inputs from the components already
stepped in this tick; after the step it reads the outputs that later components
need.  (If ``j``'s output depends directly on an input fed by a later
component, ``i`` sees it computed with that input still at ``t_k``.)  The order
used is ``summary["order"]``; ``summary["delays"]`` lists every link's delay.

Feedthrough: ``resolve`` (default) or ``delay``
-----------------------------------------------
``resolve`` is the exchange above.  ``delay`` is libcosim's semantics (and most FMI
masters'): while stepping, outputs are read only after ``fmi2DoStep``; a declared
direct dependency is ignored, so a direct-feedthrough output at ``t_{k+1}`` is the
value computed from the inputs the FMU held during its step from ``t_k`` (the
inputs set at ``t_{k+1}`` reach it only through its next step).  Initialization
is still resolved (libcosim iterates its initial exchange), so the values at
``t0`` are the same under both.  Each row of ``summary["delays"]`` says whether
its source output is delayed this way (``feedthrough_delayed``).  Measured on the
circle system: libcosim and ``jacobi`` + ``delay`` agree to 5e-12 (tests/test_libcosim.py).

Multi-rate: connections between components with different steps are
exchanged only at their common communication points, multiples of
``lcm(d_i, d_j)*h``: a fast component (e.g. plant and contact model at 1 ms)
exchanges with its fast partners every sub-step and holds the slow
components' outputs (e.g. a 9 ms controller) constant between their steps;
the slow component sees the fast ones' outputs at its own step boundaries.
"""


from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

from abc import ABC, abstractmethod
from typing import Callable, ClassVar, Mapping

from .errors import FmuTerminated, MasterError, StepDiscarded, format_time
from .fmu import FmuInstance, VariableInfo
from .graph import condensation_levels, gauss_seidel_order
from .options import ALGORITHMS, FEEDTHROUGH, check_choice
from .native_exchange import unavailable as native_unavailable
from .native_schedule import NativeSchedule, why_not_native
from .schedule import CompiledSchedule, why_not_compiled
from .system import GRID_RTOL, Component, Connection, System

__all__ = ["Algorithm", "FixedStepAlgorithm", "GaussSeidel", "Jacobi", "make_algorithm", "Runtime", "delay_table",
           "ALGORITHMS", "FEEDTHROUGH", "MODES", "LOOP_RTOL", "LOOP_ATOL", "LOOP_MAX_ITER", "MAX_STEP_HALVINGS"]

LOOP_RTOL = 1e-9
LOOP_ATOL = 1e-12
LOOP_MAX_ITER = 100
#: a discarded step is split in halves at most this deep (pieces >= step / 2**10)
MAX_STEP_HALVINGS = 10
MODES = ("init", "step")  # Initialization Mode (InitialUnknowns) and stepping (ModelStructure/Outputs)


# ----------------------------------------------------------------------------
# the variable graph: one node per connected output and input
# ----------------------------------------------------------------------------


class _Out:
    __slots__ = ("rt", "var", "value", "stale", "consumers", "periods", "recorded", "is_real", "key", "dep_in_step")

    def __init__(self, rt: "Runtime", var: VariableInfo):
        self.rt = rt
        self.var = var
        self.value: Any = None
        self.stale = True
        self.consumers: list[_In] = []
        self.periods: list[int] = []
        self.recorded = False
        self.is_real = var.type == "Real"
        self.key = f"{rt.name}.{var.name}"
        self.dep_in_step: list[_In] = []

    def needed(self, m: int, boundary: bool) -> bool:
        if boundary and self.recorded:
            return True
        for p in self.periods:
            if m % p == 0:
                return True
        return False


class _In:
    __slots__ = ("rt", "var", "source", "factor", "offset", "period", "value", "has_value", "dependents", "conn", "key")

    def __init__(self, rt: "Runtime", var: VariableInfo, source: _Out, conn: Connection, period: int):
        self.rt = rt
        self.var = var
        self.source = source
        self.conn = conn
        self.factor = conn.factor
        self.offset = conn.offset
        self.period = period
        self.value: Any = None
        self.has_value = False
        self.dependents: dict[str, list[_Out]] = {"init": [], "step": []}
        self.key = f"{rt.name}.{var.name}"

    def source_value(self) -> Any:
        v = self.source.value
        if self.factor is not None or self.offset is not None:
            v = (1.0 if self.factor is None else self.factor) * v + (0.0 if self.offset is None else self.offset)
        return v


class Runtime:
    def __init__(self, comp: Component, inst: FmuInstance):
        self.name = comp.name
        self.comp = comp
        self.inst = inst
        self.d = comp.decimation
        self.outs: dict[str, _Out] = {}
        self.ins: dict[str, _In] = {}
        self.lookahead_in: list[_In] = []
        self.lookahead_out: list[_Out] = []
        self.la_in_groups: list[_Group] = []
        self.la_out_groups: list[_Group] = []
        self.ended = False  # its model ended the simulation (fmi2Terminated): no input is set any more


class _Group:
    """Nodes of one component and one type handled by one FMI call."""

    __slots__ = ("rt", "type", "nodes", "batch", "n")

    def __init__(self, rt: Runtime, type_: str, nodes: list):
        self.rt = rt
        self.type = type_
        self.nodes = nodes
        self.n = len(nodes)
        self.batch = rt.inst.batch(type_, [x.var.vr for x in nodes])


def _groups(nodes: Sequence) -> list[_Group]:
    by: dict[tuple[int, str], list] = {}
    order: list[tuple[int, str]] = []
    for x in nodes:
        k = (id(x.rt), x.var.type)
        if k not in by:
            by[k] = []
            order.append(k)
        by[k].append(x)
    return [_Group(by[k][0].rt, by[k][0].var.type, by[k]) for k in order]


@dataclass
class _Loop:
    inputs: list[_In]
    outputs: list[_Out]
    in_groups: list[_Group]
    out_groups: list[_Group]
    max_iterations: int = 0
    solves: int = 0

    @property
    def names(self) -> list[str]:
        return [x.key for x in self.outputs] + [x.key for x in self.inputs]


@dataclass
class _Stage:
    set_groups: list[_Group] = field(default_factory=list)
    get_groups: list[_Group] = field(default_factory=list)
    loops: list[_Loop] = field(default_factory=list)


# ----------------------------------------------------------------------------
# the interface the execution drives
# ----------------------------------------------------------------------------


class Algorithm(ABC):
    """A co-simulation algorithm as the execution (:mod:`master.run`) drives it, in this order:

    1. :meth:`setup` once, with the instantiated components (start values written);
    2. :meth:`initialize`: Initialization Mode; afterwards every value at ``t0`` is consistent;
    3. :meth:`do_step` for macro steps ``0, 1, ...``; after each the values at its end are consistent.
       ``ended`` is set when a component's model ended the simulation exactly at the end of that step
       (``fmi2Terminated``, ``fmi2LastSuccessfulTime`` = the step's end): the step's values are kept and
       the run stops after it.  Any other ending raises (:class:`~master.errors.MasterError` and kin).

    Observers read values only through :meth:`reader`.  ``name`` is the name users choose it by
    (:data:`~master.options.ALGORITHMS`).
    """

    name: ClassVar[str]
    ended: FmuTerminated | None = None

    @abstractmethod
    def setup(self, instances: Mapping[str, FmuInstance]) -> None:
        """Build the exchange plan for ``instances`` (component name -> instance)."""

    @abstractmethod
    def initialize(self) -> None:
        """Initialization Mode and the exchange at ``t0``."""

    @abstractmethod
    def do_step(self, step: int) -> None:
        """Advance from macro step ``step`` to ``step + 1``."""

    @abstractmethod
    def reader(self, variables: Sequence[tuple[str, VariableInfo]]) -> Callable[[], list[Any]]:
        """A function returning the values of ``variables`` (component, variable) at the communication point
        the run is at, in that order."""

    @abstractmethod
    def order(self) -> list[str]:
        """The components in the order they step (``summary["order"]``)."""

    @abstractmethod
    def delay_table(self) -> list[dict[str, Any]]:
        """Per connection, how late its value arrives (``summary["delays"]``, master/README.md)."""

    @abstractmethod
    def report(self) -> dict[str, Any]:
        """What the run's summary says of the algorithm at the end: ``algebraic_loops``, ``retried_steps``,
        ``exchange`` (how the step loop exchanged values)."""

    def warnings(self) -> list[str]:
        """What the user should know of the plan before the first step (after :meth:`setup`)."""
        return []


def make_algorithm(name: str, system: System, feedthrough: str = "resolve") -> Algorithm:
    """The algorithm called ``name`` (:data:`~master.options.ALGORITHMS`) for ``system``; ``feedthrough`` is
    ``resolve`` or ``delay`` (module docstring)."""
    check_choice("algorithm", name, ALGORITHMS)
    check_choice("feedthrough", feedthrough, FEEDTHROUGH)
    return _ALGORITHMS[name](system, feedthrough)


# ----------------------------------------------------------------------------
# the fixed-step algorithms
# ----------------------------------------------------------------------------


class FixedStepAlgorithm(Algorithm):
    """Stepping on the base tick grid with consistent communication points; :class:`GaussSeidel` and
    :class:`Jacobi` say which values a component's inputs hold during its step.

    Time is never stored here: every method that can fail takes the base tick ``m`` it works at
    (``t_m = system.time_at(m)``), so an error names the time of the values concerned.
    """

    #: inputs fed by a same-rate component earlier in the order take its end-of-step value (Gauss-Seidel)
    look_ahead: ClassVar[bool] = False
    #: step with the compiled schedule (master.schedule) where the system allows it; False: the generic exchange
    compiled: ClassVar[bool] = True
    #: run the compiled schedule's ticks in C (master.native_schedule) where it can; False: in Python
    native: ClassVar[bool] = True

    @staticmethod
    def same_rate_delay(src: str, dst: str, pos: Mapping[str, int]) -> tuple[int, str]:
        """(receiver steps late, why) of a link ``src -> dst`` between components of one step size; ``pos``:
        each component's place in the stepping order."""
        raise NotImplementedError

    def __init__(self, system: System, feedthrough: str = "resolve"):
        self.system = system
        self.feedthrough = feedthrough
        self.h = system.base_step
        self.D = system.macro_decimation
        self.rts: dict[str, Runtime] = {}
        self.stepping: list[Runtime] = []
        self.plans: dict[str, list[_Stage]] = {}
        self.loops: dict[str, list[_Loop]] = {mode: [] for mode in MODES}
        self.ins: list[_In] = []
        self.outs: list[_Out] = []
        self.mode = "init"
        #: per component, how many discarded steps were completed in smaller pieces
        self.retried_steps: dict[str, int] = {}
        self.ended = None
        #: the compiled step ticks (None: the generic exchange steps; ``why_generic`` says why)
        self.schedule: CompiledSchedule | None = None
        self.why_generic: str | None = "not set up (the run ended before its first step)"
        #: why the compiled schedule runs in Python, not in C (None: in C, or no compiled schedule)
        self.why_python: str | None = None

    # -- the exchange plan ----------------------------------------------------

    def setup(self, instances: Mapping[str, FmuInstance]) -> None:
        """The variable graph, the exchange plan of each mode and the stepping order."""
        for name, comp in self.system.components.items():
            self.rts[name] = Runtime(comp, instances[name])
        self._link_connections()
        self._link_feedthrough()
        for mode in MODES:
            self.plans[mode] = self._plan(mode)
        self.stepping = self._stepping_order()
        if self.look_ahead:
            self._link_lookahead()
        self.why_generic = why_not_compiled(self) if self.compiled else "the compiled schedule is switched off"
        if self.why_generic is None:
            self.why_python = why_not_native(self) if self.native else "the C step loop is switched off"
            self.schedule = CompiledSchedule(self) if self.why_python else NativeSchedule(self)

    def _out_node(self, rt: Runtime, var: VariableInfo) -> _Out:
        o = rt.outs.get(var.name)
        if o is None:
            o = rt.outs[var.name] = _Out(rt, var)
            self.outs.append(o)
        return o

    def _link_connections(self) -> None:
        """One input node per connection, fed by its source's output node; recorded outputs are nodes too."""
        for c in self.system.connections:
            src, dst = self.rts[c.src], self.rts[c.dst]
            o = self._out_node(src, c.src_var)
            period = math.lcm(src.d, dst.d)
            i = _In(dst, c.dst_var, o, c, period)
            dst.ins[c.dst_var.name] = i
            self.ins.append(i)
            o.consumers.append(i)
            if period not in o.periods:
                o.periods.append(period)
        for cname, var in self.system.record:
            if var.causality == "output":
                self._out_node(self.rts[cname], var).recorded = True

    def _link_feedthrough(self) -> None:
        """Input -> output edges inside each FMU where ModelStructure declares a direct dependency
        (while stepping only with ``resolve``: ``delay`` reads outputs after doStep alone)."""
        modes = MODES if self.feedthrough == "resolve" else ("init",)
        for rt in self.rts.values():
            model = rt.comp.model
            for o in rt.outs.values():
                for mode in modes:
                    for dep in model.depends_on(o.var.name, mode):
                        i = rt.ins.get(dep)
                        if i is not None:
                            i.dependents[mode].append(o)
                            if mode == "step":
                                o.dep_in_step.append(i)

    def _plan(self, mode: str) -> list[_Stage]:
        """The stages of the exchange in topological order; outputs nothing reads (recorded only) of components
        with direct feedthrough are read in a last stage, after every input is set: the block then computes its
        outputs once per communication point (a state-only output read first would have it compute them once
        more after its inputs change).  See :meth:`_read_late`."""
        nodes: list[Any] = list(self.outs) + list(self.ins)
        succ: dict[Any, list[Any]] = {}
        for o in self.outs:
            succ[o] = list(o.consumers)
        for i in self.ins:
            succ[i] = list(i.dependents[mode])
        stages: dict[int, _Stage] = {}
        for level, members, cyc in condensation_levels(nodes, succ):
            st = stages.setdefault(level, _Stage())
            if cyc:
                ins = [x for x in members if isinstance(x, _In)]
                outs = [x for x in members if isinstance(x, _Out)]
                loop = _Loop(ins, outs, _groups(ins), _groups(outs))
                st.loops.append(loop)
                self.loops[mode].append(loop)
            else:
                (x,) = members
                (st.set_groups if isinstance(x, _In) else st.get_groups).append(x)
        plan, late = [], []
        for level in sorted(stages):
            st = stages[level]
            late += [o for o in st.get_groups if self._read_late(o, mode)]
            st.set_groups = _groups(st.set_groups)
            st.get_groups = _groups([o for o in st.get_groups if not self._read_late(o, mode)])
            plan.append(st)
        if late:
            plan.append(_Stage(get_groups=_groups(late)))
        return plan

    @staticmethod
    def _read_late(o: _Out, mode: str) -> bool:
        """Whether output ``o`` is read in the exchange's last stage: nothing reads it (recorded only) and some
        output of its component depends directly on a connected input (so the component computes its outputs
        again once that input is set; a component without feedthrough is read once, early, whole)."""
        return not o.consumers and any(i.dependents[mode] for i in o.rt.ins.values())

    def _stepping_order(self) -> list[Runtime]:
        """Gauss-Seidel order (same-rate edges only; see the module docstring); Jacobi steps in it too."""
        edges = [(c.src, c.dst) for c in self.system.connections if self.rts[c.src].d == self.rts[c.dst].d]

        def breaks_loop(name: str, remaining: set[str]) -> bool:
            rt = self.rts[name]
            for o in rt.outs.values():
                for i in o.consumers:
                    if i.rt.name in remaining and i.rt.name != name and o.dep_in_step:
                        return False
            return True

        return [self.rts[n] for n in gauss_seidel_order(list(self.rts), edges, breaks_loop)]

    def _link_lookahead(self) -> None:
        """Inputs fed by a same-rate component earlier in the order take its end-of-step value."""
        pos = {rt.name: k for k, rt in enumerate(self.stepping)}
        for i in self.ins:
            src = i.source.rt
            if src.d == i.rt.d and src is not i.rt and pos[src.name] < pos[i.rt.name]:
                i.rt.lookahead_in.append(i)
                if i.source not in src.lookahead_out:
                    src.lookahead_out.append(i.source)
        for rt in self.rts.values():
            rt.la_in_groups = _groups(rt.lookahead_in)
            rt.la_out_groups = _groups(rt.lookahead_out)

    def warnings(self) -> list[str]:
        """One message per algebraic loop while stepping (solved by iteration; how to remove a spurious one)."""
        texts = []
        for lp in self.loops["step"]:
            undeclared = [o.key for o in lp.outputs if o.rt.comp.model.deps_step.get(o.var.name) is None]
            text = f"algebraic loop through {', '.join(lp.names)}: solved by fixed-point iteration at every step"
            if undeclared:
                text += (f"; outputs {undeclared} declare no ModelStructure dependencies, which FMI 2.0 reads as "
                         "'depends on all inputs' -- if they have no direct feedthrough, declare dependencies=\"\" "
                         "(e.g. fmus.model_description.patch_model_description for pythonfmu builds) to remove the loop")
            texts.append(text)
        if self.schedule is not None and self.why_python and self.native and native_unavailable():
            texts.append(f"the step loop runs in Python, not in C (slower, same values): {self.why_python}")
        return texts

    # -- what the run reports -------------------------------------------------

    def order(self) -> list[str]:
        return [rt.name for rt in self.stepping]

    def delay_table(self) -> list[dict[str, Any]]:
        return delay_table(self.system, self.name, self.order(), self.feedthrough)

    def report(self) -> dict[str, Any]:
        return dict(
            algebraic_loops=[
                {"mode": mode, "variables": lp.names, "solves": lp.solves, "max_iterations": lp.max_iterations}
                for mode in MODES for lp in self.loops[mode]],
            retried_steps=dict(self.retried_steps),
            exchange=self._exchange(),
        )

    def _exchange(self) -> str:
        """How the step loop exchanged values (the summary's ``exchange``)."""
        if self.schedule is None:
            return f"generic: {self.why_generic}"
        return "compiled, in C" if self.why_python is None else f"compiled, in Python: {self.why_python}"

    def reader(self, variables: Sequence[tuple[str, VariableInfo]]) -> Callable[[], list[Any]]:
        """See :meth:`Algorithm.reader`: the connected outputs and inputs are the values the exchange already
        holds (no FMI call); parameters, locals and unconnected inputs are read with one call per component and
        type every time the function is called."""
        nodes = [self.rts[c].outs.get(v.name) or self.rts[c].ins.get(v.name) for c, v in variables]
        if self.schedule is not None and nodes and None not in nodes:  # the recorder's case: outputs only
            return self.schedule.reader(nodes)
        getters: list[Callable[[], Any]] = []
        fetched: list[Any] = []
        by: dict[tuple[str, str], list[tuple[VariableInfo, int]]] = {}
        for cname, var in variables:
            rt = self.rts[cname]
            node = rt.outs.get(var.name) or rt.ins.get(var.name)
            if node is not None and self.schedule is not None:
                getters.append(self.schedule.value_of(node))
            elif node is not None:
                getters.append(lambda node=node: node.value)
            else:
                slot = len(fetched)
                fetched.append(None)
                by.setdefault((cname, var.type), []).append((var, slot))
                getters.append(lambda slot=slot: fetched[slot])
        batches = [(self.rts[c].inst, self.rts[c].inst.batch(t, [v.vr for v, _ in items]), [s for _, s in items])
                   for (c, t), items in by.items()]

        def read() -> list[Any]:
            for inst, batch, slots in batches:
                for slot, value in zip(slots, inst.get_batch(batch)):
                    fetched[slot] = value
            return [g() for g in getters]

        return read

    # -- value transfer -------------------------------------------------------

    def _check_value(self, o: _Out, v: Any, m: int) -> None:
        if o.is_real and not math.isfinite(v):
            t = self.system.time_at(m)
            raise MasterError(
                f"component {o.rt.name!r} ({o.rt.comp.model.path.name}): output {o.var.name!r} is {v!r} "
                f"at t={format_time(t)}",
                component=o.rt.name,
                call="check",
                time=t,
                variable=o.var.name,
                fmu_messages=o.rt.inst.recent_messages(),
            )

    def _read(self, g: _Group, positions: list[int] | None, m: int) -> None:
        """Read outputs whose values are those at tick ``m``."""
        vals = g.rt.inst.get_batch(g.batch, positions)
        nodes = g.nodes
        idx = range(g.n) if positions is None else positions
        for v, p in zip(vals, idx):
            o = nodes[p]
            self._check_value(o, v, m)
            o.value = v
            o.stale = False

    def _set_inputs(self, groups: list[_Group], m: int, force: bool = False) -> None:
        mode = self.mode
        for g in groups:
            if g.rt.ended:  # FMI 2.0: after fmi2Terminated only values may be read
                continue
            positions: list[int] = []
            values: list[Any] = []
            for p, i in enumerate(g.nodes):
                if m % i.period:
                    continue
                v = i.source_value()
                if i.has_value and v == i.value and not force:
                    continue
                i.value = v
                i.has_value = True
                positions.append(p)
                values.append(v)
                for o in i.dependents[mode]:
                    o.stale = True
            if positions:
                g.rt.inst.set_batch(g.batch, values, None if len(positions) == g.n else positions)

    def _get_outputs(self, groups: list[_Group], m: int, boundary: bool) -> None:
        for g in groups:
            positions = [p for p, o in enumerate(g.nodes) if o.stale and o.needed(m, boundary)]
            if positions:
                self._read(g, None if len(positions) == g.n else positions, m)

    def _solve_loop(self, loop: _Loop, m: int) -> None:
        for g in loop.out_groups:  # start from the current outputs
            positions = [p for p, o in enumerate(g.nodes) if o.stale]
            if positions:
                self._read(g, None if len(positions) == g.n else positions, m)
        last_res = math.inf
        for it in range(1, LOOP_MAX_ITER + 1):
            old = [o.value for o in loop.outputs]
            self._set_inputs(loop.in_groups, m)
            for g in loop.out_groups:
                self._read(g, None, m)
            converged = True
            worst = 0.0
            for o, prev in zip(loop.outputs, old):
                if o.is_real:
                    d = abs(o.value - prev)
                    if d > LOOP_ATOL + LOOP_RTOL * abs(o.value):
                        converged = False
                    worst = max(worst, d)
                elif o.value != prev:
                    converged = False
                    worst = math.inf
            last_res = worst
            if converged:
                loop.solves += 1
                loop.max_iterations = max(loop.max_iterations, it)
                return
        t = self.system.time_at(m)
        raise MasterError(
            f"algebraic loop did not converge at t={format_time(t)} after {LOOP_MAX_ITER} fixed-point iterations "
            f"(last change {last_res:.3g}, tolerance {LOOP_ATOL:g} + {LOOP_RTOL:g}*|y|); "
            f"loop variables: {', '.join(loop.names)}",
            component=loop.outputs[0].rt.name if loop.outputs else "",
            call="algebraic loop",
            time=t,
        )

    def exchange(self, m: int, boundary: bool) -> None:
        """Make values consistent at tick ``m`` (see module docstring)."""
        for st in self.plans[self.mode]:
            if st.set_groups:
                self._set_inputs(st.set_groups, m)
            if st.get_groups:
                self._get_outputs(st.get_groups, m, boundary)
            for loop in st.loops:
                self._solve_loop(loop, m)

    # -- initialization and stepping ---------------------------------------------

    def initialize(self) -> None:
        """Initialization Mode with a consistent exchange at t0, then again after leaving it."""
        self.mode = "init"
        for rt in self.rts.values():
            rt.inst.enter_initialization_mode()
        self.exchange(0, True)
        for rt in self.rts.values():
            rt.inst.exit_initialization_mode()
        self.mode = "step"
        for o in self.outs:
            o.stale = True
        self.exchange(0, True)
        if self.schedule is not None:
            self.schedule.load()

    def do_step(self, step: int) -> None:
        """The ``D`` base ticks of macro step ``step``."""
        base = step * self.D
        if self.schedule is not None:
            self.schedule.run(base, base + self.D)
            return
        for s in range(self.D):
            self.step_tick(base + s)

    def step_tick(self, m: int) -> None:
        """All due components step from ``t_m``; then the exchange at ``t_{m+1}``."""
        if self.schedule is not None:
            self.schedule.tick(m)
            return
        for rt in self.stepping:
            if m % rt.d:
                continue
            if rt.la_in_groups:
                self._set_inputs(rt.la_in_groups, m)
            self._step_component(rt, m)
            for g in rt.la_out_groups:
                self._read(g, None, m + rt.d)  # these values are at the end of rt's step
        self.exchange(m + 1, (m + 1) % self.D == 0)

    def _step_component(self, rt: Runtime, m: int) -> None:
        """One ``fmi2DoStep`` of ``rt`` from ``t_m`` to ``t_{m+d}``: the one place where a step's FMI status
        becomes an outcome (fmi2Error/fmi2Fatal already raised :class:`MasterError` in
        :meth:`FmuInstance.do_step`; fmi2Discard is handled by :meth:`_after_discard`).  A model that ended
        at the end of a step that ends a macro step keeps that step (``ended``); ending anywhere else raises."""
        if not rt.inst.do_step(self.system.time_at(m), rt.d * self.h):
            self._discarded(rt, m)
        for o in rt.outs.values():
            o.stale = True

    def _discarded(self, rt: Runtime, m: int) -> None:
        """``rt``'s step from ``t_m`` returned fmi2Discard: retried, kept (the model ended at the end of a macro
        step) or raised (both paths, the generic and the compiled, come here)."""
        t, t_end = self.system.time_at(m), self.system.time_at(m + rt.d)
        ended = self._after_discard(rt, t, t_end, 0)
        if ended is not None:
            at_end = abs(ended.time - t_end) <= GRID_RTOL * rt.d * self.h
            if not (at_end and (m + rt.d) % self.D == 0):
                raise ended
            self.ended, rt.ended = ended, True

    def _after_discard(self, rt: Runtime, t: float, t_end: float, halvings: int) -> FmuTerminated | None:
        """fmi2Discard from ``fmi2DoStep(t, t_end - t)``: the FMU ended (the :class:`FmuTerminated` is returned:
        the caller decides whether the step's end is kept), or the rest of the step is retried in two halves
        from ``fmi2LastSuccessfulTime`` with the inputs held (so the step still ends at ``t_end`` with what the
        other components see unchanged), at most :data:`MAX_STEP_HALVINGS` times deep; else
        :class:`StepDiscarded`."""
        inst = rt.inst
        where = f"component {rt.name!r} ({rt.comp.model.path.name})"
        messages = inst.recent_messages()
        if inst.terminated():
            t_stop = inst.last_successful_time()
            t_stop = t if t_stop is None else t_stop
            return FmuTerminated(f"{where} ended the simulation at t={format_time(t_stop)} (fmi2DoStep from "
                                 f"t={format_time(t)} returned fmi2Discard, fmi2Terminated = true)",
                                 component=rt.name, call="fmi2DoStep", time=t_stop, status="fmi2Discard",
                                 fmu_messages=messages)
        t_ok = inst.last_successful_time() if rt.comp.model.can_variable_step else None
        why = self._why_no_retry(rt, t, t_end, t_ok, halvings)
        if why:
            raise StepDiscarded(f"{where}: fmi2DoStep returned fmi2Discard at t={format_time(t)} "
                                f"(step {format_time(t_end - t)}); not retried: {why}",
                                component=rt.name, call="fmi2DoStep", time=t, status="fmi2Discard",
                                fmu_messages=messages)
        self.retried_steps[rt.name] = self.retried_steps.get(rt.name, 0) + 1
        t_mid = t_ok + 0.5 * (t_end - t_ok)
        for a, b in ((t_ok, t_mid), (t_mid, t_end)):
            if not inst.do_step(a, b - a):
                ended = self._after_discard(rt, a, b, halvings + 1)
                if ended is not None:
                    return ended
        return None

    @staticmethod
    def _why_no_retry(rt: Runtime, t: float, t_end: float, t_ok: float | None, halvings: int) -> str:
        if not rt.comp.model.can_variable_step:
            return "the FMU does not declare canHandleVariableCommunicationStepSize"
        if t_ok is None:
            return "the FMU does not report fmi2LastSuccessfulTime"
        if not t <= t_ok < t_end:
            return f"its fmi2LastSuccessfulTime {format_time(t_ok)} is not within the step"
        if halvings >= MAX_STEP_HALVINGS:
            return f"still discarding after {MAX_STEP_HALVINGS} halvings"
        return ""




class GaussSeidel(FixedStepAlgorithm):
    """Components step one after the other; an input fed by a same-rate component earlier in the order
    takes that component's end-of-step value (0 steps late), the others its start-of-step value."""

    name = "gauss-seidel"
    look_ahead = True

    @staticmethod
    def same_rate_delay(src: str, dst: str, pos: Mapping[str, int]) -> tuple[int, str]:
        if src != dst and pos[src] < pos[dst]:
            return 0, f"gauss-seidel: {src} steps before {dst}, which reads its end-of-step value"
        return 1, f"gauss-seidel: {src} steps after {dst} (feedback), start-of-step value"


class Jacobi(FixedStepAlgorithm):
    """Every component steps from the values at the start of the step (1 step late on every link)."""

    name = "jacobi"

    @staticmethod
    def same_rate_delay(src: str, dst: str, pos: Mapping[str, int]) -> tuple[int, str]:
        return 1, "jacobi: every component reads values from the start of the step"


#: the algorithms by the name users choose them with (the same names, in the same order, as ALGORITHMS)
_ALGORITHMS: dict[str, type[FixedStepAlgorithm]] = {cls.name: cls for cls in (GaussSeidel, Jacobi)}
assert tuple(_ALGORITHMS) == ALGORITHMS


def delay_table(system: System, algorithm: str, order: Sequence[str],
                feedthrough: str = "resolve") -> list[dict[str, Any]]:
    """Per connection: how many receiver steps the value lags during a step, and whether its source output,
    having direct feedthrough, is read after doStep only (``feedthrough="delay"``; see module docstring)."""
    rows = _step_delays(system, _ALGORITHMS[algorithm], order)
    for c, row in zip(system.connections, rows):
        delayed = feedthrough == "delay" and bool(system.components[c.src].model.depends_on(c.src_var.name, "step"))
        row["feedthrough_delayed"] = delayed
        if delayed:
            row["why"] += (f"; feedthrough delay: {c.src}.{c.src_var.name} depends directly on inputs and is read "
                           "after doStep only, computed from the inputs of the step before")
    return rows


def _step_delays(system: System, algorithm: type[FixedStepAlgorithm], order: Sequence[str]) -> list[dict[str, Any]]:
    pos = {n: k for k, n in enumerate(order)}
    h = system.base_step
    out = []
    for c in system.connections:
        ds, dd = system.components[c.src].decimation, system.components[c.dst].decimation
        if ds != dd:
            period = math.lcm(ds, dd) * h
            out.append({"connection": c.label, "delay_steps": 1, "held_for_s": period,
                        "why": f"different step sizes ({ds * h:g} s -> {dd * h:g} s): exchanged every {period:g} s, held in between"})
        else:
            steps, why = algorithm.same_rate_delay(c.src, c.dst, pos)
            out.append({"connection": c.label, "delay_steps": steps, "held_for_s": dd * h, "why": why})
    return out
