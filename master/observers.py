"""Observers of a run: the recorder (``results.csv`` and the in-memory columns) and the progress display.

As in libcosim's observer split, the execution calls them after each macro step; they read
values the algorithm already holds (outputs and inputs) and fetch only what it does not
(parameters, locals, unconnected inputs).

``results.csv``: header ``time,comp.var,...`` (csv-module quoting: names are
quoted only when needed), one row per macro step including ``t0``, comma
separated, floats with full precision (``repr``), Booleans as 1/0.  Each row is
flushed when written, so a failing FMU or Ctrl-C leaves a valid CSV up to the
last completed macro step.  ``summary.json`` (written atomically: temp file +
``os.replace``) holds the master's figures; see :func:`run_system`.
"""

from __future__ import annotations

import csv
import io
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from .fmu import VariableInfo

if TYPE_CHECKING:
    from .algorithm import FixedStepAlgorithm, Runtime

__all__ = ["Recorder", "make_progress"]


class Recorder:
    """Collects one row per macro step into preallocated arrays and ``results.csv``."""

    _DTYPES = {"Real": np.float64, "Integer": np.int64, "Boolean": np.bool_, "String": object}

    def __init__(self, algorithm: FixedStepAlgorithm, out_dir: Path | None, n_rows: int):
        self.names: list[str] = ["time"]
        self.types: list[str] = ["Real"]
        self.getters: list[Callable[[], Any]] = []
        self._extra_values: list[Any] = []
        extra_slots: list[tuple[Runtime, VariableInfo, int]] = []
        for cname, var in algorithm.system.record:
            rt = algorithm.rts[cname]
            self.names.append(f"{cname}.{var.name}")
            self.types.append(var.type)
            if var.name in rt.outs:
                self.getters.append(lambda o=rt.outs[var.name]: o.value)
            elif var.name in rt.ins:
                self.getters.append(lambda i=rt.ins[var.name]: i.value)
            else:  # parameters, locals, unconnected inputs: read at every row
                slot = len(self._extra_values)
                self._extra_values.append(None)
                extra_slots.append((rt, var, slot))
                self.getters.append(lambda slot=slot: self._extra_values[slot])
        by: dict[tuple[int, str], list[tuple[Runtime, VariableInfo, int]]] = {}
        for rt, var, slot in extra_slots:
            by.setdefault((id(rt), var.type), []).append((rt, var, slot))
        self._extra = []
        for items in by.values():
            rt = items[0][0]
            batch = rt.inst.batch(items[0][1].type, [v.vr for _, v, _ in items])
            self._extra.append((rt, batch, [s for _, _, s in items]))
        self.data = [np.empty(n_rows, dtype=self._DTYPES[t]) for t in self.types]
        self.count = 0
        self.file: io.TextIOBase | None = None
        self.writer = None
        if out_dir is not None:
            self.file = open(out_dir / "results.csv", "w", newline="", encoding="utf-8")
            self.writer = csv.writer(self.file, lineterminator="\n")
            self.writer.writerow(self.names)
            self.file.flush()

    def record(self, t: float) -> None:
        for rt, batch, slots in self._extra:
            for s, v in zip(slots, rt.inst.get_batch(batch)):
                self._extra_values[s] = v
        row = [t] + [g() for g in self.getters]
        k = self.count
        for col, v in zip(self.data, row):
            col[k] = v
        self.count = k + 1
        if self.writer is not None:
            self.writer.writerow([_csv_cell(v) for v in row])
            self.file.flush()  # a crash or Ctrl-C leaves complete rows only

    def close(self) -> None:
        if self.file is not None:
            self.file.flush()
            self.file.close()
            self.file = None

    def columns(self) -> dict[str, np.ndarray]:
        return {name: col[: self.count].copy() for name, col in zip(self.names, self.data)}


def _csv_cell(v: Any) -> Any:
    if isinstance(v, bool):
        return 1 if v else 0
    if isinstance(v, float):
        return repr(v)
    return v


# ----------------------------------------------------------------------------
# entry point
# ----------------------------------------------------------------------------


def make_progress(progress: Any, n_steps: int, label: str) -> tuple[Callable[[int, float], None], Callable[[], None]]:
    if callable(progress) and not isinstance(progress, bool):
        return (lambda k, t: progress(k, n_steps, t)), (lambda: None)
    show = sys.stderr.isatty() if progress is None else bool(progress)
    if not show:
        return (lambda k, t: None), (lambda: None)
    from tqdm import tqdm

    bar = tqdm(total=n_steps, unit="step", desc=label, file=sys.stderr, dynamic_ncols=True, mininterval=0.25)
    return (lambda k, t: bar.update(1)), bar.close
