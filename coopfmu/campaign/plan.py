"""The plan of a campaign: which runs, with which parameter values, checked before any run starts.

A campaign varies parameters of one registered scenario:

* a full-factorial grid from ``--param NAME=V1,V2,...`` (values in TOML syntax, a bare word is a string);
* seeded random samples from ``--samples N --seed S`` with ``--param NAME=LOW:HIGH``: ``N`` points drawn
  uniformly in the box of the ranges (integers inclusive of both ends for an integer parameter), in the
  order the ranges are given, from ``numpy.random.default_rng(S)``; the grid is crossed with the same
  ``N`` points, so every grid value meets the same random draws (common random numbers).

``NAME`` is a parameter-file key (those of ``--set``) or one of the scenario's option aliases
(``controller`` for the circle task). Every value, and then every run's combination of values, goes
through the scenario's own parameter loader: an unknown name, a value of the wrong type or outside its
range, an empty list or a malformed range is a :class:`CampaignError` before any run starts.

A run's id is a hash of the scenario, the stop time and the parameter values it sets (canonical values
as the loader returns them), so the same run has the same id in every plan; ``--resume`` relies on it.
"""
from __future__ import annotations

import hashlib
import itertools
import json
import re
from dataclasses import asdict, dataclass, field
from typing import Any, Iterable, Mapping, Sequence

from foundation import params as P

PLAN_VERSION = 1


class CampaignError(ValueError):
    """A campaign cannot be planned, resumed or run as asked (the message says which input and why)."""


@dataclass(frozen=True)
class Axis:
    """One grid dimension: ``name`` as the user wrote it (a key or an alias), its parameter key, its values."""

    name: str
    key: str
    values: tuple[Any, ...]


@dataclass(frozen=True)
class Range:
    """One sampled dimension: uniform in [low, high]; ``integer`` for an integer parameter (both ends included)."""

    name: str
    key: str
    low: float
    high: float
    integer: bool


@dataclass(frozen=True)
class RunSpec:
    """One run: its id and the values of the campaign's parameter columns (by column name)."""

    run_id: str
    values: dict[str, Any]


@dataclass
class CampaignPlan:
    """Everything that fixes a campaign's runs and its ``runs.csv`` header (stored as ``campaign.json``)."""

    scenario: str
    stop_time_s: float | None
    fixed: dict[str, Any]            # --set overrides applied to every run (parameter key -> value)
    axes: list[Axis]
    ranges: list[Range]
    samples: int
    seed: int | None
    figure_names: list[str]
    runs: list[RunSpec] = field(default_factory=list)

    @property
    def parameter_columns(self) -> list[str]:
        return [a.name for a in self.axes] + [r.name for r in self.ranges]

    def keys(self) -> dict[str, str]:
        """Column name -> parameter-file key."""
        return {**{a.name: a.key for a in self.axes}, **{r.name: r.key for r in self.ranges}}

    def overrides(self, run: RunSpec) -> dict[str, Any]:
        """The parameter overrides of ``run`` (parameter key -> value), the fixed ones included."""
        keys = self.keys()
        return {**self.fixed, **{keys[c]: v for c, v in run.values.items()}}

    def to_json(self) -> dict[str, Any]:
        data = asdict(self)
        data["version"] = PLAN_VERSION
        return data

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> "CampaignPlan":
        if data.get("version") != PLAN_VERSION:
            raise CampaignError(f"campaign plan version {data.get('version')!r}, expected {PLAN_VERSION}")
        return cls(
            scenario=data["scenario"], stop_time_s=data["stop_time_s"], fixed=dict(data["fixed"]),
            axes=[Axis(a["name"], a["key"], tuple(a["values"])) for a in data["axes"]],
            ranges=[Range(**r) for r in data["ranges"]], samples=int(data["samples"]), seed=data["seed"],
            figure_names=list(data["figure_names"]),
            runs=[RunSpec(r["run_id"], dict(r["values"])) for r in data["runs"]])


# --- parsing the command line ---------------------------------------------------------------------------
_RANGE = re.compile(r"^\s*([^:,\[\]\"']+):([^:,\[\]\"']+)\s*$")


def split_values(text: str) -> list[str]:
    """Split ``V1,V2,...`` at the commas outside brackets and quotes (a value may be a TOML list)."""
    parts, depth, quote, start = [], 0, "", 0
    for i, ch in enumerate(text):
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch == "[":
            depth += 1
        elif ch == "]":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append(text[start:i])
            start = i + 1
    parts.append(text[start:])
    return [p.strip() for p in parts]


@dataclass(frozen=True)
class ParamSpec:
    """One ``--param`` as written: ``NAME=V1,V2,...`` (grid) or ``NAME=LOW:HIGH`` (range)."""

    name: str
    text: str
    is_range: bool


def parse_param(text: str) -> ParamSpec:
    """Parse one ``--param`` argument (syntax only; values are checked by :func:`make_plan`)."""
    name, sep, value = text.partition("=")
    name = name.strip()
    if not sep or not name:
        raise CampaignError(f"--param {text!r}: expected NAME=V1,V2,... or NAME=LOW:HIGH")
    if not value.strip() or not any(split_values(value)):
        raise CampaignError(f"--param {name}: empty value list (expected NAME=V1,V2,... or NAME=LOW:HIGH)")
    return ParamSpec(name, value.strip(), is_range=":" in value and not value.strip().startswith(("[", "\"", "'")))


# --- building and checking the plan -------------------------------------------------------------------------
def make_plan(scenario: Any, params: Sequence[str], *, fixed: Iterable[str] = (), samples: int | None = None,
              seed: int | None = None, stop_time_s: float | None = None) -> CampaignPlan:
    """The checked plan of a campaign of ``scenario`` (a registered scenario object).

    Args:
        scenario: from :func:`coopfmu.scenarios.get_scenario`.
        params: the ``--param`` arguments.
        fixed: ``--set KEY=VALUE`` overrides for every run.
        samples: number of random points (requires at least one ``NAME=LOW:HIGH``).
        seed: seed of the random points (default 0 when sampling).
        stop_time_s: simulated time of every run (default: the scenario's).

    Raises:
        CampaignError: naming the ``--param`` / ``--set`` and the loader's reason, before any run starts.
    """
    fixed_values = _check_fixed(scenario, list(fixed))
    specs = [parse_param(p) for p in params]
    _check_names(scenario, specs, fixed_values)
    axes = [_axis(scenario, s, fixed_values) for s in specs if not s.is_range]
    ranges = [_range(scenario, s, fixed_values) for s in specs if s.is_range]
    if ranges and not samples:
        raise CampaignError(f"--param {ranges[0].name}={ranges[0].low}:{ranges[0].high}: a range needs "
                            "--samples N (the number of random points)")
    if samples is not None and samples < 1:
        raise CampaignError(f"--samples {samples}: expected a number of random points >= 1")
    if samples and not ranges:
        raise CampaignError("--samples needs at least one --param NAME=LOW:HIGH range to draw from")
    if not axes and not ranges:
        raise CampaignError("a campaign needs at least one --param NAME=V1,V2,... or NAME=LOW:HIGH")
    if stop_time_s is not None and not stop_time_s > 0:
        raise CampaignError(f"--stop-time {stop_time_s}: expected a simulated time > 0 s")
    seed = (0 if seed is None else int(seed)) if ranges else None
    plan = CampaignPlan(scenario=scenario.name, stop_time_s=stop_time_s, fixed=fixed_values, axes=axes,
                        ranges=ranges, samples=int(samples or 0), seed=seed,
                        figure_names=list(scenario.figure_names(_load(scenario, fixed_values, "--set"), stop_time_s)))
    plan.runs = _runs(scenario, plan)
    return plan


def _load(scenario: Any, overrides: Mapping[str, Any], what: str) -> dict[str, Any]:
    try:
        return scenario.load_params(dict(overrides))
    except P.ParameterError as exc:
        raise CampaignError(f"{what}: {exc}") from None


def _check_fixed(scenario: Any, sets: list[str]) -> dict[str, Any]:
    values: dict[str, Any] = {}
    for item in sets:
        key, sep, text = item.partition("=")
        if not sep:
            raise CampaignError(f"--set {item!r}: expected KEY=VALUE")
        key = scenario.options.get(key.strip(), key.strip())
        value = _parse(text.strip(), f"--set {key}")
        params = _load(scenario, {**values, key: value}, f"--set {item}")
        values[key] = P.get_by_key(params, key)
    return values


def _check_names(scenario: Any, specs: Sequence[ParamSpec], fixed: Mapping[str, Any]) -> None:
    seen: dict[str, str] = {}
    for s in specs:
        key = scenario.options.get(s.name, s.name)
        if key in seen:
            raise CampaignError(f"--param {s.name}: parameter {key!r} is already swept by --param {seen[key]}")
        if key in fixed:
            raise CampaignError(f"--param {s.name}: parameter {key!r} is also fixed by --set")
        seen[key] = s.name


def _parse(text: str, what: str) -> Any:
    try:
        return P.parse_value(text, key=what)
    except P.ParameterError as exc:
        raise CampaignError(f"{what}: {exc}") from None


def _axis(scenario: Any, spec: ParamSpec, fixed: Mapping[str, Any]) -> Axis:
    key = scenario.options.get(spec.name, spec.name)
    values: list[Any] = []
    for text in split_values(spec.text):
        if not text:
            raise CampaignError(f"--param {spec.name}={spec.text}: empty value in the list")
        what = f"--param {spec.name}={text}"
        params = _load(scenario, {**fixed, key: _parse(text, what)}, what)
        value = P.get_by_key(params, key)  # the loader's canonical value (1e4 and 10000 are the same run)
        if value in values:
            raise CampaignError(f"--param {spec.name}={spec.text}: value {text} is listed twice")
        values.append(value)
    return Axis(spec.name, key, tuple(values))


def _range(scenario: Any, spec: ParamSpec, fixed: Mapping[str, Any]) -> Range:
    key = scenario.options.get(spec.name, spec.name)
    what = f"--param {spec.name}={spec.text}"
    match = _RANGE.match(spec.text)
    if not match:
        raise CampaignError(f"{what}: malformed range, expected LOW:HIGH with two numbers")
    default = P.get_by_key(_load(scenario, fixed, what), key)
    if isinstance(default, bool) or not isinstance(default, (int, float)):
        raise CampaignError(f"{what}: parameter {key!r} is {type(default).__name__} {default!r}; only a "
                            "number can be sampled from a range (list its values instead)")
    ends = [_parse(t.strip(), what) for t in match.groups()]
    integer = isinstance(default, int)
    kinds = int if integer else (int, float)
    if any(isinstance(e, bool) or not isinstance(e, kinds) for e in ends):
        raise CampaignError(f"{what}: malformed range, expected two {'integers' if integer else 'numbers'}")
    low, high = ends
    if not low < high:
        raise CampaignError(f"{what}: malformed range, LOW must be < HIGH")
    for end in (low, high):  # both ends must be valid values; every drawn point is checked again per run
        _load(scenario, {**fixed, key: end}, what)
    return Range(spec.name, key, float(low), float(high), integer)


def _sample_points(plan: CampaignPlan) -> list[dict[str, Any]]:
    if not plan.ranges:
        return [{}]
    import numpy as np

    rng = np.random.default_rng(plan.seed)
    points = []
    for _ in range(plan.samples):
        point = {}
        for r in plan.ranges:
            point[r.name] = (int(rng.integers(int(r.low), int(r.high), endpoint=True)) if r.integer
                             else float(rng.uniform(r.low, r.high)))
        points.append(point)
    return points


def _runs(scenario: Any, plan: CampaignPlan) -> list[RunSpec]:
    grid = [dict(zip([a.name for a in plan.axes], combo)) for combo in itertools.product(*(a.values for a in plan.axes))]
    runs: list[RunSpec] = []
    seen: set[str] = set()
    for point in _sample_points(plan):
        for values in grid:
            values = {**values, **point}
            spec = RunSpec("", values)
            overrides = plan.overrides(spec)
            label = ", ".join(f"{k}={v!r}" for k, v in values.items())
            params = _load(scenario, overrides, f"run with {label}")  # combinations (start < end) too
            try:
                scenario.check_run(params, plan.stop_time_s)  # what the run itself would reject at once
            except Exception as exc:  # ParameterError, an unreachable trajectory, ...
                raise CampaignError(f"run with {label}: {type(exc).__name__}: {exc}") from None
            run_id = run_identity(plan.scenario, plan.stop_time_s, overrides)
            if run_id in seen:
                continue  # an integer range can draw the same point twice: one run, one row
            seen.add(run_id)
            runs.append(RunSpec(run_id, values))
    return runs


def run_identity(scenario: str, stop_time_s: float | None, overrides: Mapping[str, Any]) -> str:
    """A stable id of a run: the same scenario, stop time and parameter values give the same id."""
    text = json.dumps({"scenario": scenario, "stop_time_s": stop_time_s,
                       "overrides": sorted(overrides.items())}, sort_keys=True, separators=(",", ":"))
    return "r" + hashlib.sha256(text.encode("utf-8")).hexdigest()[:12]
