"""SSP parameter bindings of our FMUs, taken from the parameter source."""
from __future__ import annotations

from typing import Any, Mapping

from master.ssp import ParameterValue, infer_type

from foundation import params as P


def adapter_bindings(adapter_cls: type, params: Mapping[str, Any], robot: str | None = None) -> list[ParameterValue]:
    """A value for every parameter-file-backed parameter of an adapter's FMU, taken from ``params``.

    With ``robot``, the adapter's renamed section (``robot.*``, start values from the A465) is re-pointed to
    ``robots.<robot>``, so the same FMU is bound to either robot. Parameters not in the file (initial
    states) are the caller's to add.
    """
    from fmus.adapter import MetadataProbe
    from fmus.ports import choice_index

    adapter = adapter_cls(MetadataProbe())
    values: list[ParameterValue] = []
    for spec in adapter.parameter_specs:
        key = spec.key
        if robot is not None:
            for prefix in adapter.parameter_rename:
                if key == prefix or key.startswith(prefix + "."):
                    key = f"robots.{robot}" + key[len(prefix):]
        value = P.get_by_key(params, key)
        if spec.element is not None:
            value = value[spec.element]
        if spec.choices is not None:  # the FMU takes the choice as an Integer (fmus/ports.py)
            value = choice_index(spec, value)
        values.append(ParameterValue(spec.name, infer_type(value), value, origin=f"parameter {key}"))
    return values
