"""Observers of a run (libcosim's ``observer``): the interface, the recorder and the progress displays.

The execution (:mod:`master.run`) tells every observer what happens, in this order:

* :meth:`Observer.simulation_initialized` -- once, after Initialization Mode: the values at ``t0`` are
  consistent; the :class:`ObservedRun` it gets says what runs and gives the observer its values
  (:meth:`ObservedRun.reader`);
* :meth:`Observer.step_complete` -- after every macro step, with the number of completed steps and the time;
* :meth:`Observer.run_ended` -- once, whatever ended the run (also a failure before ``t0``), before the FMUs
  are freed, with the summary as it stands (``status`` set).

An observer that raises in the first two ends the run (``failed``; ``KeyboardInterrupt``: ``interrupted``);
what it raises in :meth:`~Observer.run_ended` is reported in the summary's ``cleanup``.  Users add their own
with ``run_system(..., observers=[...])``; the recorder and the progress bar are observers like theirs.
Values come only through :meth:`ObservedRun.reader` (:meth:`master.algorithm.Algorithm.reader`), so an
observer works with every algorithm: it gets the values the exchange already holds, and only parameters,
locals and unconnected inputs cost an FMI call.

:class:`Recorder` streams ``results.csv`` (:class:`master.results.ResultsWriter`, one write per row, nothing
kept) and keeps the columns in memory only when asked (``keep_columns``), in chunks that grow with the rows
written, never preallocated for the stop time.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from .fmu import VariableInfo
from .results import ResultsWriter
from .system import System, split_name

__all__ = ["Observer", "ObservedRun", "Recorder", "ProgressBar", "ProgressCallback", "make_progress"]


@dataclass(frozen=True)
class ObservedRun:
    """What an observer learns when the run starts: the checked system, its macro steps, and a way to values.

    ``n_steps``: macro steps planned; ``start_time`` and ``macro_step`` in s (step ``k`` ends at
    ``start_time + k*macro_step``, computed from the integer ``k``).
    """

    system: System
    n_steps: int
    read_values: Callable[[Sequence[tuple[str, VariableInfo]]], Callable[[], list[Any]]]

    @property
    def start_time(self) -> float:
        return self.system.start_time

    @property
    def macro_step(self) -> float:
        return self.system.macro_step

    @property
    def recorded(self) -> list[str]:
        """The recorded variables (``record=``, default every output) as ``component.variable``."""
        return [f"{c}.{v.name}" for c, v in self.system.record]

    def reader(self, names: Sequence[str] | None = None) -> Callable[[], list[Any]]:
        """A function returning the current values of ``names`` (``component.variable``; default
        :attr:`recorded`), in that order; call it in :meth:`Observer.simulation_initialized` and
        :meth:`Observer.step_complete`.

        Raises:
            KeyError: a name that is no variable of the system.
        """
        if names is None:
            return self.read_values(self.system.record)
        return self.read_values([self._variable(n) for n in names])

    def _variable(self, name: str) -> tuple[str, VariableInfo]:
        components = self.system.components
        sp = split_name(name, components)
        if sp is None or sp[1] not in components[sp[0]].model.variables:
            raise KeyError(f"{name!r} is no variable of the system (components: {sorted(components)})")
        return sp[0], components[sp[0]].model.variables[sp[1]]


class Observer:
    """Base of the run's observers: override what you need (each does nothing here)."""

    def simulation_initialized(self, run: ObservedRun) -> None:
        """After Initialization Mode, before the first step: the values at ``run.start_time``."""

    def step_complete(self, step: int, time_s: float) -> None:
        """Macro step number ``step`` (1, 2, ...) is complete: the values at ``time_s``."""

    def run_ended(self, summary: Mapping[str, Any]) -> None:
        """The run ended (``summary["status"]``); the FMUs are still loaded."""


_DTYPES = {"Real": np.float64, "Integer": np.int64, "Boolean": np.bool_, "String": object}
_CHUNK_ROWS = 4096


class _ColumnStore:
    """Columns kept in memory: chunks of :data:`_CHUNK_ROWS` rows, added as rows arrive; :meth:`columns` joins
    them once, a column at a time, letting go of each column's chunks as it goes (so the peak is the
    columns and one column's chunks, not twice the columns)."""

    def __init__(self, names: Sequence[str], types: Sequence[str]):
        self.names = list(names)
        self.dtypes = [_DTYPES[t] for t in types]
        self.chunks: list[list[np.ndarray | None]] = []
        self.fill = _CHUNK_ROWS
        self._joined: dict[str, np.ndarray] | None = None

    def append(self, row: Sequence[Any]) -> None:
        if self.fill == _CHUNK_ROWS:
            self.chunks.append([np.empty(_CHUNK_ROWS, dtype=d) for d in self.dtypes])
            self.fill = 0
        k = self.fill
        for col, v in zip(self.chunks[-1], row):
            col[k] = v
        self.fill = k + 1

    def columns(self) -> dict[str, np.ndarray]:
        if self._joined is None:
            out = {}
            for j, (name, dtype) in enumerate(zip(self.names, self.dtypes)):
                parts = [chunk[j] for chunk in self.chunks]
                if parts:
                    parts[-1] = parts[-1][: self.fill]
                out[name] = np.concatenate(parts) if parts else np.zeros(0, dtype=dtype)
                for chunk in self.chunks:
                    chunk[j] = None
            self._joined, self.chunks = out, []
        return self._joined


class Recorder(Observer):
    """``results.csv`` (when ``path`` is given) and, with ``keep_columns``, the columns in memory: a row at
    ``t0`` and after every macro step, ``time`` first, then the system's recorded variables."""

    def __init__(self, path: Path | None, keep_columns: bool):
        self.path = path
        self.keep_columns = keep_columns
        self.names: list[str] = []
        self.writer: ResultsWriter | None = None
        self._store: _ColumnStore | None = None
        self._read: Callable[[], list[Any]] = list

    def simulation_initialized(self, run: ObservedRun) -> None:
        self.names = ["time", *run.recorded]
        types = ["Real", *(v.type for _, v in run.system.record)]
        self._read = run.reader()
        if self.path is not None:
            self.writer = ResultsWriter(self.path, self.names, types)
        if self.keep_columns:
            self._store = _ColumnStore(self.names, types)
        self._row(run.start_time)

    def step_complete(self, step: int, time_s: float) -> None:
        self._row(time_s)

    def _row(self, time_s: float) -> None:
        row = [time_s, *self._read()]
        if self.writer is not None:
            self.writer.write_row(row)
        if self._store is not None:
            self._store.append(row)

    def run_ended(self, summary: Mapping[str, Any]) -> None:
        if self.writer is not None:
            self.writer.close()

    @property
    def rows_written(self) -> int | None:
        """Data rows in ``results.csv`` (``None``: no file)."""
        return self.writer.rows if self.writer is not None else None

    def columns(self) -> dict[str, np.ndarray]:
        """The kept columns (``{"time": []}`` when none were kept or the run ended before ``t0``)."""
        if self._store is None:
            return {"time": np.zeros(0)}
        return self._store.columns()


class ProgressCallback(Observer):
    """``callback(step, n_steps, time_s)`` after every macro step (``run_system(progress=callable)``)."""

    def __init__(self, callback: Callable[[int, int, float], None]):
        self.callback = callback
        self.n_steps = 0

    def simulation_initialized(self, run: ObservedRun) -> None:
        self.n_steps = run.n_steps

    def step_complete(self, step: int, time_s: float) -> None:
        self.callback(step, self.n_steps, time_s)


class ProgressBar(Observer):
    """A tqdm bar with ETA on stderr."""

    def __init__(self, label: str):
        self.label = label
        self.bar: Any = None

    def simulation_initialized(self, run: ObservedRun) -> None:
        from tqdm import tqdm

        self.bar = tqdm(total=run.n_steps, unit="step", desc=self.label, file=sys.stderr, dynamic_ncols=True,
                        mininterval=0.25)

    def step_complete(self, step: int, time_s: float) -> None:
        self.bar.update(1)

    def run_ended(self, summary: Mapping[str, Any]) -> None:
        if self.bar is not None:
            self.bar.close()


def make_progress(progress: bool | Callable[[int, int, float], None] | None, label: str) -> Observer | None:
    """The progress observer ``run_system(progress=...)`` asks for: a callable is called, ``None`` shows a bar on
    a terminal only, ``True``/``False`` force it."""
    if callable(progress) and not isinstance(progress, bool):
        return ProgressCallback(progress)
    show = sys.stderr.isatty() if progress is None else bool(progress)
    return ProgressBar(label) if show else None
