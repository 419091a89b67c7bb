"""The co-simulation master: initialization, stepping, recording.

Entry point: :func:`run_system`.  Everything below is generic FMI 2.0
co-simulation; nothing here knows what the FMUs model.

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

Multi-rate: connections between components with different steps are
exchanged only at their common communication points, multiples of
``lcm(d_i, d_j)*h``: a fast component (e.g. plant and contact model at 1 ms)
exchanges with its fast partners every sub-step and holds the slow
components' outputs (e.g. a 9 ms controller) constant between their steps;
the slow component sees the fast ones' outputs at its own step boundaries.

Recording and results
---------------------
``results.csv``: header ``time,comp.var,...`` (csv-module quoting: names are
quoted only when needed), one row per macro step including ``t0``, comma
separated, floats with full precision (``repr``), Booleans as 1/0.  Each row is
flushed when written, so a failing FMU or Ctrl-C leaves a valid CSV up to the
last completed macro step.  ``summary.json`` (written atomically: temp file +
``os.replace``) holds the master's figures; see :func:`run_system`.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import shutil
import sys
import tempfile
import time as _time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from .errors import MasterError, SystemCheckError
from .fmu import FmuInstance, VariableInfo
from .fmu_cache import current_cache
from .graph import condensation_levels, gauss_seidel_order
from .ssp import SystemSpec, read_ssp
from .system import Component, Connection, System, load_system

__all__ = ["run_system", "RunResult", "delay_table", "LOOP_RTOL", "LOOP_ATOL", "LOOP_MAX_ITER", "ALGORITHMS"]

LOOP_RTOL = 1e-9
LOOP_ATOL = 1e-12
LOOP_MAX_ITER = 100
ALGORITHMS = ("gauss-seidel", "jacobi")


# ----------------------------------------------------------------------------
# result container
# ----------------------------------------------------------------------------


@dataclass
class RunResult:
    """What :func:`run_system` returns (also attached as ``.result`` to the
    ``MasterError``/``KeyboardInterrupt`` it raises).

    ``summary``: the dict written to ``summary.json`` -- add keys and call
    :meth:`write_summary` to store them.  ``columns``: ``{"time": array, "comp.var":
    array, ...}`` with one entry per macro step (float64 for Real, int64 for
    Integer, bool for Boolean, object for String).
    """

    summary: dict[str, Any]
    columns: dict[str, np.ndarray]
    out_dir: Path | None

    @property
    def time(self) -> np.ndarray:
        return self.columns["time"]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def to_structured(self) -> np.ndarray:
        """The columns as a numpy structured array (field names ``comp.var``)."""
        names = list(self.columns)
        arr = np.empty(len(self.time), dtype=[(n, self.columns[n].dtype) for n in names])
        for n in names:
            arr[n] = self.columns[n]
        return arr

    def write_summary(self) -> Path:
        """(Re)write ``summary.json`` atomically with the current ``summary``."""
        if self.out_dir is None:
            raise ValueError("run had no out_dir")
        return write_json_atomic(self.out_dir / "summary.json", self.summary)


def write_json_atomic(path: Path, data: Mapping[str, Any]) -> Path:
    """Write JSON to ``path`` via a temp file in the same folder and ``os.replace``."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=str(path.parent))
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(_finite(data), f, indent=2, default=_json_default, allow_nan=False)
            f.write("\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def _finite(o: Any) -> Any:
    """NaN/Inf are not JSON: write them as null."""
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: _finite(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite(v) for v in o]
    return o


def _json_default(o: Any) -> Any:
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (Path, set)):
        return str(o) if isinstance(o, Path) else sorted(o)
    raise TypeError(f"{type(o).__name__} is not JSON serializable")


# ----------------------------------------------------------------------------
# runtime graph
# ----------------------------------------------------------------------------


class _Out:
    __slots__ = ("rt", "var", "value", "stale", "consumers", "periods", "recorded", "is_real", "key", "dep_in_step")

    def __init__(self, rt: "_Runtime", var: VariableInfo):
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

    def __init__(self, rt: "_Runtime", var: VariableInfo, source: _Out, conn: Connection, period: int):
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


class _Runtime:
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


class _Group:
    """Nodes of one component and one type handled by one FMI call."""

    __slots__ = ("rt", "type", "nodes", "batch", "n")

    def __init__(self, rt: _Runtime, type_: str, nodes: list):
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
# the master
# ----------------------------------------------------------------------------


class _Master:
    def __init__(self, system: System, algorithm: str):
        self.system = system
        self.algorithm = algorithm
        self.h = system.base_step
        self.D = system.macro_decimation
        self.rts: dict[str, _Runtime] = {}
        self.order: list[_Runtime] = []
        self.plans: dict[str, list[_Stage]] = {}
        self.loops: dict[str, list[_Loop]] = {"init": [], "step": []}
        self.ins: list[_In] = []
        self.outs: list[_Out] = []
        self.tick = 0
        self.mode = "init"

    # -- construction ---------------------------------------------------------

    def build(self, instances: dict[str, FmuInstance]) -> None:
        sysm = self.system
        for name, comp in sysm.components.items():
            self.rts[name] = _Runtime(comp, instances[name])

        def out_node(rt: _Runtime, var: VariableInfo) -> _Out:
            o = rt.outs.get(var.name)
            if o is None:
                o = rt.outs[var.name] = _Out(rt, var)
                self.outs.append(o)
            return o

        for c in sysm.connections:
            src, dst = self.rts[c.src], self.rts[c.dst]
            o = out_node(src, c.src_var)
            period = math.lcm(src.d, dst.d)
            i = _In(dst, c.dst_var, o, c, period)
            dst.ins[c.dst_var.name] = i
            self.ins.append(i)
            o.consumers.append(i)
            if period not in o.periods:
                o.periods.append(period)
        for cname, var in sysm.record:
            if var.causality == "output":
                out_node(self.rts[cname], var).recorded = True

        for rt in self.rts.values():
            model = rt.comp.model
            for o in rt.outs.values():
                for mode in ("init", "step"):
                    for dep in model.depends_on(o.var.name, mode):
                        i = rt.ins.get(dep)
                        if i is not None:
                            i.dependents[mode].append(o)
                            if mode == "step":
                                o.dep_in_step.append(i)

        for mode in ("init", "step"):
            self.plans[mode] = self._plan(mode)

        # Gauss-Seidel order (same-rate edges only) and lookahead links
        names = list(self.rts)
        edges = [(c.src, c.dst) for c in sysm.connections if self.rts[c.src].d == self.rts[c.dst].d]

        def breaks_loop(name: str, remaining: set[str]) -> bool:
            rt = self.rts[name]
            for o in rt.outs.values():
                for i in o.consumers:
                    if i.rt.name in remaining and i.rt.name != name and o.dep_in_step:
                        return False
            return True

        self.order = [self.rts[n] for n in gauss_seidel_order(names, edges, breaks_loop)]
        if self.algorithm == "gauss-seidel":
            pos = {rt.name: k for k, rt in enumerate(self.order)}
            for i in self.ins:
                src = i.source.rt
                if src.d == i.rt.d and src is not i.rt and pos[src.name] < pos[i.rt.name]:
                    i.rt.lookahead_in.append(i)
                    if i.source not in src.lookahead_out:
                        src.lookahead_out.append(i.source)
            for rt in self.rts.values():
                rt.la_in_groups = _groups(rt.lookahead_in)
                rt.la_out_groups = _groups(rt.lookahead_out)

    def _plan(self, mode: str) -> list[_Stage]:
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
        plan = []
        for level in sorted(stages):
            st = stages[level]
            st.set_groups = _groups(st.set_groups)
            st.get_groups = _groups(st.get_groups)
            plan.append(st)
        return plan

    # -- value transfer -------------------------------------------------------

    def _now(self) -> float:
        return self.system.time_at(self.tick)

    def _check_value(self, o: _Out, v: Any) -> None:
        if o.is_real and not math.isfinite(v):
            t = self._now()
            raise MasterError(
                f"component {o.rt.name!r} ({o.rt.comp.model.path.name}): output {o.var.name!r} is {v!r} "
                f"at t={t:.9g} s",
                component=o.rt.name,
                call="check",
                time=t,
                variable=o.var.name,
                fmu_messages=list(o.rt.inst.messages)[-20:],
            )

    def _read(self, g: _Group, positions: list[int] | None) -> None:
        vals = g.rt.inst.get_batch(g.batch, positions)
        nodes = g.nodes
        idx = range(g.n) if positions is None else positions
        for v, p in zip(vals, idx):
            o = nodes[p]
            self._check_value(o, v)
            o.value = v
            o.stale = False

    def _set_inputs(self, groups: list[_Group], m: int, force: bool = False) -> None:
        mode = self.mode
        for g in groups:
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
                self._read(g, None if len(positions) == g.n else positions)

    def _solve_loop(self, loop: _Loop, m: int) -> None:
        for g in loop.out_groups:  # start from the current outputs
            positions = [p for p, o in enumerate(g.nodes) if o.stale]
            if positions:
                self._read(g, None if len(positions) == g.n else positions)
        last_res = math.inf
        for it in range(1, LOOP_MAX_ITER + 1):
            old = [o.value for o in loop.outputs]
            self._set_inputs(loop.in_groups, m)
            for g in loop.out_groups:
                self._read(g, None)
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
        t = self._now()
        raise MasterError(
            f"algebraic loop did not converge at t={t:.9g} s after {LOOP_MAX_ITER} fixed-point iterations "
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

    # -- stepping -------------------------------------------------------------

    def step_tick(self, m: int) -> None:
        """All due components step from ``t_m``; then the exchange at ``t_{m+1}``."""
        self.tick = m
        t = self.system.time_at(m)
        gs = self.algorithm == "gauss-seidel"
        for rt in self.order:
            if m % rt.d:
                continue
            if gs and rt.la_in_groups:
                self._set_inputs(rt.la_in_groups, m)
            rt.inst.do_step(t, rt.d * self.h)
            for o in rt.outs.values():
                o.stale = True
            if gs and rt.la_out_groups:
                self.tick = m + rt.d  # these values are at the end of rt's step
                for g in rt.la_out_groups:
                    self._read(g, None)
                self.tick = m
        self.tick = m + 1
        self.exchange(m + 1, (m + 1) % self.D == 0)


def delay_table(system: System, algorithm: str, order: Sequence[str]) -> list[dict[str, Any]]:
    """Per connection: how many receiver steps the value lags during a step (see module docstring)."""
    pos = {n: k for k, n in enumerate(order)}
    h = system.base_step
    out = []
    for c in system.connections:
        ds, dd = system.components[c.src].decimation, system.components[c.dst].decimation
        if ds != dd:
            period = math.lcm(ds, dd) * h
            out.append({"connection": c.label, "delay_steps": 1, "held_for_s": period,
                        "why": f"different step sizes ({ds * h:g} s -> {dd * h:g} s): exchanged every {period:g} s, held in between"})
        elif algorithm == "gauss-seidel" and c.src != c.dst and pos[c.src] < pos[c.dst]:
            out.append({"connection": c.label, "delay_steps": 0, "held_for_s": dd * h,
                        "why": f"gauss-seidel: {c.src} steps before {c.dst}, which reads its end-of-step value"})
        else:
            why = ("jacobi: every component reads values from the start of the step" if algorithm == "jacobi"
                   else f"gauss-seidel: {c.src} steps after {c.dst} (feedback), start-of-step value")
            out.append({"connection": c.label, "delay_steps": 1, "held_for_s": dd * h, "why": why})
    return out


# ----------------------------------------------------------------------------
# recording
# ----------------------------------------------------------------------------


class _Recorder:
    """Collects one row per macro step into preallocated arrays and ``results.csv``."""

    _DTYPES = {"Real": np.float64, "Integer": np.int64, "Boolean": np.bool_, "String": object}

    def __init__(self, master: _Master, out_dir: Path | None, n_rows: int):
        self.names: list[str] = ["time"]
        self.types: list[str] = ["Real"]
        self.getters: list[Callable[[], Any]] = []
        self._extra_values: list[Any] = []
        extra_slots: list[tuple[_Runtime, VariableInfo, int]] = []
        for cname, var in master.system.record:
            rt = master.rts[cname]
            self.names.append(f"{cname}.{var.name}")
            self.types.append(var.type)
            if var.name in rt.outs:
                self.getters.append(lambda o=rt.outs[var.name]: o.value)
            elif var.name in rt.ins:
                self.getters.append(lambda i=rt.ins[var.name]: i.value)
            else:  # parameters, locals, unconnected inputs: read at every row
                slot = len(self._extra_values)
                self._extra_values.append(None)
                extra_slots.append((rt, var, slot))
                self.getters.append(lambda slot=slot: self._extra_values[slot])
        by: dict[tuple[int, str], list[tuple[_Runtime, VariableInfo, int]]] = {}
        for rt, var, slot in extra_slots:
            by.setdefault((id(rt), var.type), []).append((rt, var, slot))
        self._extra = []
        for items in by.values():
            rt = items[0][0]
            batch = rt.inst.batch(items[0][1].type, [v.vr for _, v, _ in items])
            self._extra.append((rt, batch, [s for _, _, s in items]))
        self.data = [np.empty(n_rows, dtype=self._DTYPES[t]) for t in self.types]
        self.count = 0
        self.file: io.TextIOBase | None = None
        self.writer = None
        if out_dir is not None:
            self.file = open(out_dir / "results.csv", "w", newline="", encoding="utf-8")
            self.writer = csv.writer(self.file, lineterminator="\n")
            self.writer.writerow(self.names)
            self.file.flush()

    def record(self, t: float) -> None:
        for rt, batch, slots in self._extra:
            for s, v in zip(slots, rt.inst.get_batch(batch)):
                self._extra_values[s] = v
        row = [t] + [g() for g in self.getters]
        k = self.count
        for col, v in zip(self.data, row):
            col[k] = v
        self.count = k + 1
        if self.writer is not None:
            self.writer.writerow([_csv_cell(v) for v in row])
            self.file.flush()  # a crash or Ctrl-C leaves complete rows only

    def close(self) -> None:
        if self.file is not None:
            self.file.flush()
            self.file.close()
            self.file = None

    def columns(self) -> dict[str, np.ndarray]:
        return {name: col[: self.count].copy() for name, col in zip(self.names, self.data)}


def _csv_cell(v: Any) -> Any:
    if isinstance(v, bool):
        return 1 if v else 0
    if isinstance(v, float):
        return repr(v)
    return v


# ----------------------------------------------------------------------------
# entry point
# ----------------------------------------------------------------------------


def _make_progress(progress: Any, n_steps: int, label: str) -> tuple[Callable[[int, float], None], Callable[[], None]]:
    if callable(progress) and not isinstance(progress, bool):
        return (lambda k, t: progress(k, n_steps, t)), (lambda: None)
    show = sys.stderr.isatty() if progress is None else bool(progress)
    if not show:
        return (lambda k, t: None), (lambda: None)
    from tqdm import tqdm

    bar = tqdm(total=n_steps, unit="step", desc=label, file=sys.stderr, dynamic_ncols=True, mininterval=0.25)
    return (lambda k, t: bar.update(1)), bar.close


def run_system(
    ssp_path: str | os.PathLike | SystemSpec,
    out_dir: str | os.PathLike | None,
    stop_time: float | None = None,
    step_size: float | None = None,
    algorithm: str | None = None,
    record: Sequence[str] | None = None,
    progress: bool | Callable[[int, int, float], None] | None = None,
    real_time: bool | float = False,
    parameter_overrides: Mapping[str, Any] | None = None,
) -> RunResult:
    """Co-simulate an SSP system and record the results.

    Parameters:
        ssp_path: ``.ssp`` archive, folder with ``SystemStructure.ssd``, ``.ssd``
            file, or a :class:`~master.ssp.SystemSpec`.
        out_dir: folder for ``results.csv`` and ``summary.json`` (created);
            ``None`` = keep results in memory only.
        stop_time: stop time in s (default: SSP ``DefaultExperiment/@stopTime``).
        step_size: base step in s (default: ``osp:FixedStepAlgorithm/@baseStepSize``).
        algorithm: ``"gauss-seidel"`` or ``"jacobi"``; ``None`` = the system's ``cf:Algorithm``
            annotation, else ``"gauss-seidel"``; see the delay table
            in this module's docstring.
        record: ``"component.variable"`` names or glob patterns; default all outputs.
        progress: ``None`` = tqdm bar with ETA on a terminal (``sys.stderr.isatty()``),
            quiet otherwise; ``True``/``False`` force it; a callable is called as
            ``progress(step, n_steps, t)`` after every macro step.
        real_time: ``True`` paces the run to the wall clock (1 s simulated per 1 s
            wall); a number is a speed factor (2.0 = twice as fast as real time).
            Macro steps that end after their wall-clock deadline are counted as
            overruns in the summary.
        parameter_overrides: ``{"component.variable": value}``, applied after the SSP
            parameter bindings.

    FMUs are unpacked into a temporary folder removed after the run, or taken from the
    :class:`~master.fmu_cache.ExtractedFmuCache` installed with ``master.fmu_cache.reusing``.

    Returns:
        :class:`RunResult` with ``summary`` (also in ``summary.json``) and ``columns``.
        Summary keys: ``algorithm``, ``status`` ("completed" | "failed" |
        "interrupted"), ``error``, ``steps`` (completed macro steps), ``steps_planned``,
        ``start_time``, ``stop_time``, ``step_size`` (macro step, s),
        ``base_step_size`` (s), ``simulated_time_s``, ``wall_time_s``,
        ``init_wall_time_s``, ``real_time_factor`` (= simulated / wall),
        ``fmu_calls`` (per component: doStep/get/set/other counts), ``components``,
        ``order``, ``delays``, ``algebraic_loops``, ``warnings``, ``real_time``,
        ``fmu_messages``, ``columns``.

    Raises:
        SystemCheckError: before time zero, listing all problems (``summary.json``
            with status "failed" is still written when ``out_dir`` is given).
        MasterError: an FMU call failed or an output became NaN/Inf; ``results.csv``
            keeps the completed rows, ``summary.json`` says "failed"; the partial
            :class:`RunResult` is attached as ``.result``.
        KeyboardInterrupt: re-raised after writing the files (status "interrupted"),
            with ``.result`` attached.
    """
    if algorithm is not None and algorithm not in ALGORITHMS:
        raise ValueError(f"algorithm must be one of {ALGORITHMS}, got {algorithm!r}")
    wall0 = _time.perf_counter()
    out = Path(out_dir) if out_dir is not None else None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    summary: dict[str, Any] = {
        "ssp": str(ssp_path) if not isinstance(ssp_path, SystemSpec) else None,
        "algorithm": algorithm,
        "status": "failed",
        "error": None,
    }

    spec: SystemSpec | None = None
    owns_spec = False
    try:
        if isinstance(ssp_path, SystemSpec):
            spec = ssp_path
        else:
            spec = read_ssp(ssp_path)
            owns_spec = True
        system = load_system(spec, stop_time=stop_time, step_size=step_size,
                             parameter_overrides=parameter_overrides, record=record)
        algorithm = algorithm or spec.algorithm or "gauss-seidel"
        summary["algorithm"] = algorithm
    except SystemCheckError as e:
        summary.update(error=str(e), problems=[str(p) for p in e.problems], warnings=e.warnings,
                       steps=0, wall_time_s=_time.perf_counter() - wall0)
        if out is not None:
            write_json_atomic(out / "summary.json", summary)
        if owns_spec and spec is not None:
            spec.cleanup()
        raise

    for w in system.warnings:
        warnings.warn(w, stacklevel=2)

    H = system.macro_step
    summary.update(
        system=spec.name,
        start_time=system.start_time,
        stop_time=system.stop_time,
        step_size=H,
        base_step_size=system.base_step,
        steps=0,
        steps_planned=system.n_steps,
        simulated_time_s=0.0,
        components={
            n: {"fmu": str(c.model.path), "step_size": c.decimation * system.base_step, "decimation": c.decimation,
                "defaulted_inputs": c.defaulted_inputs}
            for n, c in system.components.items()
        },
        warnings=system.warnings,
    )

    tmp_root = Path(tempfile.mkdtemp(prefix="coopfmu_run_"))
    instances: dict[str, FmuInstance] = {}
    recorder: _Recorder | None = None
    master = _Master(system, algorithm)
    steps_done = 0
    speed = 0.0 if real_time is False else (1.0 if real_time is True else float(real_time))
    rt_info = {"enabled": speed > 0, "speed": speed, "overruns": 0, "max_lag_s": 0.0}
    step_cb, close_progress = (lambda k, t: None), (lambda: None)
    result: RunResult | None = None
    init_wall = 0.0
    pending: BaseException | None = None
    try:
        import fmpy

        cache = current_cache()
        unzipped: dict[Path, str] = {}
        for k, (name, comp) in enumerate(system.components.items()):
            p = comp.model.path
            if p not in unzipped:
                d = tmp_root / f"fmu{len(unzipped)}"
                try:
                    unzipped[p] = cache.unzip_dir(p) if cache is not None else fmpy.extract(str(p), str(d))
                except Exception as e:
                    raise MasterError(f"component {name!r}: cannot extract {p}: {e}", component=name, call="extract") from e
            inst = FmuInstance(name, comp.model, unzipped[p])
            instances[name] = inst
            inst.instantiate()
            by_type: dict[str, list] = {}
            for sv in comp.start_values:
                by_type.setdefault(sv.var.type, []).append(sv)
            for typ, svs in by_type.items():
                inst.set_batch(inst.batch(typ, [s.var.vr for s in svs]), [s.value for s in svs])
            inst.setup_experiment(system.start_time, system.stop_time)

        master.build(instances)
        for lp in master.loops["step"]:
            undeclared = [o.key for o in lp.outputs if o.rt.comp.model.deps_step.get(o.var.name) is None]
            text = f"algebraic loop through {', '.join(lp.names)}: solved by fixed-point iteration at every step"
            if undeclared:
                text += (f"; outputs {undeclared} declare no ModelStructure dependencies, which FMI 2.0 reads as "
                         "'depends on all inputs' -- if they have no direct feedthrough, declare dependencies=\"\" "
                         "(master.fmu_xml.patch_model_description) to remove the loop")
            system.warnings.append(text)
            warnings.warn(text, stacklevel=2)
        summary["order"] = [rt.name for rt in master.order] if algorithm == "gauss-seidel" else list(master.rts)
        summary["delays"] = delay_table(system, algorithm, [rt.name for rt in master.order])

        # ---- initialization ----
        master.mode = "init"
        for rt in master.rts.values():
            rt.inst.enter_initialization_mode()
        master.exchange(0, True)
        for rt in master.rts.values():
            rt.inst.exit_initialization_mode()
        master.mode = "step"
        for o in master.outs:
            o.stale = True
        master.exchange(0, True)

        recorder = _Recorder(master, out, system.n_steps + 1)
        recorder.record(system.start_time)
        init_wall = _time.perf_counter() - wall0
        step_cb, close_progress = _make_progress(progress, system.n_steps, spec.name)

        # ---- stepping ----
        D = system.macro_decimation
        run_wall0 = _time.perf_counter()
        for k in range(system.n_steps):
            base = k * D
            for s in range(D):
                master.step_tick(base + s)
            t = system.time_at(base + D)
            recorder.record(t)
            steps_done = k + 1
            step_cb(steps_done, t)
            if speed > 0:
                deadline = run_wall0 + (t - system.start_time) / speed
                lag = _time.perf_counter() - deadline
                if lag > 0:
                    rt_info["overruns"] += 1
                    rt_info["max_lag_s"] = max(rt_info["max_lag_s"], lag)
                else:
                    _time.sleep(-lag)
        summary["status"] = "completed"
    except MasterError as e:
        summary["status"] = "failed"
        summary["error"] = str(e)
        pending = e
    except KeyboardInterrupt as e:
        summary["status"] = "interrupted"
        summary["error"] = "interrupted by the user (KeyboardInterrupt)"
        pending = e
    except Exception as e:  # a bug or an unexpected library error: still leave valid files
        summary["status"] = "failed"
        summary["error"] = f"{type(e).__name__}: {e}"
        pending = e
    finally:
        close_progress()
        if recorder is not None:
            recorder.close()
        free_errors: list[str] = []
        fatal_fmus = {i.model.path for i in instances.values() if i.failed_status == "fmi2Fatal"}
        for inst in instances.values():
            free_errors += inst.terminate_and_free(fatal=inst.model.path in fatal_fmus)
        shutil.rmtree(tmp_root, ignore_errors=True)
        if owns_spec:
            spec.cleanup()

        wall = _time.perf_counter() - wall0
        sim = steps_done * H
        summary.update(
            steps=steps_done,
            simulated_time_s=sim,
            wall_time_s=wall,
            init_wall_time_s=init_wall,
            real_time_factor=(sim / wall) if wall > 0 else None,
            fmu_calls={n: dict(i.counts) for n, i in instances.items()},
            algebraic_loops=[
                {"mode": mode, "variables": lp.names, "solves": lp.solves, "max_iterations": lp.max_iterations}
                for mode in ("init", "step")
                for lp in master.loops[mode]
            ],
            real_time=rt_info,
            fmu_messages={
                n: [str(m) for m in list(i.messages)[-20:] if m.status != "OK"]
                for n, i in instances.items()
                if any(m.status != "OK" for m in i.messages)
            },
            columns=recorder.names if recorder is not None else [],
        )
        if free_errors:
            summary["cleanup"] = free_errors
        cols = recorder.columns() if recorder is not None else {"time": np.zeros(0)}
        result = RunResult(summary=summary, columns=cols, out_dir=out)
        if out is not None:
            write_json_atomic(out / "summary.json", summary)
    if pending is not None:
        try:
            pending.result = result  # type: ignore[attr-defined]
        except Exception:
            pass
        raise pending
    return result
