"""Writing and reading run results outside the master: the references and the engine runners write
``results.csv`` with the master's one writer (:class:`master.results.ResultsWriter`: the same header quoting
and number format, each row whole with one write) and summaries atomically (:func:`write_json_atomic`)."""
from __future__ import annotations

import csv
import itertools
import math
import time
from pathlib import Path
from typing import Callable, Iterable, Iterator, Mapping, Sequence, TypeVar

import numpy as np

from master.results import ResultsWriter, write_json_atomic

__all__ = ["CHUNK_ROWS", "CsvRecorder", "column_chunks", "read_csv", "read_csv_chunks",
           "decimation_stride", "read_csv_decimated", "recorded_run", "write_json_atomic"]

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


#: rows per chunk of :func:`read_csv_chunks` and :func:`column_chunks`: what a streaming reader holds at once
CHUNK_ROWS = 4096


def _header(path: Path, f) -> list[str]:
    line = f.readline()
    if not line.strip():
        raise ValueError(f"{path}: no header line (an empty file)")
    return next(csv.reader([line]))


def read_csv_chunks(path: Path, chunk_rows: int = CHUNK_ROWS,
                    keep: Callable[[str], bool] | None = None) -> Iterator[dict[str, np.ndarray]]:
    """The columns of a results CSV (numbers only; those whose name ``keep`` accepts, default all) as float
    arrays keyed by header name, ``chunk_rows`` rows at a time: what a reader of a run of any length holds at
    once is one chunk. Values read back exactly (the writer writes ``repr``)."""
    with open(path, newline="", encoding="utf-8") as f:
        header = _header(Path(path), f)
        wanted = [k for k, name in enumerate(header) if keep is None or keep(name)]
        while True:
            lines = [line for line in itertools.islice(f, chunk_rows) if line.strip()]
            if not lines:
                return
            if any(line.count(",") != len(header) - 1 for line in (lines[0], lines[-1])):
                raise ValueError(f"{path}: rows of another number of values than the {len(header)} columns "
                                 "of its header")
            data = np.loadtxt(lines, delimiter=",", ndmin=2, dtype=float, usecols=wanted)
            yield {header[k]: data[:, j] for j, k in enumerate(wanted)}


def column_chunks(columns: Mapping[str, np.ndarray], chunk_rows: int = CHUNK_ROWS) -> Iterator[dict[str, np.ndarray]]:
    """``columns`` (equal lengths) in the chunks :func:`read_csv_chunks` reads them in (so a figure accumulated
    over chunks is the same number from memory and from the file)."""
    n = len(next(iter(columns.values()))) if columns else 0
    for start in range(0, n, chunk_rows):
        yield {name: np.asarray(values)[start:start + chunk_rows] for name, values in columns.items()}


def _data_rows(path: Path) -> int:
    with open(path, "rb") as f:
        return max(0, sum(1 for line in f if line.strip()) - 1)


def read_csv(path: Path, max_rows: int | None = None) -> dict[str, np.ndarray]:
    """Columns of a results CSV as float arrays keyed by header name; with ``max_rows``, at most about that many
    rows, evenly spaced (:func:`read_csv_decimated`)."""
    if max_rows is not None:
        return read_csv_decimated(path, max_rows)
    with open(path, newline="", encoding="utf-8") as f:
        header = _header(Path(path), f)
        rows = [[float(v) for v in row] for row in csv.reader(f) if row]
    data = np.array(rows, float).reshape(-1, len(header))
    return {name: data[:, k] for k, name in enumerate(header)}


def decimation_stride(path: Path, max_rows: int) -> int:
    """k = ceil(rows / max_rows) of a results CSV: :func:`read_csv_decimated` keeps every k-th row (k = 1: all)."""
    return max(1, math.ceil(_data_rows(path) / max_rows))


def read_csv_decimated(path: Path, max_rows: int, keep: Callable[[str], bool] | None = None) -> dict[str, np.ndarray]:
    """Every k-th row of a results CSV (:func:`decimation_stride`: all rows when they are no more than
    ``max_rows``) and the last one, of the columns ``keep`` accepts (default all), read in chunks: what it holds
    does not grow with the run (plots of a long run)."""
    stride = decimation_stride(path, max_rows)
    kept: list[dict[str, np.ndarray]] = []
    offset, last = 0, None
    for chunk in read_csv_chunks(path, keep=keep):
        n = len(next(iter(chunk.values())))
        kept.append({name: values[(-offset) % stride::stride] for name, values in chunk.items()})
        last = {name: values[-1:] for name, values in chunk.items()} if (offset + n - 1) % stride else None
        offset += n
    if last is not None:
        kept.append(last)
    if not kept:
        with open(path, newline="", encoding="utf-8") as f:
            return {name: np.zeros(0) for name in _header(Path(path), f) if keep is None or keep(name)}
    return {name: np.concatenate([c[name] for c in kept]) for name in kept[0]}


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
