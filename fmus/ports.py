"""FMI scalar variables of a block's typed parameters (:mod:`foundation.typed`): names, units, ranges.

A block's FMU exposes every leaf of its typed parameters as one FMI parameter per scalar: the field's dotted
path is the name (``robot.d1_m``, ``motor.gear_ratio``), a vector's elements are ``name[1]``, ``name[2]``, ...;
the unit comes from the field's name (:mod:`foundation.units`), the description, range and choices from its
declaration. A string field with choices becomes an Integer parameter whose description documents its values
(``law.variant``: ``1 = baseline, 2 = proposed``; SSP engines such as OMSimulator take no String parameters),
its ``min``/``max`` ``1`` and the number of choices. The same table gives the SSP bindings of a scenario
(``coopfmu.bindings``) and rebuilds the typed values from the FMU's parameter values (:func:`typed_from_scalars`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

from foundation.typed import FieldError, FieldInfo, Typed, describe, rebuild
from foundation.units import UNIT_TOKENS, base_unit, unit_from_key  # noqa: F401  (the FMUs' units)


@dataclass(frozen=True)
class ScalarSpec:
    """One FMI scalar bound to one leaf (or one vector element) of a block's typed parameters."""

    name: str              # FMI name, structured: "motor.gear_ratio", "robot.I2_kg_m2[2]"
    path: str              # the typed field's dotted path, e.g. "robot.I2_kg_m2"
    element: int | None    # vector element (0-based), or None for a scalar leaf
    kind: str              # "Real" | "Integer" | "Boolean" | "String"
    start: Any
    unit: str
    description: str
    minimum: float | None  # the field's range as FMI min/max (an open end is written as its bound)
    maximum: float | None
    #: a choice among strings as an Integer: value k stands for ``choices[k - 1]``
    choices: tuple[str, ...] | None = None


def documented(choices: tuple[str, ...]) -> str:
    """The Integer values of a choice as its FMU documents them: ``1 = baseline, 2 = proposed``."""
    return ", ".join(f"{k} = {c}" for k, c in enumerate(choices, start=1))


def _choice_scalar(info: FieldInfo) -> ScalarSpec:
    """A string field with choices as an Integer FMI parameter, its values documented in its description."""
    return ScalarSpec(info.path, info.path, None, "Integer", info.choices.index(info.default) + 1, "",
                      f"{info.description} ({documented(info.choices)})", 1, len(info.choices), info.choices)


def choice_value(spec: ScalarSpec, value: Any) -> str:
    """The choice an Integer ``value`` of ``spec`` stands for.

    Raises:
        FieldError: naming the FMI variable and its documented values.
    """
    if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= len(spec.choices):
        raise FieldError(spec.name, value, f"is not one of its documented values ({documented(spec.choices)})")
    return spec.choices[value - 1]


def parameter_scalars(values: Typed) -> list[ScalarSpec]:
    """The FMI scalars of every leaf of ``values`` (a typed value: its values are the start values)."""
    specs: list[ScalarSpec] = []
    for info in describe(values):
        if info.choices is not None:
            specs.append(_choice_scalar(info))
        elif info.size is None:
            specs.append(ScalarSpec(info.path, info.path, None, info.kind, info.default, info.unit,
                                    info.description, info.minimum, info.maximum))
        else:
            specs += [ScalarSpec(f"{info.path}[{i + 1}]", info.path, i, info.kind, v, info.unit, info.description,
                                 info.minimum, info.maximum) for i, v in enumerate(info.default)]
    return specs


def typed_from_scalars(template: Typed, specs: list[ScalarSpec], values: Mapping[str, Any]) -> Typed:
    """``template`` with the FMI parameter values ``values`` (by FMI name) of ``specs`` applied.

    Raises:
        FieldError: naming the FMI variable (``motor.gear_efficiency``, ``gains.K_R_N_m_s_per_rad``).
    """
    by_path: dict[str, Any] = {}
    for s in specs:
        if s.choices is not None:
            by_path[s.path] = choice_value(s, values[s.name])
        elif s.element is None:
            by_path[s.path] = values[s.name]
        else:
            by_path.setdefault(s.path, []).append(values[s.name])
    return rebuild(template, by_path)


__all__ = ["ScalarSpec", "parameter_scalars", "typed_from_scalars", "choice_value", "documented", "FieldError",
           "unit_from_key", "base_unit", "UNIT_TOKENS"]
