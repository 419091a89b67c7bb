"""Typed parameters: what a block is built from, declared once with its unit, range or choices and meaning.

A block's parameters are a frozen dataclass deriving from :class:`Typed` (Pinocchio's ``Model``: a constant
description built once and passed down). Each field is declared with :func:`param` (a number, flag, string
or vector of numbers) or :func:`group` (a nested typed value); its **unit is in its name**
(:mod:`foundation.units`), its range or choices and its description stand next to it, and its default is the
block's own nominal value (the start value of the block's FMU). Construction normalizes and checks every
field (finite numbers, ranges, choices, vector lengths, :meth:`Typed.check_consistency` for rules that join
fields) and raises :class:`FieldError` naming the field.

Two readers build typed values from names:

* :class:`ParameterReader` from a scenario's nested parameter values (``foundation/data/<scenario>.toml``):
  errors name the file and the dotted key, and the reader records which keys it read;
* :func:`rebuild` from values by dotted field path (an FMU's parameters): errors name the path.

:func:`describe` gives every leaf of a typed class as data (kind, unit, min, max, choices, description), e.g.
for a model description's ``min``/``max``. This module imports nothing of the project above ``foundation``.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Iterator, Mapping

from .params import ParameterError
from .units import unit_from_key

__all__ = ["Range", "POSITIVE", "NON_NEGATIVE", "Spec", "param", "group", "Typed", "FieldError", "FieldInfo",
           "describe", "choices_of", "rebuild", "ParameterReader"]

_SPEC = "coopfmu.typed"


@dataclass(frozen=True)
class Range:
    """An interval of allowed numbers; ``None`` is unbounded. ``str`` gives ``> 0``, ``>= 0`` or ``(0, 1]``."""

    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False

    def contains(self, value: float) -> bool:
        if self.low is not None and not (value > self.low if self.low_open else value >= self.low):
            return False
        return self.high is None or (value < self.high if self.high_open else value <= self.high)

    def __str__(self) -> str:
        if self.high is None:
            return f"{'>' if self.low_open else '>='} {self.low:g}"
        if self.low is None:
            return f"{'<' if self.high_open else '<='} {self.high:g}"
        return f"{'(' if self.low_open else '['}{self.low:g}, {self.high:g}{')' if self.high_open else ']'}"


POSITIVE = Range(0.0, low_open=True)
NON_NEGATIVE = Range(0.0)


@dataclass(frozen=True)
class Spec:
    """What a field declares beside its name and default: its meaning and the values it may take."""

    description: str
    range: Range | None = None
    choices: tuple[str, ...] | None = None


def param(default: Any, description: str, range: Range | None = None,
          choices: tuple[str, ...] | None = None) -> Any:
    """A field of a typed value: ``default`` (the block's nominal value; its type is the field's type, a tuple
    for a vector), what it is, and its allowed range (numbers, per element of a vector) or choices (strings)."""
    if choices is not None and default not in choices:
        raise ValueError(f"default {default!r} is not one of its choices {choices}")
    return dataclasses.field(default=default, metadata={_SPEC: Spec(description, range, choices)})


def group(default: "Typed", description: str) -> Any:
    """A nested typed value (its fields' names are prefixed with this field's name)."""
    return dataclasses.field(default=default, metadata={_SPEC: Spec(description)})


class FieldError(ValueError):
    """A field's value is of the wrong kind, out of range, not a choice, or breaks a rule joining fields.

    ``path`` is the field's dotted path inside the typed value that raised; ``reason`` reads after
    ``"<name> = <value> "``; ``related`` names other fields of the rule (their names and values are
    appended by whoever reports it, in its own names)."""

    def __init__(self, path: str, value: Any, reason: str, related: tuple[str, ...] = ()):
        super().__init__(f"{path} = {value!r} {reason}" + "".join(f" {r}" for r in related))
        self.path, self.value, self.reason, self.related = path, value, reason, related

    def within(self, prefix: str) -> "FieldError":
        return FieldError(f"{prefix}.{self.path}", self.value, self.reason,
                          tuple(f"{prefix}.{r}" for r in self.related))


def _spec(f: dataclasses.Field) -> Spec:
    return f.metadata[_SPEC]


def _number(value: Any, default: Any, name: str) -> float | int:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise FieldError(name, value, f"is not a number (expected {type(default).__name__})")
    if isinstance(default, int):
        if isinstance(value, float) and not value.is_integer():
            raise FieldError(name, value, "is not an integer")
        return int(value)
    value = float(value)
    if not math.isfinite(value):
        raise FieldError(name, value, "is not finite")
    return value


def _normalize(value: Any, default: Any, name: str) -> Any:
    """``value`` with the type of ``default`` (ints become floats for a float field, sequences tuples)."""
    if isinstance(default, Typed):
        if not isinstance(value, type(default)):
            raise FieldError(name, value, f"is not a {type(default).__name__}")
        return value
    if isinstance(default, tuple):
        if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != len(default):
            raise FieldError(name, value, f"is not a vector of {len(default)} values")
        return tuple(_number(v, default[0], f"{name}[{i + 1}]") for i, v in enumerate(value))
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise FieldError(name, value, "is not true or false")
        return value
    if isinstance(default, str):
        if not isinstance(value, str):
            raise FieldError(name, value, "is not a string")
        return value
    return _number(value, default, name)


def _check(value: Any, spec: Spec, name: str) -> None:
    if spec.choices is not None and value not in spec.choices:
        raise FieldError(name, value, f"is not one of {spec.choices}")
    if spec.range is not None:
        for v in (value if isinstance(value, tuple) else (value,)):
            if not spec.range.contains(v):
                unit = unit_from_key(name)
                raise FieldError(name, value, f"is out of range (expected {spec.range}"
                                              f"{'' if unit == '1' else ' ' + unit})")


class Typed:
    """Base of the typed parameter classes (frozen dataclasses): fields normalized and checked on construction."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = _normalize(getattr(self, f.name), f.default, f.name)
            _check(value, _spec(f), f.name)
            object.__setattr__(self, f.name, value)
        self.check_consistency()

    def check_consistency(self) -> None:
        """Rules that join fields (raise :class:`FieldError` with ``related``); none by default."""


@dataclass(frozen=True)
class FieldInfo:
    """One leaf of a typed class as data (a vector is one leaf of ``size`` elements)."""

    path: str
    kind: str                   # "Real" | "Integer" | "Boolean" | "String"
    size: int | None            # elements of a vector, None for a scalar
    unit: str
    description: str
    minimum: float | None       # the range's ends (FMI min/max); ``range`` says whether they are included
    maximum: float | None
    range: Range | None
    choices: tuple[str, ...] | None
    default: Any


def _kind(value: Any) -> str:
    value = value[0] if isinstance(value, tuple) else value
    if isinstance(value, bool):
        return "Boolean"
    return {int: "Integer", float: "Real", str: "String"}[type(value)]


def describe(cls_or_value: Any, prefix: str = "") -> list[FieldInfo]:
    """Every leaf of a typed class (with its defaults) or value, in declaration order, nested paths dotted."""
    out: list[FieldInfo] = []
    for f in dataclasses.fields(cls_or_value):
        value = getattr(cls_or_value, f.name) if isinstance(cls_or_value, Typed) else f.default
        path, spec = f"{prefix}{f.name}", _spec(f)
        if isinstance(value, Typed):
            out += describe(value, path + ".")
            continue
        r = spec.range
        out.append(FieldInfo(path, _kind(value), len(value) if isinstance(value, tuple) else None,
                             unit_from_key(f.name) if _kind(value) == "Real" else "", spec.description,
                             None if r is None else r.low, None if r is None else r.high, r, spec.choices, value))
    return out


def choices_of(cls: type | None, field: str) -> tuple[str, ...] | None:
    """The choices declared for ``field`` of typed class ``cls`` (None: no class, no such field, no choices)."""
    for f in dataclasses.fields(cls) if cls is not None else ():
        if f.name == field:
            return _spec(f).choices
    return None


def rebuild(template: "Typed", values: Mapping[str, Any], prefix: str = "") -> "Typed":
    """``template`` with the leaves named in ``values`` (dotted paths as :func:`describe` gives) replaced.

    Raises:
        FieldError: with the full dotted path of the field that is wrong.
    """
    changes: dict[str, Any] = {}
    for f in dataclasses.fields(template):
        path, current = f"{prefix}{f.name}", getattr(template, f.name)
        if isinstance(current, Typed):
            changes[f.name] = rebuild(current, values, path + ".")
        elif path in values:
            changes[f.name] = values[path]
    try:
        return dataclasses.replace(template, **changes)
    except FieldError as exc:
        raise exc.within(prefix[:-1]) if prefix else exc from None


def _split(path: str) -> tuple[str, int | None, str]:
    """``"a[2].b"`` -> ``("a", 1, "b")``: the first field, its 0-based element (or None), the rest."""
    head, _, rest = path.partition(".")
    field, bracket, index = head.partition("[")
    return field, (int(index.rstrip("]")) - 1 if bracket else None), rest


def _renamed(path: str, names: Mapping[str, str]) -> str:
    field, element, rest = _split(path)
    return names.get(field, field) + ("" if element is None else f"[{element + 1}]") + (f".{rest}" if rest else "")


def _value_at(raw: Mapping[str, Any], path: str) -> Any:
    field, element, _ = _split(path)
    value = raw.get(field)
    return value[element] if element is not None and isinstance(value, (list, tuple)) else value


class ParameterReader:
    """Builds typed values from a scenario's nested parameter values, each field from one dotted key.

    Errors are :class:`foundation.params.ParameterError` naming the source file and the key; :attr:`read_keys`
    records every key read, so a scenario can refuse a key that no typed value uses (:meth:`unread`).
    """

    def __init__(self, values: Mapping[str, Any], source: str):
        self.values, self.source = values, source
        self.read_keys: set[str] = set()

    def value(self, key: str) -> Any:
        node: Any = self.values
        for part in key.split("."):
            if not isinstance(node, Mapping) or part not in node:
                raise ParameterError(f"{self.source}: missing parameter {key!r}")
            node = node[part]
        self.read_keys.add(key)
        return node

    def take(self, cls: type, section: str | None, keys: Mapping[str, str] | None = None,
             given: Mapping[str, Any] | None = None) -> Any:
        """``cls`` built from the keys ``<section>.<field>`` (or ``keys[field]``), fields in ``given`` as given.

        Every field not given must be in the file: a block never silently takes its own default.
        """
        keys, given = dict(keys or {}), dict(given or {})
        names: dict[str, str] = {}
        raw: dict[str, Any] = {}
        for f in dataclasses.fields(cls):
            if f.name in given:
                raw[f.name], names[f.name] = given[f.name], f.name
                continue
            names[f.name] = keys.get(f.name) or (f"{section}.{f.name}" if section else f.name)
            raw[f.name] = self.value(names[f.name])
        try:
            return cls(**raw)
        except FieldError as exc:
            raise ParameterError(self.message(exc, names, raw)) from None

    def replace(self, template: Typed, section: str) -> Any:
        """``template`` (e.g. a block's own defaults) with every leaf of the file's ``section`` applied: a key
        ``<section>.<path>`` sets the field ``<path>`` (nested: ``<section>.motor.gear_ratio``); a key that is
        no field of ``template`` is an error."""
        leaves_ = {path: self.value(f"{section}.{path}") for path in self._section_leaves(section)}
        known = {info.path for info in describe(template)}
        unknown = sorted(set(leaves_) - known)
        if unknown:
            raise ParameterError(f"{self.source}: {section}.{unknown[0]} is not a parameter of "
                                 f"{type(template).__name__} (its parameters: {', '.join(sorted(known))})")
        try:
            return rebuild(template, leaves_)
        except FieldError as exc:
            raise ParameterError(f"{self.source}: {section}.{exc}") from None

    def _section_leaves(self, section: str) -> list[str]:
        node = self.value(section)
        self.read_keys.discard(section)
        if not isinstance(node, Mapping):
            raise ParameterError(f"{self.source}: {section} is not a section")
        return [k for k in _walk(node, "")]

    def checked(self, cls: type, field: str, key: str) -> Any:
        """The value of ``key`` checked as field ``field`` of typed class ``cls`` would check it (for a key
        that feeds the field only in some configurations, e.g. the squeeze of a sensing mode not chosen)."""
        f = next(f for f in dataclasses.fields(cls) if f.name == field)
        value = self.value(key)
        try:
            value = _normalize(value, f.default, field)
            _check(value, _spec(f), field)
        except FieldError as exc:
            raise ParameterError(self.message(exc, {field: key}, {field: value})) from None
        return value

    def message(self, exc: FieldError, names: Mapping[str, str], raw: Mapping[str, Any]) -> str:
        """``exc`` in the file's names: ``<source>: <key> = <value> <reason>[ <key> = <value>]``."""
        text = f"{self.source}: {_renamed(exc.path, names)} = {exc.value!r} {exc.reason}"
        for other in exc.related:
            text += f" {_renamed(other, names)} = {_value_at(raw, other)!r}"
        return text

    def unread(self, ignore: tuple[str, ...] = ()) -> list[str]:
        """The leaves of the values that no :meth:`value`/:meth:`take` read (besides the ``ignore`` keys)."""
        return [k for k in _walk(self.values, "") if k not in self.read_keys and k not in ignore]


def _walk(node: Mapping[str, Any], prefix: str) -> Iterator[str]:
    """The dotted keys of the leaves below ``node``."""
    for k, v in node.items():
        if isinstance(v, Mapping):
            yield from _walk(v, f"{prefix}{k}.")
        else:
            yield f"{prefix}{k}"
