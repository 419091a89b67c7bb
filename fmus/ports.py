"""FMI scalar variables derived from the parameter source: names, SI units, descriptions.

Parameter keys carry their unit as a suffix of unit tokens, ``per`` separating numerator and
denominator: ``d1_m`` -> "m", ``I2_kg_m2`` -> "kg.m2", ``K_R_N_m_s_per_rad`` -> "N.m.s/rad",
``mu_T_per_N_s`` -> "1/(N.s)", ``gear_ratio`` -> "1". Descriptions are the comments written beside
the keys in the TOML file, so the FMU, the docs and the loader read one source. A string parameter with a
fixed set of values (``foundation.params.choices``) becomes an Integer parameter whose description lists
the values (``1 = baseline, 2 = proposed``).
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping

from foundation import params as P
from foundation.values import infer_type

UNIT_TOKENS = {"m", "m2", "s", "s2", "kg", "N", "rad", "A", "V", "ohm", "H"}


def unit_from_key(key: str) -> str:
    """SI unit encoded in the last part of a parameter key (see module docstring)."""
    tokens = key.split(".")[-1].split("_")
    num: list[str] = []
    den: list[str] = []
    k = len(tokens) - 1
    tail: list[str] = []
    while k >= 1 and (tokens[k] in UNIT_TOKENS or (tokens[k] == "per" and tail)):
        tail.insert(0, tokens[k])
        k -= 1
    if "per" in tail:
        i = tail.index("per")
        num, den = tail[:i], tail[i + 1:]
    else:
        num = tail
    if not num and not den:
        return "1"
    top = ".".join(num) if num else "1"
    if not den:
        return top
    bottom = ".".join(den)
    return f"{top}/({bottom})" if len(den) > 1 else f"{top}/{bottom}"


# SI base-unit exponents of each unit token (FMI 2.0 BaseUnit attributes)
_BASE = {"m": {"m": 1}, "m2": {"m": 2}, "s": {"s": 1}, "s2": {"s": 2}, "kg": {"kg": 1},
         "N": {"kg": 1, "m": 1, "s": -2}, "rad": {"rad": 1}, "A": {"A": 1},
         "V": {"kg": 1, "m": 2, "s": -3, "A": -1}, "ohm": {"kg": 1, "m": 2, "s": -3, "A": -2},
         "H": {"kg": 1, "m": 2, "s": -2, "A": -2}}


def base_unit(unit: str) -> dict[str, int]:
    """SI exponents of a unit written as by :func:`unit_from_key` ("N.m.s/rad" -> kg m2 s-1 rad-1)."""
    if unit in ("", "1"):
        return {}
    top, _, bottom = unit.partition("/")
    exponents: dict[str, int] = {}

    def add(tokens: str, sign: int) -> None:
        for token in tokens.strip("()").split("."):
            if token in ("", "1"):
                continue
            if token not in _BASE:
                raise ValueError(f"unit {unit!r}: unknown token {token!r}")
            for base, e in _BASE[token].items():
                exponents[base] = exponents.get(base, 0) + sign * e

    add(top, 1)
    add(bottom, -1)
    return {k: v for k, v in exponents.items() if v}


_COMMENT = re.compile(r"^\s*([A-Za-z0-9_]+)\s*=\s*(.*?)\s*#\s*(.+?)\s*$")
_SECTION = re.compile(r"^\s*\[([^\]]+)\]\s*(?:#\s*(.+))?$")


def toml_comments(path: Path) -> dict[str, str]:
    """``{"robots.A465.d1_m": "floor to shoulder [S4,S5]", ...}`` from the comments in a TOML file."""
    comments: dict[str, str] = {}
    section = ""
    for line in Path(path).read_text(encoding="utf-8").splitlines():
        m = _SECTION.match(line)
        if m:
            section = m.group(1).strip()
            continue
        m = _COMMENT.match(line)
        if m and not line.lstrip().startswith("#"):
            comments[f"{section}.{m.group(1)}" if section else m.group(1)] = m.group(3)
    return comments


@dataclass(frozen=True)
class ScalarSpec:
    """One FMI scalar bound to one leaf (or one list element) of the parameter dict."""

    name: str            # FMI name, structured: "robot.motor.gear_ratio", "robot.I2_kg_m2[2]"
    key: str             # dotted key in the parameter dict, e.g. "robots.A465.motor.gear_ratio"
    element: int | None  # list element (0-based), or None for a scalar leaf
    kind: str            # "Real" | "Integer" | "Boolean" | "String"
    start: Any
    unit: str
    description: str
    #: a choice among strings (``controller.variant``) as an Integer: value k is ``choices[k - 1]``
    choices: tuple[str, ...] | None = None


def choice_index(spec: ScalarSpec, value: str) -> int:
    """The Integer value of the choice ``value`` (1-based: ``choices[k - 1]``)."""
    if value not in spec.choices:
        raise ValueError(f"{spec.name}: {value!r} is not one of {spec.choices}")
    return spec.choices.index(value) + 1


def choice_value(spec: ScalarSpec, index: Any) -> str:
    """The string an Integer choice ``index`` stands for; ValueError naming the documented values otherwise."""
    if isinstance(index, bool) or not isinstance(index, int) or not 1 <= index <= len(spec.choices):
        raise ValueError(f"FMU parameter {spec.name} = {index!r}: expected {_documented(spec.choices)}")
    return spec.choices[index - 1]


def _documented(choices: tuple[str, ...]) -> str:
    return ", ".join(f"{k} = {c}" for k, c in enumerate(choices, start=1))


def _as_choice(spec: ScalarSpec) -> ScalarSpec:
    """A String parameter with a fixed set of values as an Integer one (SSP engines such as OMSimulator take
    no String parameters); its description documents the values."""
    choices = P.choices(spec.key)
    if spec.kind != "String" or choices is None:
        return spec
    description = f"{spec.description} ({_documented(choices)})" if spec.description else _documented(choices)
    return ScalarSpec(spec.name, spec.key, spec.element, "Integer", choices.index(spec.start) + 1, "", description,
                      choices)


def parameter_scalars(params: Mapping[str, Any], keys: Iterable[str], comments: Mapping[str, str],
                      rename: Mapping[str, str] | None = None) -> list[ScalarSpec]:
    """FMI scalars for every leaf under each dotted key prefix in ``keys``.

    ``rename`` maps a key prefix to the FMI name prefix (e.g. ``{"robots.A465": "robot"}``), so that
    one FMU serves both robots: the SSP binds the other robot's values to the same names.
    """
    rename = dict(rename or {})
    specs: list[ScalarSpec] = []

    def fmi_name(key: str) -> str:
        for prefix, new in rename.items():
            if key == prefix or key.startswith(prefix + "."):
                return new + key[len(prefix):]
        return key

    def walk(node: Any, key: str) -> None:
        if isinstance(node, Mapping):
            for k, v in node.items():
                walk(v, f"{key}.{k}")
            return
        description = comments.get(key, "")
        unit = unit_from_key(key)
        if isinstance(node, list):
            for i, v in enumerate(node):
                kind = infer_type(v)
                specs.append(ScalarSpec(f"{fmi_name(key)}[{i + 1}]", key, i, kind, v,
                                        unit if kind == "Real" else "", description))
        else:
            kind = infer_type(node)
            specs.append(ScalarSpec(fmi_name(key), key, None, kind, node, unit if kind == "Real" else "",
                                    description))

    for key in keys:
        node: Any = params
        for part in key.split("."):
            node = node[part]
        walk(node, key)
    return [_as_choice(spec) for spec in specs]
