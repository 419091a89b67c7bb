"""Writing run results: a CSV that is flushed as the run goes; summaries are written atomically with
the master's :func:`master.run.write_json_atomic` (re-exported here)."""
from __future__ import annotations

import csv
import time
from pathlib import Path
from typing import Callable, Iterable, Sequence, TypeVar

import numpy as np

from master.run import write_json_atomic

__all__ = ["CsvRecorder", "read_csv", "recorded_run", "write_json_atomic"]

T = TypeVar("T")


class CsvRecorder:
    """``results.csv`` with first column ``time``, one row per sample, flushed every ``flush_every`` rows.

    Rows are written only as whole lines at each flush, so the file is a valid CSV after every flush:
    a run that fails or is interrupted keeps every completed row and never a partial one.
    """

    def __init__(self, path: Path, columns: Sequence[str], flush_every: int = 50):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.columns = list(columns)
        self._file = open(self.path, "w", newline="", encoding="utf-8")
        self._file.write(",".join(_csv_name(c) for c in ["time", *self.columns]) + "\n")
        self._file.flush()
        self._flush_every = flush_every
        self._lines: list[str] = []
        self.rows = 0

    def write(self, time_s: float, values: Iterable[float]) -> None:
        self._lines.append(",".join([repr(float(time_s)), *(repr(float(v)) for v in values)]) + "\n")
        self.rows += 1
        if len(self._lines) >= self._flush_every:
            self.flush()

    def flush(self) -> None:
        if self._lines and not self._file.closed:
            self._file.write("".join(self._lines))
            self._file.flush()
            self._lines.clear()

    def close(self) -> None:
        if not self._file.closed:
            self.flush()
            self._file.close()

    def __enter__(self) -> "CsvRecorder":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _csv_name(name: str) -> str:
    """Quote a header name only when CSV requires it (FMI cross-check convention)."""
    if any(ch in name for ch in ',"\n '):
        return '"' + name.replace('"', '""') + '"'
    return name


def read_csv(path: Path) -> dict[str, np.ndarray]:
    """Columns of a results CSV as float arrays keyed by header name."""
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.reader(f)
        header = next(reader)
        rows = [[float(v) for v in row] for row in reader if row]
    data = np.array(rows, float).reshape(-1, len(header))
    return {name: data[:, k] for k, name in enumerate(header)}


def recorded_run(out_dir: Path | None, columns: Sequence[str], base_summary: dict,
                 simulate: Callable[[CsvRecorder | None], T]) -> tuple[T, float]:
    """Run ``simulate(recorder)`` recording into ``out_dir/results.csv`` (no files when ``out_dir`` is None).

    On any exception (also Ctrl-C) the CSV keeps every completed row and ``summary.json`` is written with
    ``base_summary``, ``status`` ("failed" | "interrupted"), ``error`` and ``samples_written``; then the
    exception is re-raised. Returns ``(what simulate returned, wall time [s])``.
    """
    recorder = CsvRecorder(Path(out_dir) / "results.csv", columns) if out_dir is not None else None
    wall0 = time.perf_counter()
    try:
        value = simulate(recorder)
    except BaseException as exc:
        if recorder is not None:
            recorder.close()
            status = "interrupted" if isinstance(exc, KeyboardInterrupt) else "failed"
            write_json_atomic(Path(out_dir) / "summary.json",
                              {**base_summary, "status": status,
                               "error": f"{type(exc).__name__}: {exc}", "samples_written": recorder.rows,
                               "wall_time_s": time.perf_counter() - wall0})
        raise
    wall = time.perf_counter() - wall0
    if recorder is not None:
        recorder.close()
    return value, wall
