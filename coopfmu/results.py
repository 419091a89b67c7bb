"""Writing run results: a CSV that is flushed as the run goes, and an atomically written summary."""
from __future__ import annotations

import csv
import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np


class CsvRecorder:
    """``results.csv`` with first column ``time``, one row per sample, flushed every ``flush_every`` rows.

    Rows are written only as whole lines at each flush, so the file is a valid CSV after every flush:
    a run that fails or is interrupted keeps every completed row and never a partial one.
    """

    def __init__(self, path: Path, columns: Sequence[str], flush_every: int = 50):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.columns = list(columns)
        self._file = open(self.path, "w", newline="")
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
    with open(path, newline="") as f:
        reader = csv.reader(f)
        header = next(reader)
        rows = [[float(v) for v in row] for row in reader if row]
    data = np.array(rows, float).reshape(-1, len(header))
    return {name: data[:, k] for k, name in enumerate(header)}


def _jsonable(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def write_json_atomic(path: Path, data: Mapping[str, Any]) -> None:
    """Write JSON through a temporary file and a rename, so a reader never sees half a file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name, suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(_jsonable(data), f, indent=2, sort_keys=False)
            f.write("\n")
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
