"""Plots of a campaign: each summary figure against each swept numeric parameter.

One line (grid) or one set of markers (random samples) per value of a second swept parameter, the one
with the fewest values, a non-numeric one first (the controller of the circle task). The runs that differ
only in the remaining swept parameters (e.g. the sensor-noise seed) are drawn as their mean with a
min-max band. Only ``ok`` runs are drawn; a failed run is a missing point.
"""
from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any, Mapping, Sequence

from foundation.values import is_finite_number as _is_number

from .plan import CampaignPlan


def _float(text: str) -> float | None:
    try:
        v = float(text)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def numeric_columns(plan: CampaignPlan) -> list[str]:
    """Swept parameters with numbers as values (sampled ranges, or grid axes of 2+ numbers)."""
    cols = [a.name for a in plan.axes if len(a.values) > 1 and all(_is_number(v) for v in a.values)]
    return cols + [r.name for r in plan.ranges]


def group_column(plan: CampaignPlan, x: str) -> str | None:
    """The swept parameter drawn as one line per value: fewest values, non-numeric first."""
    axes = [a for a in plan.axes if a.name != x and len(a.values) > 1]
    if not axes:
        return None
    return min(axes, key=lambda a: (all(_is_number(v) for v in a.values), len(a.values))).name


def _series(plan: CampaignPlan, rows: Sequence[Mapping[str, str]], x: str, group: str | None, figure: str):
    """{group value: [(x, mean, min, max), ...] sorted by x} over the ok rows."""
    values = {r.run_id: r.values for r in plan.runs}
    points: dict[Any, dict[float, list[float]]] = {}
    for row in rows:
        if row["status"] != "ok" or row["run_id"] not in values:
            continue
        y = _float(row.get(figure, ""))
        if y is None:
            continue
        v = values[row["run_id"]]
        key = v[group] if group is not None else None
        points.setdefault(key, {}).setdefault(float(v[x]), []).append(y)
    return {k: [(xv, sum(ys) / len(ys), min(ys), max(ys)) for xv, ys in sorted(by_x.items())]
            for k, by_x in points.items()}


def _draw(ax, plan: CampaignPlan, rows, x: str, figure: str) -> None:
    group = group_column(plan, x)
    sampled = x in {r.name for r in plan.ranges}
    series = _series(plan, rows, x, group, figure)
    for key, pts in sorted(series.items(), key=lambda kv: str(kv[0])):
        xs, mean, lo, hi = zip(*pts)
        label = f"{group}={key}" if group is not None else None
        line, = ax.plot(xs, mean, "o" if sampled else "o-", ms=3.5, label=label)
        if any(h > l for l, h in zip(lo, hi)):
            ax.fill_between(xs, lo, hi, color=line.get_color(), alpha=0.2, lw=0)
    xs_all = [p[0] for pts in series.values() for p in pts]
    if xs_all and min(xs_all) > 0 and max(xs_all) / min(xs_all) >= 10:
        ax.set_xscale("log")
    ax.set_xlabel(x)
    ax.set_ylabel(figure)
    ax.grid(True, alpha=0.3)
    if group is not None and series:
        ax.legend(fontsize=7)


def _others(plan: CampaignPlan, x: str) -> list[str]:
    group = group_column(plan, x)
    return [c for c in plan.parameter_columns if c not in (x, group)
            and (c not in {a.name for a in plan.axes} or len(next(a for a in plan.axes if a.name == c).values) > 1)]


def _title(plan: CampaignPlan, x: str) -> str:
    others = _others(plan, x)
    band = f"; mean over {', '.join(others)} (band: min-max)" if others else ""
    return f"{plan.scenario} campaign, {len(plan.runs)} runs{band}"


def _file_name(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.=+-]+", "_", text)


def plot_campaign(folder: Path, plan: CampaignPlan, rows: Sequence[Mapping[str, str]],
                  figures: Sequence[str] | None = None) -> list[Path]:
    """Write ``folder/<figure>__vs__<parameter>.png`` for each figure and swept numeric parameter, and with
    a selection of ``figures`` also ``folder/figures__vs__<parameter>.png`` with them side by side."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    chosen = list(figures) if figures else list(plan.figure_names)
    written: list[Path] = []
    for x in numeric_columns(plan):
        for figure in chosen:
            fig, ax = plt.subplots(figsize=(5.6, 3.6), dpi=100)
            _draw(ax, plan, rows, x, figure)
            ax.set_title(_title(plan, x), fontsize=7)
            fig.tight_layout()
            path = Path(folder) / f"{_file_name(figure)}__vs__{_file_name(x)}.png"
            fig.savefig(path)
            plt.close(fig)
            written.append(path)
        if figures and len(chosen) > 1:
            written.append(_panel(folder, plan, rows, x, chosen, plt))
    return written


def _panel(folder: Path, plan: CampaignPlan, rows, x: str, figures: Sequence[str], plt) -> Path:
    cols = 2
    nrows = math.ceil(len(figures) / cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(5.0 * cols, 3.2 * nrows), dpi=90, squeeze=False)
    for ax, figure in zip(axes.flat, figures):
        _draw(ax, plan, rows, x, figure)
    for ax in list(axes.flat)[len(figures):]:
        ax.set_visible(False)
    fig.suptitle(_title(plan, x), fontsize=9)
    fig.tight_layout()
    path = Path(folder) / f"figures__vs__{_file_name(x)}.png"
    fig.savefig(path)
    plt.close(fig)
    return path
