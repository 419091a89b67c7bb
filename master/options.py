"""The master's options: the names a user may choose from, and the checks of command-line values.

This module imports nothing of the master, so that every other module can use it (the SSP reader
checks ``cf:Algorithm`` against :data:`ALGORITHMS` without importing the algorithm that runs it).

* :data:`ALGORITHMS` -- ``gauss-seidel`` | ``jacobi`` (:func:`master.algorithm.make_algorithm`);
* :data:`FEEDTHROUGH` -- ``resolve`` | ``delay`` (what a direct-feedthrough output is at a communication
  point, :mod:`master.algorithm`);
* :func:`check_choice` -- a value of one of these, or a :class:`ValueError` naming the option;
* argparse types that name the option in their message (argparse prefixes it): :func:`positive_seconds`,
  :func:`positive_int`, :func:`folder_path`.
"""

from __future__ import annotations

import argparse
import math
from typing import Sequence

__all__ = ["ALGORITHMS", "FEEDTHROUGH", "check_choice", "positive_seconds", "positive_int", "folder_path"]

#: the master algorithms, in the order ``--help`` lists them; the first is the default
ALGORITHMS = ("gauss-seidel", "jacobi")
#: direct feedthrough re-evaluated at communication points (``resolve``), or read after doStep only (``delay``)
FEEDTHROUGH = ("resolve", "delay")


def check_choice(option: str, value: str | None, allowed: Sequence[str]) -> None:
    """``None`` or one of ``allowed``; else :class:`ValueError` naming ``option`` and the choices."""
    if value is not None and value not in allowed:
        raise ValueError(f"{option} must be one of {tuple(allowed)}, got {value!r}")


def positive_seconds(text: str) -> float:
    """A command-line time (``--step-size``, ``--stop-time``, ``--real-time``, ``--connect-timeout``): a finite
    number > 0 in s."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return value


def positive_int(text: str) -> int:
    """A command-line count (``--workers``, ``--samples``): an integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {text!r}")
    return value


def folder_path(text: str) -> str:
    """An output folder (``--out``): a non-empty path (an empty one would mean the current directory)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a folder, got an empty path")
    return text
