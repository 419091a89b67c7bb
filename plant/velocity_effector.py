"""Velocity-controlled end-effector points for the Erhart–Hirche scenario (spec §7.2, §7.5 b).

Each end effector i is a point ``x_i`` in the horizontal world plane (frame W, metres) that
follows a commanded reference velocity ``v_i^r`` (m/s), either

* exactly (``velocity_lag_s == 0``): ``dx_i/dt = v_i^r``, with ``v_i^r`` held over the step, or
* through a first-order lag ``tau_v dv_i/dt = v_i^r - v_i``, ``dx_i/dt = v_i`` [A].

Both cases are linear with a constant input over a step, so :meth:`VelocityEffectors.step`
uses the exact solution (no integration error, any step size).

State vector layout (``get_state`` / ``set_state``), 4 N floats for N end effectors::

    [x_1, y_1, ..., x_N, y_N,  vx_1, vy_1, ..., vx_N, vy_N]     (m, m/s)

Velocity output: with a lag it is the state ``v_i`` (continuous). Without a lag the velocity
jumps at the sample instants, and the output is the velocity the end effector holds over the
coming step, i.e. the current reference input (direct feedthrough ``v_i = v_i^r``); until a new
reference is set it is the one held over the last step (the left limit). Passing this output to
the object component after the reference is set makes its linear extrapolation of the
end-effector positions exact over the step.

The state vector keeps ``v_i`` for both cases; with no lag it equals the reference held over
the last step. The reference velocities themselves are inputs, not state.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from foundation.typed import NON_NEGATIVE, Typed, param


@dataclass(frozen=True)
class VelocityEffectorParams(Typed):
    """The two end effectors of the seed-002 scenario (defaults: at rest on the grasp points of the 0.48 m
    object centred at the origin, no lag)."""

    velocity_lag_s: float = param(0.0, "tau_v of tau_v dv/dt = v^r - v; 0 = the end effector follows v^r "
                                       "exactly", NON_NEGATIVE)
    start1_m: tuple[float, float] = param((-0.24, 0.0), "initial position of end effector 1, world frame (at rest)")
    start2_m: tuple[float, float] = param((0.24, 0.0), "initial position of end effector 2, world frame (at rest)")


class VelocityEffectors:
    """N planar end-effector points driven by reference velocities.

    Args:
        initial_positions_m: N points ``[x, y]`` in W (m); the end effectors start at rest.
        velocity_lag_s: ``tau_v`` (s); 0 means the reference velocity is followed exactly.
    """

    @classmethod
    def of(cls, params: VelocityEffectorParams) -> "VelocityEffectors":
        return cls([params.start1_m, params.start2_m], params.velocity_lag_s)

    def __init__(self, initial_positions_m: Sequence[Sequence[float]], velocity_lag_s: float = 0.0) -> None:
        positions = [[float(c) for c in p] for p in initial_positions_m]
        if not positions or any(len(p) != 2 for p in positions):
            raise ValueError(f"initial_positions_m must be a non-empty list of [x, y] points, got {initial_positions_m!r}")
        if not all(math.isfinite(c) for p in positions for c in p):
            raise ValueError(f"initial_positions_m must be finite, got {initial_positions_m!r}")
        velocity_lag_s = float(velocity_lag_s)
        if not (math.isfinite(velocity_lag_s) and velocity_lag_s >= 0.0):
            raise ValueError(f"velocity_lag_s must be >= 0 s (0 = no lag), got {velocity_lag_s!r}")
        self.velocity_lag_s = velocity_lag_s
        self.n_effectors = len(positions)
        self._position_m = positions
        self._velocity_m_s = [[0.0, 0.0] for _ in positions]
        self._reference_velocity_m_s = [[0.0, 0.0] for _ in positions]

    # -- inputs -------------------------------------------------------------------------------
    def set_reference_velocity(self, index: int, velocity_m_s: Sequence[float]) -> None:
        """Set ``v_index^r`` (m/s, W frame), 0-based index; held until set again."""
        vx, vy = float(velocity_m_s[0]), float(velocity_m_s[1])
        if not (math.isfinite(vx) and math.isfinite(vy)):
            raise ValueError(f"reference velocity of end effector {index + 1} is not finite: {velocity_m_s!r}")
        self._reference_velocity_m_s[index] = [vx, vy]

    def set_reference_velocities(self, velocities_m_s: Sequence[Sequence[float]]) -> None:
        """Set all reference velocities, shape (N, 2), m/s."""
        if len(velocities_m_s) != self.n_effectors:
            raise ValueError(f"expected {self.n_effectors} reference velocities, got {len(velocities_m_s)}")
        for i, v in enumerate(velocities_m_s):
            self.set_reference_velocity(i, v)

    # -- outputs ------------------------------------------------------------------------------
    def position_m(self, index: int) -> tuple[float, float]:
        """Position of end effector ``index`` (0-based) in W, m."""
        p = self._position_m[index]
        return p[0], p[1]

    def velocity_m_s(self, index: int) -> tuple[float, float]:
        """Velocity of end effector ``index`` in W, m/s (no lag: the reference held over the coming step)."""
        v = self._reference_velocity_m_s[index] if self.velocity_lag_s == 0.0 else self._velocity_m_s[index]
        return v[0], v[1]

    @property
    def positions_m(self) -> np.ndarray:
        return np.array(self._position_m, dtype=float)

    @property
    def velocities_m_s(self) -> np.ndarray:
        """All velocity outputs, shape (N, 2), m/s (see :meth:`velocity_m_s`)."""
        return np.array([self.velocity_m_s(i) for i in range(self.n_effectors)], dtype=float)

    # -- dynamics -----------------------------------------------------------------------------
    def step(self, dt_s: float) -> None:
        """Advance by ``dt_s`` (s) with the reference velocities held; exact solution."""
        if not dt_s > 0.0:
            raise ValueError(f"step size must be > 0 s, got {dt_s!r}")
        tau = self.velocity_lag_s
        if tau == 0.0:
            for p, v, vr in zip(self._position_m, self._velocity_m_s, self._reference_velocity_m_s):
                p[0] += vr[0] * dt_s
                p[1] += vr[1] * dt_s
                v[0], v[1] = vr[0], vr[1]
            return
        decay = math.exp(-dt_s / tau)
        # integral of the decaying velocity error over the step: tau (1 - exp(-dt/tau))
        error_travel_s = -tau * math.expm1(-dt_s / tau)
        for p, v, vr in zip(self._position_m, self._velocity_m_s, self._reference_velocity_m_s):
            for k in (0, 1):
                error = v[k] - vr[k]
                p[k] += vr[k] * dt_s + error * error_travel_s
                v[k] = vr[k] + error * decay

    # -- state --------------------------------------------------------------------------------
    def get_state(self) -> np.ndarray:
        """Flat state vector (layout in the module docstring)."""
        return np.array([c for p in self._position_m for c in p] + [c for v in self._velocity_m_s for c in v],
                        dtype=float)

    def set_state(self, state: Sequence[float]) -> None:
        """Restore a vector from :meth:`get_state` (bit-exact)."""
        values = [float(s) for s in state]
        n = self.n_effectors
        if len(values) != 4 * n:
            raise ValueError(f"state vector must have {4 * n} entries, got {len(values)}")
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"state vector must be finite, got {values!r}")
        self._position_m = [[values[2 * i], values[2 * i + 1]] for i in range(n)]
        self._velocity_m_s = [[values[2 * n + 2 * i], values[2 * n + 2 * i + 1]] for i in range(n)]
        if self.velocity_lag_s == 0.0:
            # without a lag the held velocity is the reference; restoring it keeps the output continuous
            self._reference_velocity_m_s = [list(v) for v in self._velocity_m_s]
