"""``coopfmu compare``: the performance indices of several runs of one scenario side by side.

Each run folder holds a ``summary.json``. :func:`compare_runs` prints a table (rows = robot x index,
columns = runs, then the relative change of the headline indices of each run against the first run),
writes ``comparison.json`` and ``comparison.png`` and returns the comparison dict.

What is compared depends on ``summary["scenario"]``: the registered scenario of that name
(:func:`coopfmu.scenarios.get_scenario`) gives its :class:`ScenarioComparison` (the rows of its table,
which of them get a relative change, and its figures).

Example::

    compare_runs([Path("runs/baseline"), Path("runs/proposed")], out=Path("runs"))
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from foundation.values import is_finite_number as _is_number

from .results import write_json_atomic

COMPARISON_JSON = "comparison.json"
COMPARISON_PNG = "comparison.png"


class ComparisonError(ValueError):
    """Runs cannot be compared: a summary is missing or malformed, or the scenarios differ."""


@dataclass(frozen=True)
class Index:
    """One row per robot in the table: the summary key, how it is shown, and its display scale."""

    key: str          # key in summary["robots"][robot], SI unit in its name
    name: str         # shown in the table
    unit: str         # display unit
    scale: float = 1.0  # SI value * scale = displayed value
    fmt: str = ".4g"
    required: bool = False  # a summary without it is malformed
    relative: bool = False  # gets a relative change vs the first run


@dataclass(frozen=True)
class ScenarioComparison:
    """How runs of one scenario are compared."""

    indices: tuple[Index, ...]
    # figures(summaries by label, run dirs by label, out folder) -> written paths
    figures: Callable[[Mapping[str, Mapping[str, Any]], Mapping[str, Path], Path], list[Path]]
    per_robot: bool = True
    notes: tuple[str, ...] = field(default_factory=tuple)


# --- reading ------------------------------------------------------------------------------------------
def load_summary(run_dir: Path) -> dict[str, Any]:
    """The ``summary.json`` of a run folder (or a summary file given directly).

    Raises:
        ComparisonError: naming the file when it is missing, not JSON, or lacks ``scenario``.
    """
    run_dir = Path(run_dir)
    path = run_dir if run_dir.suffix == ".json" else run_dir / "summary.json"
    if not path.is_file():
        what = "not a file" if path.exists() else "no such file"
        if not path.parent.is_dir():
            what += f" (no run folder {path.parent})"
        raise ComparisonError(f"{path}: {what}; a run folder must hold the summary.json of its run")
    try:
        summary = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ComparisonError(f"{path}: malformed summary, not valid JSON: {exc}") from exc
    if not isinstance(summary, dict):
        raise ComparisonError(f"{path}: malformed summary, expected a JSON object, got {type(summary).__name__}")
    if not isinstance(summary.get("scenario"), str):
        raise ComparisonError(f"{path}: malformed summary, no 'scenario' key")
    return summary


def comparison_of(scenario: str, path: Path) -> ScenarioComparison:
    """The registered comparison of ``scenario``; ComparisonError naming ``path`` when there is none."""
    from .scenarios import get_scenario, scenario_names
    try:
        spec = get_scenario(scenario).comparison
    except KeyError:
        spec = None
    if spec is None:
        raise ComparisonError(f"{path}: comparing runs of scenario {scenario!r} is not supported yet "
                              f"(supported: {', '.join(sorted(scenario_names()))})")
    return spec


def _check(summary: Mapping[str, Any], spec: ScenarioComparison, path: Path) -> None:
    """Required indices are present and numeric, so the table and the plot cannot fail half-way."""
    if not spec.per_robot:
        for index in spec.indices:
            value = summary.get(index.key)
            if index.required and not _is_number(value):
                raise ComparisonError(f"{path}: malformed summary, {index.key} is "
                                      f"{'missing' if value is None else repr(value)}, expected a number")
        return
    robots = summary.get("robots")
    if not isinstance(robots, dict) or not robots:
        raise ComparisonError(f"{path}: malformed summary, no 'robots' object")
    for robot, values in robots.items():
        for index in spec.indices:
            value = values.get(index.key) if isinstance(values, dict) else None
            if index.required and not _is_number(value):
                raise ComparisonError(f"{path}: malformed summary, robots.{robot}.{index.key} is "
                                      f"{'missing' if value is None else repr(value)}, expected a number")


def _labels(dirs: Sequence[Path], summaries: Sequence[Mapping[str, Any]]) -> list[str]:
    """The run's controller, or its folder name when the controller is unknown or shared."""
    first = [str(s.get("controller") or Path(d).name) for d, s in zip(dirs, summaries)]
    labels = [lab if first.count(lab) == 1 else Path(d).name for lab, d in zip(first, dirs)]
    # still ambiguous (same folder names in different parents): number them
    return [lab if labels.count(lab) == 1 else f"{lab}#{n + 1}" for n, lab in enumerate(labels)]


def relative_change_pct(value: float | None, reference: float | None) -> float | None:
    """100 (value - reference) / reference, or None when undefined (missing value or reference 0)."""
    if not _is_number(value) or not _is_number(reference) or reference == 0.0:
        return None
    return 100.0 * (value - reference) / reference


# --- comparing ----------------------------------------------------------------------------------------
def compare_runs(dirs: list[Path], out: Path | None = None, *, print_table: bool = True,
                 labels: Sequence[str] | None = None) -> dict[str, Any]:
    """Compare the summaries of ``dirs`` (run folders of one scenario).

    Args:
        dirs: run folders, each holding ``summary.json``; the first is the reference of the
            relative changes.
        out: folder for ``comparison.json`` and ``comparison.png``; default: the parent of the first
            run folder.
        print_table: print the table to stdout.
        labels: the runs' names in the table (default: the controller, else the folder name).

    Returns:
        ``{"scenario", "reference", "runs": [{label, dir, controller, status}], "indices":
        {robot: {key: {label: value}}}, "relative_change_pct": {robot: {key: {label: pct}}},
        "files": [...]}``; values in the SI units of the summary keys, changes in % of the first run.

    Raises:
        ComparisonError: no runs, a missing or malformed summary (naming the file), runs of
        different scenarios, or a scenario that cannot be compared yet.
    """
    dirs = [Path(d) for d in dirs]
    summaries, paths, spec = _load_runs(dirs)
    labels = list(labels) if labels is not None else _labels(dirs, summaries)
    if len(labels) != len(dirs) or len(set(labels)) != len(labels):
        raise ComparisonError(f"labels {labels} must name each of the {len(dirs)} runs once")
    by_label = dict(zip(labels, summaries))
    indices, changes = _tables(by_label, spec, paths)
    out = Path(out) if out is not None else dirs[0].resolve().parent
    out.mkdir(parents=True, exist_ok=True)
    comparison: dict[str, Any] = {
        "scenario": summaries[0]["scenario"],
        "reference": labels[0],
        "runs": [{"label": lab, "dir": str(d), "controller": s.get("controller"), "status": s.get("status"),
                  "simulated_time_s": s.get("simulated_time_s")}
                 for lab, d, s in zip(labels, dirs, summaries)],
        "indices": indices,
        "relative_change_pct": changes,
        "warnings": _warnings(labels, summaries),
    }
    files = spec.figures(by_label, dict(zip(labels, dirs)), out)
    json_path = out / COMPARISON_JSON
    comparison["files"] = [str(json_path), *(str(f) for f in files)]
    write_json_atomic(json_path, comparison)
    if print_table:
        print(format_table(comparison, spec))
    return comparison


def _load_runs(dirs: Sequence[Path]) -> tuple[list[dict[str, Any]], list[Path], ScenarioComparison]:
    """(summaries, their paths, the comparison of their one scenario), each summary checked against it."""
    if not dirs:
        raise ComparisonError("no run folders to compare")
    summaries = [load_summary(d) for d in dirs]
    paths = [d if d.suffix == ".json" else d / "summary.json" for d in dirs]
    scenarios = {s["scenario"] for s in summaries}
    if len(scenarios) > 1:
        listing = ", ".join(f"{p}: {s['scenario']}" for p, s in zip(paths, summaries))
        raise ComparisonError(f"cannot compare runs of different scenarios ({listing})")
    spec = comparison_of(scenarios.pop(), paths[0])
    for p, s in zip(paths, summaries):
        _check(s, spec, p)
    return summaries, paths, spec


def _tables(by_label: Mapping[str, Mapping[str, Any]], spec: ScenarioComparison, paths: Sequence[Path]):
    """(indices {robot: {key: {label: value}}}, relative changes {robot: {key: {label: pct}}} against the
    first run) of the runs ``by_label``."""
    labels = list(by_label)
    # a scenario without per-robot figures compares the top level of the summaries as one row group
    groups = {lab: (s["robots"] if spec.per_robot else {"run": s}) for lab, s in by_label.items()}
    robots = list(groups[labels[0]])
    for p, lab in zip(paths, labels):
        if list(groups[lab]) != robots:
            raise ComparisonError(f"{p}: robots {list(groups[lab])} differ from those of {paths[0]} {robots}")
    ref = labels[0]
    indices: dict[str, dict[str, dict[str, Any]]] = {}
    changes: dict[str, dict[str, dict[str, float | None]]] = {}
    for robot in robots:
        indices[robot] = {i.key: {lab: groups[lab][robot].get(i.key) for lab in labels} for i in spec.indices}
        changes[robot] = {i.key: {lab: relative_change_pct(indices[robot][i.key][lab], indices[robot][i.key][ref])
                                  for lab in labels[1:]}
                          for i in spec.indices if i.relative}
    return indices, changes


def _warnings(labels: Sequence[str], summaries: Sequence[Mapping[str, Any]]) -> list[str]:
    warnings = [f"run {lab!r} has status {s.get('status')!r}, not 'completed': its indices cover a partial run"
                for lab, s in zip(labels, summaries) if s.get("status", "completed") != "completed"]
    times = {s.get("simulated_time_s") for s in summaries if _is_number(s.get("simulated_time_s"))}
    if times and max(times) - min(times) > 1e-6:
        warnings.append("the runs cover different simulated times "
                        f"({', '.join(f'{t:g} s' for t in sorted(times))}): their indices are not over the same window")
    return warnings


def format_table(comparison: Mapping[str, Any], spec: ScenarioComparison | None = None) -> str:
    """The comparison as a fixed-width text table."""
    spec = spec or comparison_of(str(comparison["scenario"]), Path(COMPARISON_JSON))
    labels = [r["label"] for r in comparison["runs"]]
    ref = comparison["reference"]
    head = ["robot", "index", "unit", *labels, *(f"{lab} vs {ref}" for lab in labels[1:])]
    rows: list[list[str]] = []
    for robot, values in comparison["indices"].items():
        for index in spec.indices:
            cells = [robot, index.name, index.unit]
            for lab in labels:
                v = values[index.key][lab]
                cells.append(format(v * index.scale, index.fmt) if _is_number(v) else "-")
            change = comparison["relative_change_pct"][robot].get(index.key)
            for lab in labels[1:]:
                pct = change.get(lab) if change else None
                cells.append(f"{pct:+.1f} %" if pct is not None else ("n/a" if change else ""))
            rows.append(cells)
    widths = [max(len(r[k]) for r in [head, *rows]) for k in range(len(head))]
    left = 3  # robot, index, unit are left-aligned; numbers right-aligned

    def line(cells: Sequence[str]) -> str:
        return "  ".join(c.ljust(w) if k < left else c.rjust(w) for k, (c, w) in enumerate(zip(cells, widths)))

    runs = ", ".join(f"{r['label']} = {r['dir']}" for r in comparison["runs"])
    text = [f"scenario {comparison['scenario']}: {runs}", line(head), line(["-" * w for w in widths])]
    text += [line(r) for r in rows]
    text += [f"note: {n}" for n in spec.notes]
    text += [f"warning: {w}" for w in comparison.get("warnings", [])]
    text += [f"wrote {f}" for f in comparison.get("files", [])]
    return "\n".join(text)
