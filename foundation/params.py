"""A scenario's parameter file: read its TOML once, apply overrides and named sets, keep every value's type.

A scenario's values live in exactly one place (``foundation/data/<scenario>.toml``); the scenario builds
its blocks' typed parameters from what :func:`load` returns (``Scenario.load_params``), and the ranges and
choices are checked there, by the typed field each key feeds (:mod:`foundation.typed`), not here.
Keys carry their SI unit (``mass_kg``, ``sample_time_s``). Overrides use dotted keys and TOML
values, e.g. ``robots.A465.gains.K_R_N_m_s_per_rad=[12, 15, 10]`` or ``object.mass_kg=0.5``.

Named sets (``[presets."<key>".<name>]``): a string parameter ``<key>`` selects one of its named sets,
whose ``"<dotted key>" = value`` entries replace the file's values when the set is chosen (the set named
like the file's own default is empty: the values as written). E.g. ``controller.gains = "robust"`` applies
``[presets."controller.gains".robust]`` (spec §5.6 G-robust). An override of a leaf the set also writes
wins over the set.
"""
from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any, Iterable, Mapping

from . import values

DATA_DIR = Path(__file__).resolve().parent / "data"


class ParameterError(ValueError):
    """A parameter is unknown, of the wrong type or outside its valid range."""


def scenario_file(scenario: str) -> Path:
    """Path of a parameter file by its stem (``circle`` or ``uncertain_length``; a scenario's
    :attr:`parameter_file`)."""
    path = DATA_DIR / f"{scenario}.toml"
    if not path.is_file():
        known = sorted(p.stem for p in DATA_DIR.glob("*.toml"))
        raise ParameterError(f"unknown scenario {scenario!r}: no parameter file {path} (known: {known})")
    return path


def load(scenario: str = "circle", overrides: Mapping[str, Any] | Iterable[str] | None = None,
         path: Path | None = None) -> dict[str, Any]:
    """Load a scenario's parameter file and apply overrides and named sets (types are kept, not ranges:
    ``Scenario.load_params`` checks them through the typed values).

    Args:
        scenario: the parameter file's stem: ``foundation/data/<scenario>.toml`` unless ``path`` is given.
        overrides: ``{"object.mass_kg": 0.5}`` or ``["object.mass_kg=0.5", ...]``; every key must
            already exist in the file and keep its type.
        path: explicit parameter file.

    Returns:
        A fresh nested dict (safe to mutate).

    Raises:
        ParameterError: naming the file and the dotted key that is unknown or mistyped.
    """
    path = Path(path) if path is not None else scenario_file(scenario)
    try:
        params = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{path}: not valid TOML: {exc}") from exc
    explicit = _normalize_overrides(overrides)
    for key, value in explicit.items():
        set_by_key(params, key, value, source=str(path))
    _apply_presets(params, set(explicit), str(path))
    return params


PRESETS = "presets"


def _apply_presets(params: dict[str, Any], explicit: set[str], source: str) -> None:
    """Apply the named set each ``presets`` selector chooses (an explicitly overridden leaf keeps its value)
    and remove the ``presets`` section: what is returned holds the values in force, each key once."""
    for selector, sets in params.pop(PRESETS, {}).items():
        for name, entries in sets.items():  # every set must name existing keys with values of their type
            for key, value in entries.items():
                _coerce(get_by_key(params, key), value, key, f"{source} [{PRESETS}.\"{selector}\".{name}]")
        chosen = get_by_key(params, selector)
        if chosen not in sets:
            raise ParameterError(f"{source}: {selector} = {chosen!r} is not one of {sorted(sets)} "
                                 f"(the sets [{PRESETS}.\"{selector}\".<name>])")
        for key, value in sets[chosen].items():
            if key not in explicit:
                set_by_key(params, key, value, source=f"{source} [{PRESETS}.\"{selector}\".{chosen}]")


def _normalize_overrides(overrides: Mapping[str, Any] | Iterable[str] | None) -> dict[str, Any]:
    if overrides is None:
        return {}
    if isinstance(overrides, Mapping):
        return dict(overrides)
    result: dict[str, Any] = {}
    for item in overrides:
        if "=" not in item:
            raise ParameterError(f"override {item!r} is not of the form key=value")
        key, text = item.split("=", 1)
        result[key.strip()] = parse_value(text.strip(), key=key.strip())
    return result


def parse_value(text: str, key: str = "value") -> Any:
    """Parse one override value written in TOML syntax; a bare word is taken as a string."""
    try:
        return values.parse_literal(text, where=f"override {key}")
    except values.ValueTypeError as exc:
        raise ParameterError(str(exc)) from None


def get_by_key(params: Mapping[str, Any], key: str) -> Any:
    node: Any = params
    for part in key.split("."):
        if not isinstance(node, Mapping) or part not in node:
            raise ParameterError(f"unknown parameter {key!r}")
        node = node[part]
    return node


def set_by_key(params: dict[str, Any], key: str, value: Any, source: str = "parameters") -> None:
    """Set an existing leaf, keeping its type (ints may become floats, list lengths are kept)."""
    parts = key.split(".")
    node: Any = params
    for i, part in enumerate(parts[:-1]):
        if not isinstance(node, dict) or part not in node:
            raise ParameterError(f"{source}: unknown parameter {key!r} (no section {'.'.join(parts[:i + 1])!r})")
        node = node[part]
    leaf = parts[-1]
    if not isinstance(node, dict) or leaf not in node or isinstance(node[leaf], dict):
        raise ParameterError(f"{source}: unknown parameter {key!r}")
    old = node[leaf]
    node[leaf] = _coerce(old, value, key, source)


def _coerce(old: Any, value: Any, key: str, source: str) -> Any:
    """``value`` with the type of the entry ``old`` it replaces (lists element-wise, lengths kept)."""
    if isinstance(old, list):
        if isinstance(value, list) and len(value) == len(old):
            return [_coerce(o, v, f"{key}[{i}]", source) for i, (o, v) in enumerate(zip(old, value))]
        raise ParameterError(f"{source}: parameter {key!r} expects a list of {len(old)} values, got {value!r}")
    fmi_type = values.infer_type(old, where=key)
    try:
        return values.coerce(value, fmi_type, where=key)
    except values.ValueTypeError:
        raise ParameterError(f"{source}: parameter {key!r} expects {values.PYTHON_TYPE_NAMES[fmi_type]}, "
                             f"got {value!r}") from None


def _leaves(node: Mapping[str, Any], prefix: str = ""):
    for k, v in node.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            yield from _leaves(v, key + ".")
        else:
            yield key, v


def flatten(params: Mapping[str, Any]) -> dict[str, Any]:
    """``{"a.b.c": value}`` view of the nested parameters (used for SSP bindings and docs)."""
    return dict(_leaves(params))
