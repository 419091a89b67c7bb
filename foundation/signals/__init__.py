"""Signal-name tables of the scenarios' systems, shared by the FMU adapters, the SSP systems, the monolithic
references and the plots, so that a reference column and a co-simulation column of the same signal have the
same name (``component.variable``).

Each block's outputs are declared once, as a table of :class:`Output` (in the order of its FMU's output
variables): the FMU adapter makes its output ports from it and fills them from the block's values, and a
reference records the same values under the same names in the same order (:func:`row`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable, Mapping, Sequence

import numpy as np


#: the dtype object of native float64 arrays (a singleton: compared by identity)
_FLOAT64 = np.dtype(np.float64)


def column(component: str, variable: str) -> str:
    """The recorded column of ``variable`` of ``component``: ``plant_A465.q[1]``."""
    return f"{component}.{variable}"


@dataclass(frozen=True)
class Output:
    """One output of a block: its key in the block's values, its FMI variables (one per element, a scalar has
    one), their SI unit and descriptions."""

    key: str
    names: tuple[str, ...]
    unit: str
    descriptions: tuple[str, ...]

    @classmethod
    def scalar(cls, name: str, unit: str, description: str) -> "Output":
        return cls(name, (name,), unit, (description,))

    @classmethod
    def vector(cls, key: str, names: Sequence[str], labels: Sequence[Any], unit: str, description: str) -> "Output":
        """One variable per element: ``description`` with ``{}`` replaced by each element's label."""
        return cls(key, tuple(names), unit, tuple(description.format(label) for label in labels))


def names(table: Iterable[Output]) -> list[str]:
    """The FMI variable names of a table of outputs, in order."""
    return [n for output in table for n in output.names]


def _layout_of(table: Iterable[Output]) -> tuple[tuple[str, ...], tuple[tuple[str, bool], ...]]:
    """A table's variable names and, per output, (key, whether it has one variable)."""
    table = tuple(table)
    return tuple(names(table)), tuple((output.key, len(output.names) == 1) for output in table)


#: the layout of each table given as a tuple (every table of this package), made once: an FMU adapter's outputs go
#: through it at every read. Keyed by identity (the table kept with its layout): hashing a table of frozen
#: dataclasses costs more than the layout it finds
_layouts: dict[int, tuple[tuple, tuple[tuple[str, ...], tuple[tuple[str, bool], ...]]]] = {}


def _laid_out(table: Iterable[Output]) -> tuple[tuple[str, ...], tuple[tuple[str, bool], ...]]:
    entry = _layouts.get(id(table))
    if entry is not None and entry[0] is table:
        return entry[1]
    if not isinstance(table, tuple):
        return _layout_of(table)
    layout = _layout_of(table)
    _layouts[id(table)] = (table, layout)
    return layout


def _floats(layout: tuple[tuple[str, bool], ...], values: Mapping[str, Any]) -> list[float]:
    out: list[float] = []
    for key, single in layout:
        v = values[key]
        if type(v) is np.ndarray and v.dtype is _FLOAT64 and v.ndim == 1:  # else the general path, as exact
            out.extend(v.tolist())  # the same Python floats as float() of each element, in one call
        elif single and (type(v) is float or type(v) is np.float64):  # a block's scalars: no checks to make
            out.append(float(v))
        elif single and not isinstance(v, (list, tuple)) and getattr(v, "ndim", 0) == 0:
            out.append(float(v))
        else:
            out.extend(map(float, v))
    return out


def row(table: Iterable[Output], values: Mapping[str, Any]) -> list[float]:
    """The values of a table's variables, in order, as Python floats, from ``values`` keyed by output key (a
    vector's values as a sequence)."""
    return _floats(_laid_out(table)[1], values)


def named(table: Iterable[Output], values: Mapping[str, Any]) -> dict[str, float]:
    """``{variable name: value}`` of a table's variables (see :func:`row`)."""
    variables, layout = _laid_out(table)
    return dict(zip(variables, _floats(layout, values)))
