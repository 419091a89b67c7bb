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

from master.errors import RunInterrupted
from master.results import ResultsWriter, write_json_atomic
from master.run import InterruptGuard

__all__ = ["CHUNK_ROWS", "CsvRecorder", "column_chunks", "read_csv", "read_csv_chunks",
           "decimation_stride", "read_csv_decimated", "recorded_run", "run_guarded", "ending",
           "write_json_atomic"]

T = TypeVar("T")


class CsvRecorder(ResultsWriter):
    """``results.csv`` with first column ``time`` and Real ``columns``, one row per sample (:meth:`write`),
    each row on disk whole as soon as it is written: a run that fails or is interrupted keeps every
    completed row and never a partial one."""

    def __init__(self, path: Path, columns: Sequence[str]):
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        self.columns = list(columns)
        #: the signal guard of the run (:func:`recorded_run`), checked after each row
        self.interrupts: InterruptGuard | None = None
        super().__init__(path, ["time", *self.columns])

    def write(self, time_s: float, values: Iterable[float]) -> None:
        self.write_row([time_s, *values])
        if self.interrupts is not None:
            self.interrupts.check()  # RunInterrupted after a signal: the run ends with this row


#: rows per chunk of :func:`read_csv_chunks` and :func:`column_chunks`: what a streaming reader holds at once
#: (a circle row is about 2 kB of text and 107 floats: 512 rows take about 1.5 MB; 4096 took 20 MB at the peak)
CHUNK_ROWS = 512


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
        # copies: a view would keep its whole chunk alive, and the chunks would add up to the whole file
        kept.append({name: values[(-offset) % stride::stride].copy() for name, values in chunk.items()})
        last = {name: values[-1:].copy() for name, values in chunk.items()} if (offset + n - 1) % stride else None
        offset += n
    if last is not None:
        kept.append(last)
    if not kept:
        with open(path, newline="", encoding="utf-8") as f:
            return {name: np.zeros(0) for name in _header(Path(path), f) if keep is None or keep(name)}
    return {name: np.concatenate([c[name] for c in kept]) for name in kept[0]}


def ending(stop: BaseException | None) -> tuple[str, str | None]:
    """(``status``, ``error``) of a run's summary that ``stop`` ended (None: it completed): ``interrupted`` after
    a signal or Ctrl-C, else ``failed``, the error naming the exception."""
    if stop is None:
        return "completed", None
    status = "interrupted" if isinstance(stop, KeyboardInterrupt) else "failed"
    return status, str(stop) if isinstance(stop, RunInterrupted) else f"{type(stop).__name__}: {stop}"


def run_guarded(body: Callable[[InterruptGuard], T],
                end: Callable[[BaseException | None], None]) -> tuple[T | None, BaseException | None]:
    """``body(interrupts)`` under the master's signal guard (:class:`master.run.InterruptGuard`: a first SIGINT or
    SIGTERM asks the run to stop where ``body`` calls ``interrupts.check()``, a second one cuts short what it
    waits for); then ``end(stop)`` whatever ended it, while signals are only recorded (the summary is always
    written). ``stop``: None, or the exception that ended ``body`` (the aborting ``RunInterrupted`` when a second
    signal stopped it inside an FMU). Returns ``(what body returned or None, stop)``."""
    with InterruptGuard() as interrupts:
        try:
            value, stop = body(interrupts), None
        except BaseException as exc:  # also SystemExit: the summary says how the run ended
            value, stop = None, interrupts.aborted if interrupts.aborted is not None else exc
        interrupts.phase = "closing"
        end(stop)
    return value, stop


def recorded_run(out_dir: Path | None, columns: Sequence[str], base_summary: dict,
                 simulate: Callable[[CsvRecorder | None], T]) -> tuple[T, float]:
    """Run ``simulate(recorder)`` recording into ``out_dir/results.csv`` (no files when ``out_dir`` is None)
    under the master's signal guard (:func:`run_guarded`): a SIGINT or SIGTERM ends it after the row being
    written (:meth:`CsvRecorder.write`).

    On any exception (also a signal) the CSV keeps every completed row and ``summary.json`` is written with
    ``base_summary``, ``status`` ("failed" | "interrupted"), ``error`` and ``samples_written``; then the
    exception is raised (``master.RunInterrupted`` after a signal, with its exit code 128 + N). Returns
    ``(what simulate returned, wall time [s])``.
    """
    recorder = CsvRecorder(Path(out_dir) / "results.csv", columns) if out_dir is not None else None
    wall0 = time.perf_counter()

    def body(interrupts: InterruptGuard) -> T:
        if recorder is not None:
            recorder.interrupts = interrupts
        return simulate(recorder)

    def end(stop: BaseException | None) -> None:
        if recorder is None:
            return
        recorder.close()
        if stop is not None:
            status, error = ending(stop)
            write_json_atomic(Path(out_dir) / "summary.json",
                              {**base_summary, "status": status, "error": error, "samples_written": recorder.rows,
                               "wall_time_s": time.perf_counter() - wall0})

    value, stop = run_guarded(body, end)
    if stop is not None:
        raise stop
    return value, time.perf_counter() - wall0
