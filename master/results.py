"""What a run leaves behind: ``results.csv`` (:class:`ResultsWriter`), the atomically written ``summary.json``
(:func:`write_json_atomic`) and what :func:`~master.run.run_system` returns (:class:`RunResult`).

``results.csv`` -- the one writer of the project (the master's recorder, the scenarios' references and the
runners of the other engines, ``coopfmu/engines.py``, use it):

* header ``time,comp.var,...``; a name or a String value is quoted only when it holds ``,`` ``"`` or a line
  break (``"a,b"``, quotes doubled);
* one row per communication point: Real as ``repr`` (reads back to the same binary value), Integer as
  digits, Boolean as ``1``/``0``;
* every row reaches the file whole: it is written with **one** ``os.write`` on an unbuffered file, so a run
  that is killed or fails leaves the rows it completed and never half of one; a write that fails or
  stops short (disk full, ``ulimit -f``) is cut back to the last whole row and raises
  :class:`~master.errors.ResultsWriteError` naming the file and the OS error.

``summary.json`` is written through :func:`atomic_output` (a temporary file in the same folder, then
``os.replace``), so a reader never sees half a file and nothing ``.tmp`` is left behind, whatever
exception (also ``KeyboardInterrupt``) stops the writing; NaN/Inf are written as ``null`` (they are not JSON).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import secrets
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping, Sequence

import numpy as np

from .errors import ResultsWriteError

__all__ = ["RunResult", "ResultsWriter", "write_json_atomic", "atomic_output", "csv_text"]


def csv_text(text: str) -> str:
    """A CSV cell for ``text``: quoted (quotes doubled) only when it holds a comma, a quote or a line break."""
    if any(c in text for c in ',"\r\n'):
        return '"' + text.replace('"', '""') + '"'
    return text


def _real(v: Any) -> str:
    return repr(float(v))


def _integer(v: Any) -> str:
    return str(int(v))


def _boolean(v: Any) -> str:
    return "1" if v else "0"


def _string(v: Any) -> str:
    return csv_text(str(v))


#: FMI type -> how a value of it is written
CELL_FORMATS: dict[str, Callable[[Any], str]] = {"Real": _real, "Integer": _integer, "Boolean": _boolean,
                                                 "String": _string}


class ResultsWriter:
    """``results.csv`` written row by row, each row with one write (see the module docstring).

    ``names``: the columns, ``time`` first; ``types``: their FMI types (default: all Real).
    ``rows``: the rows written so far (without the header).
    """

    def __init__(self, path: str | os.PathLike, names: Sequence[str], types: Sequence[str] | None = None):
        self.path = Path(path)
        self.names = list(names)
        types = list(types) if types is not None else ["Real"] * len(self.names)
        if len(types) != len(self.names):
            raise ValueError(f"{self.path}: {len(self.names)} column names but {len(types)} types")
        self._formats = [CELL_FORMATS[t] for t in types]
        self._all_real = all(t == "Real" for t in types)
        self.rows = 0
        self._size = 0
        try:
            self._fd: int | None = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC, 0o644)
        except OSError as e:
            raise ResultsWriteError(self.path, e, "create") from e
        self._write((",".join(csv_text(n) for n in self.names) + "\n").encode("utf-8"))

    def write_row(self, values: Sequence[Any]) -> None:
        """One row: a value per column, in the order of ``names``."""
        if len(values) != len(self._formats):
            raise ValueError(f"{self.path}: a row of {len(values)} values for {len(self._formats)} columns")
        if self._all_real:  # the common case at C speed: the same text as _real gives
            line = ",".join(map(repr, map(float, values))) + "\n"
        else:
            line = ",".join([f(v) for f, v in zip(self._formats, values)]) + "\n"
        self._write(line.encode("utf-8"))
        self.rows += 1

    def _write(self, data: bytes) -> None:
        if self._fd is None:
            raise ResultsWriteError(self.path, OSError(0, "the file is closed"))
        try:
            written = os.write(self._fd, data)
            if written != len(data):  # short: write the rest to learn why (or to finish an interrupted write)
                written += os.write(self._fd, data[written:])
            if written != len(data):
                raise OSError(0, f"short write: {written} of {len(data)} bytes")
        except OSError as e:
            self._cut_to_whole_rows()
            raise ResultsWriteError(self.path, e) from e
        self._size += written

    def _cut_to_whole_rows(self) -> None:
        with contextlib.suppress(OSError):
            os.ftruncate(self._fd, self._size)

    def close(self) -> None:
        """Close the file (every row is written already); closing twice does nothing."""
        if self._fd is not None:
            fd, self._fd = self._fd, None
            os.close(fd)

    def __enter__(self) -> "ResultsWriter":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


@dataclass
class RunResult:
    """What :func:`run_system` returns (also attached as ``.result`` to the
    ``MasterError``/``KeyboardInterrupt`` it raises).

    ``summary``: the dict written to ``summary.json`` -- add keys and call
    :meth:`write_summary` to store them.  ``columns``: ``{"time": array, "comp.var":
    array, ...}`` with one entry per macro step (float64 for Real, int64 for
    Integer, bool for Boolean, object for String); empty when the run was asked not to keep them
    (``keep_columns=False``: the values are in ``results.csv`` only).
    """

    summary: dict[str, Any]
    columns: dict[str, np.ndarray]
    out_dir: Path | None

    @property
    def time(self) -> np.ndarray:
        return self.columns["time"]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def to_structured(self) -> np.ndarray:
        """The columns as a numpy structured array (field names ``comp.var``)."""
        names = list(self.columns)
        arr = np.empty(len(self.time), dtype=[(n, self.columns[n].dtype) for n in names])
        for n in names:
            arr[n] = self.columns[n]
        return arr

    def write_summary(self) -> Path:
        """(Re)write ``summary.json`` atomically with the current ``summary``."""
        if self.out_dir is None:
            raise ValueError("run had no out_dir")
        return write_json_atomic(self.out_dir / "summary.json", self.summary)


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike) -> Iterator[Path]:
    """A temporary path in ``path``'s folder to write to; moved to ``path`` (``os.replace``) when the block ends
    normally, removed when any exception ends it (``KeyboardInterrupt`` too), so nothing ``.tmp`` is left."""
    path = Path(path)
    tmp = _new_temporary(path)
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _new_temporary(path: Path) -> Path:
    """An empty new ``NAME.xxxxxxxx.tmp`` beside ``path``, with the permissions the umask gives a new file
    (``tempfile.mkstemp`` makes it private, and the file keeps that when it is moved into place)."""
    while True:
        tmp = path.with_name(f"{path.name}.{secrets.token_hex(4)}.tmp")
        try:
            os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o666))
            return tmp
        except FileExistsError:
            continue


def write_json_atomic(path: str | os.PathLike, data: Mapping[str, Any]) -> Path:
    """Write JSON to ``path`` via a temp file in the same folder and ``os.replace`` (:func:`atomic_output`)."""
    path = Path(path)
    with atomic_output(path) as tmp:
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump(_finite(data), f, indent=2, default=_json_default, allow_nan=False)
            f.write("\n")
            f.flush()
            os.fsync(f.fileno())
    return path


def _finite(o: Any) -> Any:
    """NaN/Inf are not JSON: write them as null."""
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: _finite(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite(v) for v in o]
    return o


def _json_default(o: Any) -> Any:
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (Path, set)):
        return str(o) if isinstance(o, Path) else sorted(o)
    raise TypeError(f"{type(o).__name__} is not JSON serializable")
