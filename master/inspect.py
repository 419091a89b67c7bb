"""``inspect``: describe an FMU or an SSP system (like ``cosim inspect``)."""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any, TextIO

from .errors import CheckReport, SystemCheckError
from .fmu import FmuModel, load_fmu_model
from .ssp import read_ssp

__all__ = ["inspect", "format_inspect"]


def _model_info(model: FmuModel) -> dict[str, Any]:
    md = model.model_description
    variables = []
    for v in model.variables.values():
        entry: dict[str, Any] = {
            "name": v.name,
            "causality": v.causality,
            "variability": v.variability,
            "type": v.type,
            "unit": v.unit,
            "start": v.start,
            "description": v.description,
        }
        if v.causality == "output":
            deps = model.deps_step.get(v.name)
            entry["depends_on"] = "all inputs" if deps is None else deps
        variables.append(entry)
    return {
        "fmu": str(model.path),
        "model_name": md.modelName,
        "fmi_version": md.fmiVersion,
        "guid": md.guid,
        "generation_tool": md.generationTool,
        "description": md.description,
        "can_get_and_set_fmu_state": model.can_get_set_state,
        "default_experiment": (
            {k: getattr(md.defaultExperiment, k) for k in ("startTime", "stopTime", "stepSize", "tolerance")}
            if md.defaultExperiment is not None
            else None
        ),
        "variables": variables,
    }


def inspect(ssp_or_fmu: str | os.PathLike, *, show: bool = False, file: TextIO | None = None) -> dict[str, Any]:
    """Describe an ``.fmu`` or an SSP system (``.ssp``, folder, ``.ssd``).

    Returns a dict; for an FMU ``{"fmu", "model_name", ..., "variables": [...]}``,
    for a system ``{"system", "start_time", "stop_time", "step_size",
    "components": {name: {..., "step_size", "parameters", "variables"}},
    "connections": [...]}``.  Each variable has name, causality, variability,
    type, unit, start, description, and for outputs ``depends_on`` (direct
    feedthrough).  ``show=True`` also prints it (to ``file``, default stdout).

    Raises:
        SystemCheckError: the file cannot be read.
    """
    path = Path(ssp_or_fmu)
    if path.suffix.lower() == ".fmu":
        report = CheckReport()
        model = load_fmu_model(path, report)
        report.raise_if_problems()
        info = _model_info(model)
    else:
        spec = read_ssp(path)
        try:
            report = CheckReport()
            comps: dict[str, Any] = {}
            for c in spec.components:
                model = load_fmu_model(c.fmu_path, report, c.name) if c.fmu_path else None
                entry: dict[str, Any] = {
                    "source": c.source,
                    "step_size": c.step_size,
                    "parameters": {p.name: p.value for p in c.parameters},
                }
                if model is not None:
                    entry.update(_model_info(model))
                comps[c.name] = entry
            info = {
                "system": spec.name,
                "start_time": spec.start_time,
                "stop_time": spec.stop_time,
                "step_size": spec.step_size,
                "components": comps,
                "connections": [c.label for c in spec.connections],
                "problems": [str(p) for p in report.problems],
            }
        finally:
            spec.cleanup()
    if show:
        print(format_inspect(info), file=file or sys.stdout)
    return info


def _var_table(variables: list[dict[str, Any]], indent: str) -> list[str]:
    rows = [("name", "causality", "type", "unit", "start", "feedthrough")]
    for v in variables:
        dep = v.get("depends_on", "")
        if isinstance(dep, list):
            dep = " ".join(dep) if dep else "none"
        rows.append((v["name"], v["causality"], v["type"], v["unit"] or "", "" if v["start"] is None else str(v["start"]), dep))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return [indent + "  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in rows]


def format_inspect(info: dict[str, Any]) -> str:
    """Human-readable text for the dict returned by :func:`inspect`."""
    lines: list[str] = []
    if "system" in info:
        lines.append(f"system {info['system']}: start {info['start_time']} s, stop {info['stop_time']} s, "
                     f"base step {info['step_size']} s")
        for name, c in info["components"].items():
            step = f", step {c['step_size']} s" if c.get("step_size") else ""
            lines.append(f"component {name}: {c['source']}{step}")
            if c.get("parameters"):
                lines.append("  parameters: " + ", ".join(f"{k}={v!r}" for k, v in c["parameters"].items()))
            if "variables" in c:
                lines += _var_table(c["variables"], "  ")
        lines.append("connections:")
        lines += [f"  {c}" for c in info["connections"]]
        if info.get("problems"):
            lines.append("problems:")
            lines += [f"  {p}" for p in info["problems"]]
    else:
        lines.append(f"{info['fmu']}: model {info['model_name']} (FMI {info['fmi_version']}, {info['generation_tool']})")
        if info.get("description"):
            lines.append(f"  {info['description']}")
        lines += _var_table(info["variables"], "  ")
    return "\n".join(lines)


if __name__ == "__main__":  # pragma: no cover
    try:
        inspect(sys.argv[1], show=True)
    except SystemCheckError as e:
        sys.exit(str(e))
