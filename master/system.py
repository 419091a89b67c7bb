"""Check a system before time zero and resolve it into what the master runs.

:func:`load_system` opens every FMU and checks everything that can be checked
without simulating; it raises **one** :class:`~master.errors.SystemCheckError`
listing *all* problems (file, component, variable, what was expected).

Rules
-----
FMUs
    Each component's FMU must exist, be a whole zip archive (else "truncated or
    corrupt archive") with a schema-valid FMI 2.0 ``modelDescription.xml`` (another
    ``fmiVersion`` is named as not supported), offer ``<CoSimulation>`` and contain
    a binary for this platform.  The time grid is not checked when it would come
    from an FMU that did not load.

Connections (``start -> end``)
    Both components and variables must exist in the FMUs' model descriptions.
    Data flows from a variable with ``causality="output"`` to one with
    ``causality="input"``; as in the SSP standard "start/end" does not imply the
    direction, so ``input -> output`` is accepted and reversed, while
    ``output -> output``, ``input -> input`` and anything involving parameters
    or locals is an error.  Types must be equal (Real, Integer, Boolean,
    String; Enumeration is not supported).  An input may be the end of at most
    one connection.  ``ssc:LinearTransformation`` is allowed on Real only.
    Units: if both ends declare a unit they must be the same string, unless the
    connection has a linear transformation (which is taken as the unit
    conversion); if only one end declares a unit that is a *warning*.  SSD
    connectors, where declared, must agree with the FMU variable in kind, type
    and unit.

Parameter bindings and overrides
    Must name an existing variable with causality ``parameter`` (variability
    fixed or tunable) or ``input``, with the binding's type (``ssv:Real`` for
    Real, ...), and a value the variable can hold exactly: a finite Real, an
    Integer in the 32-bit range of ``fmi2Integer`` (a larger one would wrap), and
    within the variable's declared ``min``/``max`` (its own or its declared
    type's).  ``parameter_overrides`` (``{"component.variable": value}``) are
    checked the same way and win over SSP bindings.

Unconnected inputs -- the rule
    Every input must get its value from the system: it is **connected**, or
    **bound** (SSP ParameterBinding or ``parameter_overrides``), or the component
    carries the annotation ``<cf:UseStartValues inputs="..."/>`` (see
    :mod:`master.ssp`) naming it (or naming no inputs = all inputs), in which case
    the FMU's ``start`` value is used -- and it is an error if the FMU declares no
    start.  Anything else is an error: pythonfmu writes a ``start`` on every input,
    so "has a start value" cannot tell a forgotten connection from an intended
    default.

Time grid -- the step rule
    ``h`` = base step, the first of: the caller's ``step_size=`` (``--step-size``),
    the SSP's ``osp:FixedStepAlgorithm baseStepSize``, the smallest
    ``DefaultExperiment stepSize`` of the system's FMUs (then each component whose
    FMU declares one steps with it, unless it has an ``osp:StepSizeHint``); none of
    them is an error naming ``--step-size``.  A component step (hint or FMU default)
    must be ``d*h`` with integer ``d >= 1`` (within 1e-9 relative); components
    without one step at ``h``.  Macro step (one CSV row) ``H = lcm(d)*h``.
    ``(stop-start)/H`` must be an integer within 1e-9 relative, else the run is
    refused before time zero; so is a run of more than :data:`MAX_BASE_STEPS` base steps (the message
    names ``--stop-time`` and ``--step-size``): nothing is allocated for the steps before they run.
"""

from __future__ import annotations

import difflib
import fnmatch
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

from foundation.values import FMI_TYPES, ValueTypeError, coerce

from .errors import CheckReport
from .fmu import FmuModel, VariableInfo, load_fmu_model
from .ssp import ComponentSpec, ConnectionSpec, SystemSpec

__all__ = ["Component", "Connection", "System", "load_system", "split_name", "check_step_count", "GRID_RTOL",
           "MAX_BASE_STEPS"]

GRID_RTOL = 1e-9  # relative tolerance for "integer number of steps"
#: the range of fmi2Integer (a C int)
INT32_RANGE = (-2**31, 2**31 - 1)
#: the most base steps one run takes: a month of wall time at the circle's ~0.3 ms per 1 ms step; t0 + m*h stays
#: exact far beyond, the limit stops a typo (--stop-time 1e300) from running for ever
MAX_BASE_STEPS = 10**10
SUPPORTED_TYPES = FMI_TYPES  # Enumeration is not supported


@dataclass
class StartValue:
    """A value written to a variable after ``fmi2Instantiate`` and before initialization."""

    var: VariableInfo
    value: Any
    origin: str


@dataclass
class Component:
    name: str
    spec: ComponentSpec
    model: FmuModel
    decimation: int = 1  # component step = decimation * base step
    start_values: list[StartValue] = field(default_factory=list)
    defaulted_inputs: list[str] = field(default_factory=list)  # unconnected inputs kept at start value

    @property
    def label(self) -> str:
        return f"{self.name} ({self.model.path.name})"


@dataclass
class Connection:
    src: str
    src_var: VariableInfo
    dst: str
    dst_var: VariableInfo
    factor: float | None = None
    offset: float | None = None
    label: str = ""

    @property
    def type(self) -> str:
        return self.src_var.type


@dataclass
class System:
    """A checked system, ready to instantiate.  Times in s."""

    spec: SystemSpec
    components: dict[str, Component]
    connections: list[Connection]
    start_time: float
    stop_time: float
    base_step: float  # h
    macro_decimation: int  # D; macro step H = D*h
    n_steps: int  # number of macro steps from start to stop
    record: list[tuple[str, VariableInfo]]
    step_size_source: str = ""  # which rule gave the base step (STEP_FROM_*)
    warnings: list[str] = field(default_factory=list)

    @property
    def macro_step(self) -> float:
        return self.macro_decimation * self.base_step

    def time_at(self, tick: int) -> float:
        """Simulation time of base tick ``tick``: ``t0 + tick*h`` (never accumulated)."""
        return self.start_time + tick * self.base_step


def split_name(full: str, components: Iterable[str]) -> tuple[str, str] | None:
    """Split ``component.variable`` where the component name may itself contain dots."""
    names = set(components)
    parts = full.split(".")
    for i in range(1, len(parts)):
        c = ".".join(parts[:i])
        if c in names:
            return c, ".".join(parts[i:])
    return None


def _suggest(name: str, options: Iterable[str]) -> str:
    close = difflib.get_close_matches(name, list(options), n=3)
    return f" (did you mean {', '.join(repr(c) for c in close)}?)" if close else ""


def _var_list(model: FmuModel, causality: str) -> list[str]:
    return [v.name for v in model.variables.values() if v.causality == causality]


def _describe_vars(model: FmuModel) -> str:
    ins, outs, pars = _var_list(model, "input"), _var_list(model, "output"), _var_list(model, "parameter")
    return f"inputs {ins}, outputs {outs}, parameters {pars}"


def load_system(
    spec: SystemSpec,
    *,
    stop_time: float | None = None,
    step_size: float | None = None,
    parameter_overrides: Mapping[str, Any] | None = None,
    record: Sequence[str] | None = None,
) -> System:
    """Open the FMUs of ``spec`` and check the whole system (see module docstring).

    Parameters:
        spec: from :func:`master.ssp.read_ssp` (or built in Python).
        stop_time: overrides ``DefaultExperiment/@stopTime`` (s).
        step_size: overrides the base step ``baseStepSize`` (s); component
            ``StepSizeHint``s (absolute, s) must still be multiples of it.
        parameter_overrides: ``{"component.variable": value}`` applied after the
            SSP bindings.
        record: ``"component.variable"`` names or glob patterns (``"plant.*"``)
            to record; ``None`` = all outputs of all components.

    Raises:
        SystemCheckError: with every problem found.
    """
    report = CheckReport()
    ssd = spec.label or (str(spec.ssd_path) if spec.ssd_path else "<system>")
    components = load_components(spec, ssd, report)
    check_instantiation_limits(components, report)
    check_connectors(components, report)
    connections, fed_by, claimed = resolve_connections(spec, components, ssd, report)
    bound = bind_parameters(spec, components, parameter_overrides, ssd, report)
    for (cname, vname), sv in bound.items():
        components[cname].start_values.append(sv)
        if (cname, vname) in fed_by:
            report.warn(f"input is both bound (value {sv.value!r}) and connected; the connection wins after "
                        "initialization", sv.origin, cname, vname)
    check_unconnected_inputs(components, set(fed_by) | set(bound) | claimed, ssd, report)
    if not _grid_needs_missing_fmus(spec, components, stop_time, step_size):
        grid = resolve_time_grid(spec, components, stop_time, step_size, ssd, report)
    rec = resolve_record(record, components, [c.name for c in spec.components], report)
    report.raise_if_problems()
    return System(
        spec=spec,
        components=components,
        connections=connections,
        start_time=grid.start_time,
        stop_time=float(grid.stop_time),
        base_step=float(grid.base_step),
        macro_decimation=grid.macro_decimation,
        n_steps=grid.n_steps,
        step_size_source=grid.step_size_source,
        record=rec,
        warnings=report.warnings,
    )


def _grid_needs_missing_fmus(spec: SystemSpec, components: Mapping[str, Component], stop_time: float | None,
                             step_size: float | None) -> bool:
    """Whether the time grid would come from FMUs that failed to load (their problem is reported already:
    a missing step or stop time would only repeat it)."""
    if len(components) == len(spec.components):
        return False
    return (step_size is None and spec.step_size is None) or (stop_time is None and spec.stop_time is None)


# ---- components / FMUs ----------------------------------------------------


def _fmu_path(spec: SystemSpec, cs: ComponentSpec) -> Path:
    path = Path(cs.fmu_path) if cs.fmu_path else Path(cs.source)
    if not path.is_absolute() and spec.base_dir is not None:
        path = spec.base_dir / path
    return path.resolve()


def _display_path(spec: SystemSpec, path: Path) -> str:
    """``archive.ssp!resources/x.fmu`` for an FMU inside an extracted archive, else the path."""
    if spec.extracted_dir is not None and path.is_relative_to(Path(spec.extracted_dir).resolve()):
        archive = spec.label.split("!")[0] if "!" in spec.label else "system.ssp"
        return f"{archive}!{path.relative_to(Path(spec.extracted_dir).resolve()).as_posix()}"
    return str(path)


def load_components(spec: SystemSpec, ssd: str, report: CheckReport) -> dict[str, Component]:
    """Every component whose FMU loads (each FMU file read once); the others are reported."""
    models_by_path: dict[Path, FmuModel | None] = {}
    components: dict[str, Component] = {}
    for cs in spec.components:
        if cs.name in components:
            report.add(f"duplicate component name {cs.name!r}", ssd, cs.name)
            continue
        path = _fmu_path(spec, cs)
        if path not in models_by_path:
            models_by_path[path] = load_fmu_model(path, report, cs.name, _display_path(spec, path))
        model = models_by_path[path]
        if model is not None:
            components[cs.name] = Component(cs.name, cs, model)
    return components


def check_instantiation_limits(components: Mapping[str, Component], report: CheckReport) -> None:
    """An FMU that can be instantiated only once per process serves one component only."""
    uses: dict[Path, list[Component]] = {}
    for comp in components.values():
        uses.setdefault(comp.model.path, []).append(comp)
    for path, comps in uses.items():
        cs = comps[0].model.model_description.coSimulation
        if len(comps) > 1 and getattr(cs, "canBeInstantiatedOnlyOncePerProcess", False):
            report.add(f"FMU declares canBeInstantiatedOnlyOncePerProcess but is used by components "
                       f"{[c.name for c in comps]}", str(path))


# ---- SSD connectors vs FMU variables ----------------------------------------

_CONNECTOR_KINDS = {"input": ("input",), "output": ("output",), "parameter": ("parameter",),
                    "calculatedParameter": ("calculatedParameter",), "inout": ("input", "output")}


def check_connectors(components: Mapping[str, Component], report: CheckReport) -> None:
    """Declared SSD connectors agree with their FMU variables in kind, type and unit."""
    for comp in components.values():
        where = str(comp.model.path)
        for c in comp.spec.connectors:
            v = comp.model.variables.get(c.name)
            if v is None:
                report.add(
                    f"SSD connector {c.name!r} does not exist in the FMU{_suggest(c.name, comp.model.variables)}; "
                    f"FMU has {_describe_vars(comp.model)}",
                    where, comp.name, c.name,
                )
                continue
            if v.causality not in _CONNECTOR_KINDS.get(c.kind, ()):
                report.add(f"SSD connector kind is {c.kind!r} but the FMU variable has causality {v.causality!r}",
                           where, comp.name, c.name)
            if c.type is not None and c.type != v.type:
                report.add(f"SSD connector type is {c.type} but the FMU variable is {v.type}",
                           where, comp.name, c.name)
            if c.unit and v.unit and c.unit != v.unit:
                report.add(f"SSD connector unit is {c.unit!r} but the FMU variable's unit is {v.unit!r}",
                           where, comp.name, c.name)


# ---- connections --------------------------------------------------------------


def _connector_unit(comp: Component, var: VariableInfo) -> str | None:
    if var.unit:
        return var.unit
    for c in comp.spec.connectors:
        if c.name == var.name and c.unit:
            return c.unit
    return None


def _connection_ends(cs: ConnectionSpec, components: Mapping[str, Component], all_names: list[str],
                     where: str, report: CheckReport) -> list[tuple[Component, VariableInfo]] | None:
    """Both ends of a connection as (component, variable), or ``None`` (reported)."""
    ends = []
    ok = True
    for elem, conn in ((cs.start_element, cs.start_connector), (cs.end_element, cs.end_connector)):
        if elem not in all_names:
            report.add(f"connection {cs.label}: no component named {elem!r}{_suggest(elem, all_names)}; "
                       f"components are {all_names}", where)
            ok = False
            continue
        comp = components.get(elem)
        if comp is None:  # its FMU failed to load: already reported
            ok = False
            continue
        var = comp.model.variables.get(conn)
        if var is None:
            report.add(
                f"connection {cs.label}: component {elem!r} ({comp.model.path.name}) has no variable {conn!r}"
                f"{_suggest(conn, comp.model.variables)}; it has {_describe_vars(comp.model)}",
                where, elem, conn,
            )
            ok = False
            continue
        ends.append((comp, var))
    return ends if ok else None


def _connection_problem(cs: ConnectionSpec, a: Component, av: VariableInfo, b: Component, bv: VariableInfo,
                        where: str, report: CheckReport) -> str | None:
    """What is wrong with an output -> input link (types, transformation, units), or ``None``."""
    if av.type not in SUPPORTED_TYPES or bv.type not in SUPPORTED_TYPES:
        return (f"connection {cs.label}: type {av.type if av.type not in SUPPORTED_TYPES else bv.type} "
                f"is not supported ({', '.join(SUPPORTED_TYPES)})")
    if av.type != bv.type:
        return (f"connection {cs.label}: type mismatch: {a.name}.{av.name} is {av.type}, "
                f"{b.name}.{bv.name} is {bv.type} (types must be equal)")
    has_lt = cs.factor is not None or cs.offset is not None
    if has_lt and av.type != "Real":
        return (f"connection {cs.label}: ssc:LinearTransformation is only allowed between Real variables "
                f"(this connection is {av.type})")
    ua, ub = _connector_unit(a, av), _connector_unit(b, bv)
    if ua and ub and ua != ub and not has_lt:
        return (f"connection {cs.label}: unit mismatch: {a.name}.{av.name} is in {ua!r} "
                f"({a.model.path.name}), {b.name}.{bv.name} expects {ub!r} ({b.model.path.name}); "
                f"fix the units or add an ssc:LinearTransformation")
    if av.type == "Real" and not has_lt and bool(ua) != bool(ub):
        missing = f"{b.name}.{bv.name}" if ua else f"{a.name}.{av.name}"
        report.warn(f"connection {cs.label}: {missing} declares no unit (other end: {ua or ub!r}); not checked", where)
    return None


def resolve_connections(spec: SystemSpec, components: Mapping[str, Component], ssd: str, report: CheckReport
                        ) -> tuple[list[Connection], dict[tuple[str, str], str], set[tuple[str, str]]]:
    """Checked output -> input connections, which connection feeds each input, and the inputs
    named by a rejected connection (not reported again as unconnected)."""
    all_names = [c.name for c in spec.components]
    connections: list[Connection] = []
    fed_by: dict[tuple[str, str], str] = {}
    claimed: set[tuple[str, str]] = set()
    for cs in spec.connections:
        where = cs.origin or ssd
        ends = _connection_ends(cs, components, all_names, where, report)
        if ends is None:
            continue
        (a, av), (b, bv) = ends
        if av.causality == "input" and bv.causality == "output":
            (a, av), (b, bv) = (b, bv), (a, av)
        if bv.causality == "input":
            claimed.add((b.name, bv.name))
        if av.causality != "output" or bv.causality != "input":
            report.add(
                f"connection {cs.label}: must connect an output to an input, but start "
                f"{cs.start_element}.{cs.start_connector} has causality {ends[0][1].causality!r} and end "
                f"{cs.end_element}.{cs.end_connector} has causality {ends[1][1].causality!r}",
                where,
            )
            continue
        problem = _connection_problem(cs, a, av, b, bv, where, report)
        if problem is not None:
            report.add(problem, where)
            continue
        key = (b.name, bv.name)
        if key in fed_by:
            report.add(f"input {b.name}.{bv.name} is connected twice: by {fed_by[key]} and by {cs.label}",
                       where, b.name, bv.name)
            continue
        fed_by[key] = cs.label
        connections.append(Connection(a.name, av, b.name, bv, cs.factor, cs.offset, cs.label))
    return connections, fed_by, claimed


# ---- parameter bindings and overrides ------------------------------------------


def _bound_value(comp: Component, name: str, value: Any, type_: str | None, origin: str,
                 report: CheckReport) -> StartValue | None:
    """The checked start value of one binding or override, or ``None`` (reported)."""
    var = comp.model.variables.get(name)
    if var is None:
        report.add(
            f"parameter binding names no variable of the FMU{_suggest(name, comp.model.variables)}; "
            f"FMU has parameters {_var_list(comp.model, 'parameter')} and inputs {_var_list(comp.model, 'input')}",
            origin, comp.name, name,
        )
        return None
    if var.causality not in ("parameter", "input") or var.variability == "constant":
        report.add(
            f"cannot bind a value to a variable with causality {var.causality!r} and variability "
            f"{var.variability!r}; only parameters (fixed/tunable) and inputs can be set",
            origin, comp.name, name,
        )
        return None
    if type_ is not None and type_ != var.type:
        report.add(f"binding is ssv:{type_} but the variable is {var.type} (use ssv:{var.type})", origin, comp.name, name)
        return None
    try:
        checked = coerce(value, var.type, where=f"{comp.name}.{name}")
    except ValueTypeError as e:
        report.add(e.reason, origin, comp.name, name)
        return None
    problem = _value_problem(var, checked)
    if problem is not None:
        report.add(problem, origin, comp.name, name)
        return None
    return StartValue(var, checked, origin)


def _value_problem(var: VariableInfo, value: Any) -> str | None:
    """Why ``var`` cannot hold ``value`` exactly (not finite, outside fmi2Integer or the declared range)."""
    if var.type == "Real" and not math.isfinite(value):
        return f"value {value!r} is not a finite number"
    if var.type == "Integer" and not INT32_RANGE[0] <= value <= INT32_RANGE[1]:
        return (f"value {value} is outside the 32-bit range of an FMI 2.0 Integer "
                f"[{INT32_RANGE[0]}, {INT32_RANGE[1]}] (it would wrap around)")
    if var.type in ("Real", "Integer"):
        unit = f" {var.unit}" if var.unit else ""
        if var.min is not None and value < var.min:
            return f"value {value!r}{unit} is below the variable's declared min = {var.min!r}{unit}"
        if var.max is not None and value > var.max:
            return f"value {value!r}{unit} is above the variable's declared max = {var.max!r}{unit}"
    return None


def bind_parameters(spec: SystemSpec, components: Mapping[str, Component],
                    parameter_overrides: Mapping[str, Any] | None, ssd: str, report: CheckReport
                    ) -> dict[tuple[str, str], StartValue]:
    """Start values from component bindings, then system-level bindings, then overrides (the last wins)."""
    all_names = [c.name for c in spec.components]
    bound: dict[tuple[str, str], StartValue] = {}

    def bind(cname: str, name: str, value: Any, type_: str | None, origin: str) -> None:
        if cname in components:  # else its FMU failed to load: reported already
            sv = _bound_value(components[cname], name, value, type_, origin, report)
            if sv is not None:
                bound[(cname, name)] = sv

    for comp in components.values():
        for p in comp.spec.parameters:
            bind(comp.name, p.name, p.value, p.type or None, p.origin or ssd)
    for p in spec.system_parameters:
        sp = split_name(p.name, all_names)
        if sp is None:
            report.add(f"system-level parameter {p.name!r} does not start with a component name "
                       f"(components are {all_names})", p.origin or ssd)
            continue
        bind(sp[0], sp[1], p.value, p.type or None, p.origin or ssd)
    for full, value in (parameter_overrides or {}).items():
        sp = split_name(full, all_names)
        if sp is None:
            report.add(f"parameter override {full!r} is not 'component.variable' (components are {all_names})",
                       "parameter_overrides")
            continue
        bind(sp[0], sp[1], value, None, "parameter_overrides")
    return bound


# ---- unconnected inputs -----------------------------------------------------


def check_unconnected_inputs(components: Mapping[str, Component], given: set[tuple[str, str]], ssd: str,
                             report: CheckReport) -> None:
    """Every input not in ``given`` (connected, bound or claimed) keeps its start value only where
    ``cf:UseStartValues`` allows it (recorded in ``defaulted_inputs``); the rest is an error."""
    for comp in components.values():
        allowed = comp.spec.use_start_values
        for v in comp.model.inputs:
            if (comp.name, v.name) in given:
                continue
            covered = allowed == "all" or (isinstance(allowed, set) and v.name in allowed)
            if covered and v.start is not None:
                comp.defaulted_inputs.append(v.name)
                continue
            if covered:
                report.add("input is not connected and has no start value in the FMU; connect it or bind a value",
                           str(comp.model.path), comp.name, v.name)
                continue
            start = f" (the FMU's start value {v.start} is NOT used without the annotation)" if v.start is not None else ""
            report.add(
                "input is not connected and has no value: connect it, bind it in ssd:ParameterBindings, "
                f"or annotate the component with <cf:UseStartValues inputs=\"{v.name}\"/>{start}",
                ssd, comp.name, v.name,
            )
        if isinstance(allowed, set):
            for n in sorted(allowed - {v.name for v in comp.model.inputs}):
                report.add(f"cf:UseStartValues names {n!r}, which is not an input of the FMU "
                           f"(inputs are {_var_list(comp.model, 'input')})", ssd, comp.name, n)


# ---- time grid ----------------------------------------------------------------


@dataclass
class TimeGrid:
    """``t_m = start_time + m*base_step``; one macro step = ``macro_decimation`` base steps. Times in s."""

    start_time: float
    stop_time: float | None
    base_step: float | None
    macro_decimation: int
    n_steps: int
    step_size_source: str = ""


#: where the base step came from, in the order the rule tries them (summary ``step_size_source``)
STEP_FROM_CALLER = "--step-size"
STEP_FROM_SSP = "SSP osp:FixedStepAlgorithm baseStepSize"
STEP_FROM_FMUS = "FMU DefaultExperiment stepSize"


def _check_span(t0: float, h: float | None, stop: float | None, ssd: str, report: CheckReport) -> bool:
    ok = True
    if h is None:
        report.add("no step size: give --step-size (step_size= in Python), or add <osp:FixedStepAlgorithm "
                   "baseStepSize=.../> to ssd:DefaultExperiment; no FMU of the system declares a "
                   "DefaultExperiment stepSize either", ssd)
        ok = False
    elif not (math.isfinite(h) and h > 0):
        report.add(f"step size must be a positive number of seconds, got {h!r}", ssd)
        ok = False
    if stop is None:
        report.add("no stop time: give --stop-time (stop_time= in Python) or ssd:DefaultExperiment stopTime", ssd)
        ok = False
    elif not math.isfinite(stop) or stop <= t0:
        report.add(f"stop time {stop!r} s must be after the start time {t0!r} s", ssd)
        ok = False
    return ok


def _component_steps(components: Mapping[str, Component], from_fmus: bool) -> dict[str, tuple[float, str]]:
    """Each component's own step (s) and what gave it: its ``osp:StepSizeHint``, else -- only when the base step
    comes from the FMUs -- its FMU's ``DefaultExperiment stepSize``. Components absent step at the base step."""
    steps: dict[str, tuple[float, str]] = {}
    for name, comp in components.items():
        if comp.spec.step_size not in (None, 0):
            steps[name] = (comp.spec.step_size, "osp:StepSizeHint")
        elif from_fmus and comp.model.default_step_size:
            steps[name] = (comp.model.default_step_size, "DefaultExperiment stepSize of its FMU")
    return steps


def _set_decimations(components: Mapping[str, Component], h: float, steps: Mapping[str, tuple[float, str]],
                     ssd: str, report: CheckReport) -> bool:
    """Each component's step as a whole multiple ``d`` of ``h`` (no own step = ``h``)."""
    ok = True
    for comp in components.values():
        step, origin = steps.get(comp.name, (None, ""))
        if step is None:
            comp.decimation = 1
        elif not (math.isfinite(step) and step > 0):
            report.add(f"{origin} must be a positive step in s, got {step!r}", ssd, comp.name)
            ok = False
        else:
            d = round(step / h)
            if d < 1 or abs(d * h - step) > GRID_RTOL * step:
                report.add(
                    f"component step {step!r} s ({origin}) is not an integer multiple of the base "
                    f"step {h!r} s (ratio {step / h:.12g}); give --step-size to choose a common base step",
                    ssd, comp.name,
                )
                ok = False
            else:
                comp.decimation = d
    return ok


#: how a master run's step is made longer (the command line's option and the Python argument)
STEP_SIZE_OPTION = "--step-size (stop_time= / step_size= in Python)"


def _too_many_steps(t0: float, stop: float, step: float, step_option: str = STEP_SIZE_OPTION) -> str | None:
    """Why ``(stop - t0) / step`` base steps are refused (more than :data:`MAX_BASE_STEPS`), or ``None``."""
    n = (stop - t0) / step
    if n <= MAX_BASE_STEPS:
        return None
    return (f"{n:.3g} steps of {step:.12g} s from {t0:.12g} s to {stop:.12g} s are more than the "
            f"{MAX_BASE_STEPS:.0e} steps a run may take: give a shorter --stop-time or a longer {step_option}")


def check_step_count(start_time_s: float, stop_time_s: float, step_s: float, where: str = "",
                     step_option: str = STEP_SIZE_OPTION) -> None:
    """Refuse a run of more than :data:`MAX_BASE_STEPS` steps of ``step_s`` before anything is done for it
    (a caller that visits every step before the run, such as a scenario's check, calls this first).
    ``step_option`` says how the caller's user makes the step longer (a scenario: its parameter, by ``--set``).

    Raises:
        SystemCheckError: naming ``--stop-time`` and ``step_option``.
    """
    problem = _too_many_steps(start_time_s, stop_time_s, step_s, step_option)
    if problem is not None:
        report = CheckReport()
        report.add(problem, where)
        report.raise_if_problems()


def _macro_step_count(t0: float, stop: float, macro_step: float, ssd: str, report: CheckReport) -> int:
    span = stop - t0
    ratio = span / macro_step
    if not math.isfinite(ratio) or ratio > MAX_BASE_STEPS:
        return 0  # reported by the base-step limit
    n_steps = round(ratio)
    if n_steps < 1 or abs(n_steps * macro_step - span) > GRID_RTOL * span:
        lo, hi = math.floor(ratio) * macro_step + t0, math.ceil(ratio) * macro_step + t0
        report.add(
            f"the macro step {macro_step:.12g} s does not divide the simulated span {span:.12g} s "
            f"(start {t0:.12g} s, stop {stop:.12g} s: {ratio:.12g} steps); use a stop time of "
            f"{lo:.12g} s or {hi:.12g} s, or a step that divides {span:.12g} s",
            ssd,
        )
    return n_steps


def _base_step(spec: SystemSpec, components: Mapping[str, Component],
               step_size: float | None) -> tuple[float | None, str]:
    """The step rule: the caller's step, else the SSP's base step, else the smallest FMU default step."""
    if step_size is not None:
        return step_size, STEP_FROM_CALLER
    if spec.step_size is not None:
        return spec.step_size, STEP_FROM_SSP
    defaults = [c.model.default_step_size for c in components.values() if c.model.default_step_size]
    return (min(defaults), STEP_FROM_FMUS) if defaults else (None, "")


def resolve_time_grid(spec: SystemSpec, components: Mapping[str, Component], stop_time: float | None,
                      step_size: float | None, ssd: str, report: CheckReport) -> TimeGrid:
    """Base step, component decimations, macro step and the number of macro steps (see module docstring)."""
    t0 = float(spec.start_time or 0.0)
    h, source = _base_step(spec, components, step_size)
    stop = stop_time if stop_time is not None else spec.stop_time
    grid_ok = _check_span(t0, h, stop, ssd, report)
    if h is not None and math.isfinite(h) and h > 0:
        steps = _component_steps(components, source == STEP_FROM_FMUS)
        grid_ok = _set_decimations(components, h, steps, ssd, report) and grid_ok
    D = math.lcm(*[c.decimation for c in components.values()]) if components else 1
    if grid_ok and (too_many := _too_many_steps(t0, stop, h)) is not None:
        report.add(too_many, ssd)
        grid_ok = False
    n_steps = _macro_step_count(t0, stop, D * h, ssd, report) if grid_ok else 0
    return TimeGrid(t0, stop, h, D, n_steps, source)


# ---- recording ----------------------------------------------------------------


def _recordable(v: VariableInfo) -> bool:
    return v.type in SUPPORTED_TYPES


def _record_glob(pattern: str, components: Mapping[str, Component]) -> list[tuple[str, VariableInfo]]:
    return [(comp.name, v) for comp in components.values() for v in comp.model.variables.values()
            if fnmatch.fnmatchcase(f"{comp.name}.{v.name}", pattern) and _recordable(v)]


def _record_name(pattern: str, components: Mapping[str, Component], all_names: list[str],
                 report: CheckReport) -> list[tuple[str, VariableInfo]] | None:
    """The one variable ``pattern`` names; ``None`` when it is reported or its FMU failed to load."""
    sp = split_name(pattern, all_names)
    if sp is not None and sp[0] in components and sp[1] in components[sp[0]].model.variables:
        v = components[sp[0]].model.variables[sp[1]]
        if not _recordable(v):
            report.add(f"cannot record {v.type} variable {pattern!r}", "record")
            return None
        return [(sp[0], v)]
    if sp is not None and sp[0] not in components:
        return None  # FMU failed to load: reported already
    opts = [f"{c.name}.{v}" for c in components.values() for v in c.model.variables]
    report.add(f"record: no variable {pattern!r}{_suggest(pattern, opts)}", "record")
    return None


def resolve_record(record: Sequence[str] | None, components: Mapping[str, Component], all_names: list[str],
                   report: CheckReport) -> list[tuple[str, VariableInfo]]:
    """The variables to record, in pattern order without repeats; ``None`` = all outputs."""
    if record is None:
        return [(comp.name, v) for comp in components.values() for v in comp.model.outputs if _recordable(v)]
    rec: list[tuple[str, VariableInfo]] = []
    seen: set[tuple[str, str]] = set()
    for pattern in record:
        if any(ch in pattern for ch in "*?["):
            found = _record_glob(pattern, components)
        else:
            found = _record_name(pattern, components, all_names, report)
            if found is None:
                continue
        if not found:
            report.add(f"record: pattern {pattern!r} matches no variable", "record")
        for cname, v in found:
            if (cname, v.name) not in seen:
                seen.add((cname, v.name))
                rec.append((cname, v))
    return rec
