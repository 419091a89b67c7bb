"""The single parameter source: load a scenario's TOML file, apply overrides, validate.

Every model, FMU start value, SSP binding, document and test reads parameters through
:func:`load`, so a value lives in exactly one place (``foundation/data/<scenario>.toml``).
Keys carry their SI unit (``mass_kg``, ``sample_time_s``). Overrides use dotted keys and TOML
values, e.g. ``robots.A465.gains.K_R_N_m_s_per_rad=[12, 15, 10]`` or ``object.mass_kg=0.5``.

Named sets (``[presets."<key>".<name>]``): a string parameter ``<key>`` selects one of its named sets,
whose ``"<dotted key>" = value`` entries replace the file's values when the set is chosen (the set named
like the file's own default is empty: the values as written). E.g. ``controller.gains = "robust"`` applies
``[presets."controller.gains".robust]`` (spec §5.6 G-robust). An override of a leaf the set also writes
wins over the set.
"""
from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path
from typing import Any, Iterable, Mapping

from . import values

DATA_DIR = Path(__file__).resolve().parent / "data"


class ParameterError(ValueError):
    """A parameter is unknown, of the wrong type or outside its valid range."""


# (key regex, predicate, what is expected). A key is the dotted path of a leaf.
_RANGE_RULES: list[tuple[re.Pattern[str], Any, str]] = [
    (re.compile(r"(^|\.)(m\d_kg|mass_kg)$"), lambda v: v > 0, "> 0 kg"),
    (re.compile(r"_kg_m2$"), lambda v: v >= 0, ">= 0 kg m^2"),
    (re.compile(r"\.gains\.K_T_N$"), lambda v: v >= 0, ">= 0 N"),
    (re.compile(r"\.gains\."), lambda v: v > 0, "> 0 (controller and observer gains must be positive)"),
    (re.compile(r"(step_s|sample_time_s|time_constant_s|release_time_s)$"), lambda v: v > 0, "> 0 s"),
    (re.compile(r"stop_time_s$"), lambda v: v > 0, "> 0 s"),
    (re.compile(r"controller_stiffness_estimate_N_per_m$"), lambda v: v > 0, "> 0 N/m"),
    (re.compile(r"(stiffness_N_per_m|damping_N_s_per_m|friction_coefficient|friction_epsilon_N)$"),
     lambda v: v >= 0, ">= 0"),
    (re.compile(r"(model_scale|slip_ratio|max_bristle_rate_per_s)$"), lambda v: v > 0, "> 0"),
    (re.compile(r"(grasp_length_m|length_m|d1_m|a2_m|a3_m|lc2_m|lc3_m|circle_radius_m)$"),
     lambda v: v > 0, "> 0 m"),
    (re.compile(r"(viscous_N_m_s_per_rad|coulomb_N_m|coulomb_smoothing_rad_per_s)$"), lambda v: v >= 0, ">= 0"),
    (re.compile(r"motor\.(gear_ratio|torque_constant_N_m_per_A|armature_resistance_ohm|armature_inductance_H|"
                r"gear_efficiency|amp_gain_A_per_V|current_max_A|voltage_gain_V_per_V|bus_voltage_V|command_max_V)$"),
     lambda v: v > 0, "> 0"),
    (re.compile(r"motor\.(back_emf_V_s_per_rad|rotor_inertia_kg_m2)$"), lambda v: v >= 0, ">= 0"),
    (re.compile(r"squeeze_force_N$"), lambda v: v >= 0, ">= 0 N"),
    (re.compile(r"encoder_counts_per_motor_rev$"), lambda v: v > 0, "> 0"),
    # uncertain_length scenario
    (re.compile(r"velocity_lag_s$"), lambda v: v >= 0, ">= 0 s (0 = no lag)"),
    (re.compile(r"excitation_period_s$"), lambda v: v > 0, "> 0 s"),
]

#: ``sensing.mode`` of the uncertain-length scenario (seed 002, spec §7.2)
SENSING_MODES = ("oracle", "force")
#: ``sensing.force.direction`` of the uncertain-length scenario: the force direction per robot or combined
FORCE_DIRECTIONS = ("per_robot", "combined")

_CHOICES: dict[str, tuple[str, ...]] = {
    "simulation.amp_mode": ("C", "V"),
    "controller.variant": ("baseline", "proposed"),
    "controller.tanh_variant": ("add", "replace", "reference"),
    "controller.coriolis_arg": ("qr", "qo"),
    "cosimulation.algorithm": ("gauss-seidel", "jacobi"),
    "cosimulation.feedthrough": ("resolve", "delay"),
    "cosimulation.mechanics": ("separate", "container"),
    "cosimulation.rate": ("multi", "uniform"),
    # uncertain_length scenario
    "sensing.mode": SENSING_MODES,
    "sensing.force.direction": FORCE_DIRECTIONS,
    "object.inertia_rule": ("slender_rod", "explicit"),
}


def choices(key: str) -> tuple[str, ...] | None:
    """The values a string parameter may take (``controller.variant`` -> ("baseline", "proposed")), or None."""
    return _CHOICES.get(key)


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
    """Load, override and validate a scenario's parameters.

    Args:
        scenario: the parameter file's stem: ``foundation/data/<scenario>.toml`` unless ``path`` is given.
        overrides: ``{"object.mass_kg": 0.5}`` or ``["object.mass_kg=0.5", ...]``; every key must
            already exist in the file and keep its type.
        path: explicit parameter file.

    Returns:
        A fresh nested dict (safe to mutate).

    Raises:
        ParameterError: naming the file and the dotted key that is unknown, mistyped or out of range.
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
    validate(params, source=str(path))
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


def validate(params: Mapping[str, Any], source: str = "parameters") -> None:
    """Check every leaf: finite numbers, valid ranges, valid choices. Raises ParameterError."""
    problems: list[str] = []
    for key, value in _leaves(params):
        values = value if isinstance(value, list) else [value]
        for v in values:
            if isinstance(v, float) and not math.isfinite(v):
                problems.append(f"{key} = {value!r} is not finite")
                break
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                for pattern, ok, expected in _RANGE_RULES:
                    if pattern.search(key):
                        if not ok(v):
                            problems.append(f"{key} = {value!r} is out of range (expected {expected})")
                        break
                else:
                    continue
                if problems and problems[-1].startswith(key):
                    break
        if key in _CHOICES and value not in _CHOICES[key]:
            problems.append(f"{key} = {value!r} is not one of {_CHOICES[key]}")
    task = params.get("task", {})
    if "start_time_s" in task and "end_time_s" in task and not task["start_time_s"] < task["end_time_s"]:
        problems.append(f"task.start_time_s = {task['start_time_s']!r} must be < task.end_time_s = "
                        f"{task['end_time_s']!r}")
    if problems:
        raise ParameterError(f"{source}: " + "; ".join(problems))


def flatten(params: Mapping[str, Any]) -> dict[str, Any]:
    """``{"a.b.c": value}`` view of the nested parameters (used for SSP bindings and docs)."""
    return dict(_leaves(params))


def robot_names(params: Mapping[str, Any]) -> list[str]:
    """Robot names ordered by their ``index`` (A465 = 1, A255 = 2)."""
    return sorted(params["robots"], key=lambda name: params["robots"][name]["index"])



def active_squeeze_force_N(params: Mapping[str, Any]) -> float:
    """The squeeze ``F_sq`` (N) of the selected sensing mode, ``sensing.<mode>.squeeze_force_N`` (f^d = -F_sq)."""
    sensing = params["sensing"]
    mode = sensing["mode"]
    if mode not in SENSING_MODES:
        raise ValueError(f"sensing.mode must be one of {SENSING_MODES}, got {mode!r}")
    return float(sensing[mode]["squeeze_force_N"])
