"""The project's one place where values meet the four FMI scalar types.

Every layer that turns text into a value, checks a value against a declared type or names the
type of a value uses these functions: the parameter loader (TOML overrides), the FMU port
tables (start values), the SSP reader/writer (``ssv:Real`` ...) and the master (bindings and
``--param`` overrides).

* :func:`infer_type` -- FMI type name of a Python value (``True`` -> ``"Boolean"``).
* :func:`parse_typed` -- text of a declared type (an SSP ``value`` attribute) -> value.
* :func:`parse_literal` -- text of no declared type (a command line ``KEY=VALUE``) -> value,
  in TOML syntax; a bare word is a string.
* :func:`coerce` -- value -> checked value of a declared type (``1`` for a Real -> ``1.0``).
* :func:`format_value` -- value -> text that :func:`parse_typed` reads back exactly.
* :func:`is_finite_number` -- whether a value is a finite Real or Integer (not a bool): a figure.

Errors are :class:`ValueTypeError` (a ``TypeError`` and a ``ValueError``) whose message starts with ``where``.
This module imports nothing of the project, so FMUs can ship it.
"""

from __future__ import annotations

import math
import re
import tomllib
from typing import Any

FMI_TYPES = ("Real", "Integer", "Boolean", "String")

# Python type name of each FMI type, for messages phrased in Python terms (parameter files).
PYTHON_TYPE_NAMES = {"Real": "float", "Integer": "int", "Boolean": "bool", "String": "str"}

_EXPECTED = {"Real": "a number", "Integer": "an integer", "Boolean": "true/false", "String": "a string"}
_BARE_WORD = re.compile(r"[A-Za-z_][A-Za-z0-9_\-]*")


class ValueTypeError(TypeError, ValueError):
    """A value or a text does not fit its FMI type.

    The message is ``f"{where}: {reason}"``. ``reason`` alone serves callers that locate the
    problem themselves; ``fmi_type`` is the type expected (``None`` when none was declared) and
    ``value`` what was given, for callers that phrase their own message.
    """

    def __init__(self, reason: str, where: str, fmi_type: str | None, value: Any):
        super().__init__(f"{where}: {reason}")
        self.reason = reason
        self.where = where
        self.fmi_type = fmi_type
        self.value = value


def _check_type_name(type_: str, where: str, value: Any) -> None:
    if type_ not in FMI_TYPES:
        raise ValueTypeError(f"variables of type {type_} cannot be set (supported: {', '.join(FMI_TYPES)})",
                             where, type_, value)


def infer_type(value: Any, where: str = "value") -> str:
    """FMI type name of a Python value (bool before int: bool is an int subclass)."""
    if isinstance(value, bool):
        return "Boolean"
    if isinstance(value, int):
        return "Integer"
    if isinstance(value, float):
        return "Real"
    if isinstance(value, str):
        return "String"
    raise ValueTypeError(f"cannot map {value!r} ({type(value).__name__}) to an FMI type "
                         f"({', '.join(FMI_TYPES)})", where, None, value)


def is_finite_number(value: Any) -> bool:
    """Whether ``value`` is a finite int or float and not a bool (a summary figure that can be drawn or compared)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _parse_bool(text: str) -> bool:
    t = text.strip().lower()
    if t in ("true", "1"):
        return True
    if t in ("false", "0"):
        return False
    raise ValueError(f"{text!r} is not a boolean (true/false/1/0)")


_PARSERS = {"Real": float, "Integer": int, "Boolean": _parse_bool, "String": str}


def parse_typed(text: str | None, type_: str, where: str = "value") -> Any:
    """The value of ``text`` read as FMI type ``type_`` (Boolean: true/false/1/0, any case)."""
    _check_type_name(type_, where, text)
    if text is None:
        raise ValueTypeError("missing value", where, type_, text)
    try:
        return _PARSERS[type_](text)
    except ValueError as e:
        raise ValueTypeError(str(e), where, type_, text) from None


def parse_literal(text: str, where: str = "value") -> Any:
    """One value written in TOML syntax (``1``, ``2.5e-3``, ``true``, ``"a b"``, ``[1, 2]``);
    a bare word (``proposed``) is taken as a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        if _BARE_WORD.fullmatch(text):
            return text
        raise ValueTypeError(f"cannot parse value {text!r} (use TOML syntax)", where, None, text) from None


def _fits(value: Any, type_: str) -> Any:
    """``value`` converted to ``type_``, or ``None`` when it does not fit without loss."""
    if type_ == "Real":
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
    elif type_ == "Integer":
        # a count or an index: an integral float (1.0 from a master) is accepted, 1.5 is not
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        if isinstance(value, float) and value.is_integer():
            return int(value)
    elif type_ == "Boolean":
        if isinstance(value, bool):
            return value
        if isinstance(value, int) and value in (0, 1):
            return bool(value)
    elif type_ == "String" and isinstance(value, str):
        return value
    return None


def coerce(value: Any, type_: str, where: str = "value") -> Any:
    """``value`` as a checked value of FMI type ``type_``; raises :class:`ValueTypeError` naming ``where``.

    Real takes any non-bool number; Integer an int or an integral float; Boolean a bool or 0/1;
    String only a str. Nothing is parsed from text here: text goes through :func:`parse_typed`.
    """
    _check_type_name(type_, where, value)
    converted = _fits(value, type_)
    if converted is None:
        raise ValueTypeError(f"expected {_EXPECTED[type_]} for a {type_} variable, got {value!r}",
                             where, type_, value)
    return converted


def format_value(value: Any, type_: str) -> str:
    """Text of ``value`` as FMI type ``type_`` that :func:`parse_typed` reads back exactly (Real: ``repr``)."""
    if type_ == "Real":
        return repr(float(value))
    if type_ == "Integer":
        return str(int(value))
    if type_ == "Boolean":
        return "true" if value else "false"
    return str(value)
