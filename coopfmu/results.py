"""Writing and reading run results outside the master: the references and the engine runners write
``results.csv`` with the master's one writer (:class:`master.results.ResultsWriter`: the same header quoting
and number format, each row whole with one write) and summaries atomically (:func:`write_json_atomic`)."""
from __future__ import annotations

import csv
import time
from pathlib import Path
from typing import Callable, Iterable, Sequence, TypeVar

import numpy as np

from master.results import ResultsWriter, write_json_atomic

__all__ = ["CsvRecorder", "read_csv", "recorded_run", "write_json_atomic"]

T = TypeVar("T")


class CsvRecorder(ResultsWriter):
    """``results.csv`` with first column ``time`` and Real ``columns``, one row per sample (:meth:`write`),
    each row on disk whole as soon as it is written: a run that fails or is interrupted keeps every
    completed row and never a partial one."""

    def __init__(self, path: Path, columns: Sequence[str]):
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        self.columns = list(columns)
        super().__init__(path, ["time", *self.columns])

    def write(self, time_s: float, values: Iterable[float]) -> None:
        self.write_row([time_s, *values])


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
