"""Fixed-step integration shared by every model (plant, object/contact, reference)."""
from __future__ import annotations

import math
from typing import Callable

import numpy as np


def rk4_step(f: Callable[[float, np.ndarray], np.ndarray], t: float, x: np.ndarray, h: float) -> np.ndarray:
    """One classical Runge-Kutta step of x' = f(t, x) from t to t + h."""
    k1 = f(t, x)
    k2 = f(t + 0.5 * h, x + (0.5 * h) * k1)
    k3 = f(t + 0.5 * h, x + (0.5 * h) * k2)
    k4 = f(t + h, x + h * k3)
    return x + (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)


def substep_count(step_s: float, max_internal_step_s: float, what: str = "step") -> int:
    """Number of equal internal steps that divide ``step_s`` without exceeding ``max_internal_step_s``.

    Any communication step is accepted (a master may shorten the last one); the internal step is then
    ``step_s / n``. A relative tolerance absorbs decimal steps (0.009 / 0.00025 gives exactly 36).
    """
    if not (step_s > 0.0 and max_internal_step_s > 0.0) or not math.isfinite(step_s):
        raise ValueError(f"{what}: step {step_s!r} s and internal step {max_internal_step_s!r} s must be "
                         f"finite and > 0")
    return max(1, math.ceil(step_s / max_internal_step_s * (1.0 - 1e-9)))
