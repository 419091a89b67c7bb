"""Merge components of an SSP system into one container FMU (fmu-manipulation-toolbox's ``fmucontainer``).

:func:`merge_components` replaces the ``members`` of a :class:`~master.ssp.SystemSpec` by one FMU that
steps them inside at their own (common) step, whatever step the outer master uses: a 9 ms ``doStep`` of a
container with a 1 ms inner step runs 9 inner steps. What stays outside sees one component.

Ports of the container
    every output of every member and every member input that no other member feeds, named
    ``<component>__<variable>`` (:func:`container_port`): unique over the members, and unlike the
    container's own internal variables (``<fmu id>.<port>``, locals of its links), which fmpy would
    reject as duplicates if an exposed name equalled one of them.
Parameters
    every SSP binding of a member is re-bound to a container parameter ``<component>__<parameter>``, so
    the container FMU itself carries no values of the system: the SSP still binds them all.
Links
    connections between members become container links. fmucontainer exchanges them after each inner
    step (a member reads the others' outputs of the end of the previous inner step): a direct-feedthrough
    path through a link is delayed by one inner step, while the outer connections are remapped unchanged.
Dependencies and units
    fmucontainer declares no units (they are copied from the members) and no dependencies (FMI 2.0: "depends on all inputs"). The container's ``modelDescription``
    is patched with what holds: a container output depends on the container inputs its member output
    depends on directly; inputs reached through a link do not count (they change only in ``doStep``).
"""
from __future__ import annotations

import logging
import shutil
import tempfile
from dataclasses import replace
from pathlib import Path
from typing import Sequence

from fmus.model_description import patch_model_description
from master.errors import CheckReport, Problem, SystemCheckError
from master.fmu import FmuModel, load_fmu_model
from master.ssp import ComponentSpec, ConnectionSpec, ParameterValue, SystemSpec

__all__ = ["merge_components", "container_port", "split_container_port", "fmucontainer_missing_reason",
           "SEPARATOR"]

SEPARATOR = "__"


def container_port(component: str, variable: str) -> str:
    """Name of a member's variable on the container: ``contact__r1_lambda``."""
    return f"{component}{SEPARATOR}{variable}"


def split_container_port(name: str) -> tuple[str, str]:
    """Inverse of :func:`container_port`: ``("contact", "r1_lambda")``."""
    component, sep, variable = name.partition(SEPARATOR)
    if not sep:
        raise ValueError(f"{name!r} is not a container port name '<component>{SEPARATOR}<variable>'")
    return component, variable


def fmucontainer_missing_reason() -> str | None:
    """Why no container can be built here (``None`` when fmu-manipulation-toolbox imports)."""
    try:
        from fmu_manipulation_toolbox.container import FMUContainer  # noqa: F401
    except Exception as exc:
        return (f"fmu-manipulation-toolbox (fmucontainer) is not usable: {type(exc).__name__}: {exc} "
                "(pip install fmu-manipulation-toolbox)")
    return None


def _models(members: Sequence[ComponentSpec]) -> dict[str, FmuModel]:
    report = CheckReport()
    models = {}
    for comp in members:
        model = load_fmu_model(Path(comp.fmu_path or comp.source), report, comp.name)
        if model is not None:
            models[comp.name] = model
    report.raise_if_problems()
    return models


def _check_members(spec: SystemSpec, members: Sequence[str], name: str) -> list[ComponentSpec]:
    by_name = {c.name: c for c in spec.components}
    missing = [m for m in members if m not in by_name]
    if missing:
        raise SystemCheckError([Problem(f"no component {m!r} to put into the container {name!r} "
                                        f"(components: {sorted(by_name)})", spec.name) for m in missing])
    if name in by_name and name not in members:
        raise SystemCheckError([Problem(f"the container name {name!r} is already a component", spec.name)])
    comps = [by_name[m] for m in members]
    steps = {c.step_size for c in comps}
    if len(steps) != 1 or None in steps:
        raise SystemCheckError([Problem(f"the members of {name!r} need one declared step size for the container's "
                                        f"inner step; they have {sorted(str(s) for s in steps)}", spec.name)])
    return comps


def _build(comps: Sequence[ComponentSpec], models: dict[str, FmuModel], links: Sequence[ConnectionSpec],
           inner_step_s: float, out_fmu: Path) -> tuple[list[str], dict[str, tuple[str, str]]]:
    """Write the container FMU; return fmucontainer's log lines and ``{exposed input: (member, input)}``."""
    from fmu_manipulation_toolbox.container import FMUContainer

    linked_inputs = {(c.end_element, c.end_connector) for c in links}
    exposed_inputs: dict[str, tuple[str, str]] = {}
    log_lines: list[str] = []
    handler = _ListHandler(log_lines)
    tool_logger = logging.getLogger("fmu_manipulation_toolbox")
    tool_logger.addHandler(handler)
    previous = tool_logger.propagate
    tool_logger.propagate = False  # its build log goes to the returned lines, not to the user's console
    with tempfile.TemporaryDirectory(prefix="coopfmu_container_") as tmp:
        work = Path(tmp)
        try:
            container = FMUContainer(out_fmu.stem, work)
            for comp in comps:
                source = Path(comp.fmu_path or comp.source)
                if not (work / source.name).exists():
                    shutil.copy(source, work / source.name)
                container.get_fmu(source.name, f"{comp.name}.fmu")
            for c in links:
                container.add_link(f"{c.start_element}.fmu", c.start_connector, f"{c.end_element}.fmu",
                                   c.end_connector)
            for comp in comps:
                model = models[comp.name]
                for var in model.outputs:
                    container.add_output(f"{comp.name}.fmu", var.name, container_port(comp.name, var.name))
                for var in model.inputs:
                    if (comp.name, var.name) not in linked_inputs:
                        exposed = container_port(comp.name, var.name)
                        container.add_input(exposed, f"{comp.name}.fmu", var.name)
                        exposed_inputs[exposed] = (comp.name, var.name)
                for p in comp.parameters:
                    container.add_input(container_port(comp.name, p.name), f"{comp.name}.fmu", p.name)
            container.make_fmu(out_fmu.name, inner_step_s)
        finally:
            tool_logger.removeHandler(handler)
            tool_logger.propagate = previous
        out_fmu.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(work / out_fmu.name), str(out_fmu))
    errors = [line for line in log_lines if line.startswith("ERROR")]
    if errors:
        raise SystemCheckError([Problem(f"fmucontainer: {line}", str(out_fmu)) for line in errors])
    return log_lines, exposed_inputs


class _ListHandler(logging.Handler):
    def __init__(self, lines: list[str]):
        super().__init__(logging.WARNING)
        self.lines = lines

    def emit(self, record: logging.LogRecord) -> None:
        self.lines.append(f"{record.levelname}: {record.getMessage()}")


_BASE_UNIT_FIELDS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad", "factor", "offset")


def _base_units(models: dict[str, FmuModel]) -> dict[str, dict[str, float]]:
    """``{unit: {"m": 1, ...}}`` from the members' unit definitions (fmucontainer copies no units)."""
    units: dict[str, dict[str, float]] = {}
    for model in models.values():
        for unit in model.model_description.unitDefinitions:
            if unit.baseUnit is not None:
                units[unit.name] = {k: getattr(unit.baseUnit, k) for k in _BASE_UNIT_FIELDS
                                    if getattr(unit.baseUnit, k) not in (0, None) and not (k == "factor" and
                                                                                         getattr(unit.baseUnit, k) == 1)}
    return units


def _declare_interface(out_fmu: Path, comps: Sequence[ComponentSpec], models: dict[str, FmuModel],
                       exposed_inputs: dict[str, tuple[str, str]]) -> None:
    """Write the members' direct dependencies and units onto the container's ports."""
    by_member = {member: exposed for exposed, member in exposed_inputs.items()}
    dependencies: dict[str, list[str]] = {}
    units: dict[str, str] = {}
    for comp in comps:
        model = models[comp.name]
        for var in model.outputs:
            dependencies[container_port(comp.name, var.name)] = [
                by_member[(comp.name, i)] for i in model.depends_on(var.name, "step") if (comp.name, i) in by_member]
        exposed = [v for v in model.outputs] + [model.variables[i] for (c, i) in by_member if c == comp.name]
        exposed += [model.variables[p.name] for p in comp.parameters if p.name in model.variables]
        units.update({container_port(comp.name, v.name): v.unit for v in exposed if v.unit and v.type == "Real"})
    # fmucontainer lists every output in InitialUnknowns; its outputs are initial="exact", which FMI 2.0
    # keeps out of that list (fmpy's validation says so), so their initial dependencies are not declared
    patch_model_description(out_fmu, dependencies=dependencies, units=units, base_units=_base_units(models),
                            drop_exact_initial_unknowns=True)


def merge_components(spec: SystemSpec, members: Sequence[str], name: str, out_fmu: Path,
                     step_size_s: float | None = None) -> tuple[SystemSpec, list[str]]:
    """``spec`` with ``members`` replaced by one container FMU written to ``out_fmu``.

    Parameters:
        members: component names; they must share one declared step size, the container's inner step.
        name: the container's component name in the returned system.
        step_size_s: the container's step in the returned system (``osp:StepSizeHint``); ``None`` keeps
            the inner step.

    Returns:
        The new system (``step_size`` = the smallest component step left) and fmucontainer's build log
        (warnings, e.g. "loop of links" for a feedback loop between members, which the links' one-step
        delay breaks).

    Raises:
        SystemCheckError: unknown members, members without one step size, an FMU that does not load,
            fmu-manipulation-toolbox missing, or an error logged by fmucontainer.
    """
    reason = fmucontainer_missing_reason()
    if reason is not None:
        raise SystemCheckError([Problem(reason, str(out_fmu))])
    comps = _check_members(spec, members, name)
    models = _models(comps)
    inside = set(members)
    links = [c for c in spec.connections if c.start_element in inside and c.end_element in inside]
    inner_step = float(comps[0].step_size)
    out_fmu = Path(out_fmu)
    log_lines, exposed_inputs = _build(comps, models, links, inner_step, out_fmu)
    _declare_interface(out_fmu, comps, models, exposed_inputs)

    def outer(element: str, connector: str) -> tuple[str, str]:
        return (name, container_port(element, connector)) if element in inside else (element, connector)

    connections = []
    for c in spec.connections:
        if c in links:
            continue
        (se, sc), (ee, ec) = outer(c.start_element, c.start_connector), outer(c.end_element, c.end_connector)
        connections.append(replace(c, start_element=se, start_connector=sc, end_element=ee, end_connector=ec))
    parameters = [ParameterValue(container_port(comp.name, p.name), p.type, p.value, p.origin)
                  for comp in comps for p in comp.parameters]
    container = ComponentSpec(name, str(out_fmu), parameters=parameters,
                              step_size=step_size_s if step_size_s is not None else inner_step)
    position = min(k for k, c in enumerate(spec.components) if c.name in inside)
    components = [c for c in spec.components if c.name not in inside]
    components.insert(position, container)
    base_step = min(c.step_size for c in components if c.step_size is not None)
    return replace(spec, components=components, connections=connections, step_size=base_step), log_lines
