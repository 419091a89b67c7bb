"""Fixed-step integration shared by every model (plant, object/contact, reference), and the conversion of a held
input to the Python floats its steps work on."""
from __future__ import annotations

import math
from typing import Callable

import numpy as np


def rk4_step_floats(f: Callable[[float, list], list], t: float, x: list, h: float) -> list:
    """One classical Runge-Kutta step of x' = f(t, x) from t to t + h, on lists of Python floats.

    The models' states have 9 to 33 entries: on lists the step costs less than numpy's per-call overhead
    on arrays that small, and the arithmetic is the same element by element (one rounding per + and *).
    """
    hh = 0.5 * h
    k1 = f(t, x)
    k2 = f(t + hh, [a + hh * b for a, b in zip(x, k1)])
    k3 = f(t + hh, [a + hh * b for a, b in zip(x, k2)])
    k4 = f(t + h, [a + h * b for a, b in zip(x, k3)])
    h6 = h / 6.0
    return [a + h6 * (b1 + 2.0 * (b2 + b3) + b4) for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)]


def rk4_step(f: Callable[[float, np.ndarray], np.ndarray], t: float, x: np.ndarray, h: float) -> np.ndarray:
    """:func:`rk4_step_floats` for an array state and a right-hand side on arrays (the same arithmetic)."""
    def f_floats(s: float, y: list) -> list:
        return np.asarray(f(s, np.array(y)), float).tolist()

    return np.array(rk4_step_floats(f_floats, t, np.asarray(x, float).tolist(), h))


def substep_count(step_s: float, max_internal_step_s: float, what: str = "step") -> int:
    """Number of equal internal steps that divide ``step_s`` without exceeding ``max_internal_step_s``.

    Any communication step is accepted (a master may shorten the last one); the internal step is then
    ``step_s / n``. A relative tolerance absorbs decimal steps (0.009 / 0.00025 gives exactly 36).
    """
    if not (step_s > 0.0 and max_internal_step_s > 0.0) or not math.isfinite(step_s):
        raise ValueError(f"{what}: step {step_s!r} s and internal step {max_internal_step_s!r} s must be "
                         f"finite and > 0")
    return max(1, math.ceil(step_s / max_internal_step_s * (1.0 - 1e-9)))


def float_list(values, size: int) -> list:
    """``size`` values as a list: a tuple of that length as it is (an FMU adapter's inputs, floats already), anything
    else through numpy (an array of ``size`` entries in any shape, a list)."""
    if type(values) is tuple and len(values) == size:
        return list(values)
    return np.asarray(values, float).reshape(size).tolist()
