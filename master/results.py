"""What a run leaves behind: :class:`RunResult` and the atomically written ``summary.json``.

``summary.json`` is written via a temp file in the same folder and ``os.replace``, so a reader
never sees half a file; NaN/Inf are written as ``null`` (they are not JSON).
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

__all__ = ["RunResult", "write_json_atomic"]


@dataclass
class RunResult:
    """What :func:`run_system` returns (also attached as ``.result`` to the
    ``MasterError``/``KeyboardInterrupt`` it raises).

    ``summary``: the dict written to ``summary.json`` -- add keys and call
    :meth:`write_summary` to store them.  ``columns``: ``{"time": array, "comp.var":
    array, ...}`` with one entry per macro step (float64 for Real, int64 for
    Integer, bool for Boolean, object for String).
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


def write_json_atomic(path: Path, data: Mapping[str, Any]) -> Path:
    """Write JSON to ``path`` via a temp file in the same folder and ``os.replace``."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=str(path.parent))
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(_finite(data), f, indent=2, default=_json_default, allow_nan=False)
            f.write("\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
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
