"""SSP parameter bindings of our FMUs, generated from a block's typed parameters.

A block's FMU exposes exactly the leaves of its typed parameters (:func:`fmus.ports.parameter_scalars`); a
scenario builds each component's typed values once from its parameter file and binds every one of them, so
an SSP run never depends on an FMU's own defaults.
"""
from __future__ import annotations

from foundation.typed import Typed
from fmus.ports import parameter_scalars
from master.ssp import ParameterValue


def parameter_values(values: Typed, origin: str) -> list[ParameterValue]:
    """A binding for every parameter of the FMU whose typed parameters are ``values``; ``origin`` says where
    they came from (the parameter file) in messages."""
    return [ParameterValue(s.name, s.kind, s.start, origin=f"{origin} ({s.path})") for s in parameter_scalars(values)]
