"""Performance indices of a run (spec §6): plain functions on sampled signals.

The L2 index of an error signal e over [t_a, t_b] is its RMS norm,

    L2[e] = sqrt( 1/(t_b - t_a) * int ||e||^2 dt ) ~ sqrt( 1/N * sum_k ||e(t_k)||^2 ),

evaluated on the uniform 9 ms samples. Errors are arrays of shape (N,) (a scalar signal, e.g. the force
error lambda - lambda_d in N) or (N, d) (a vector signal, e.g. the tool-tip error x - x_d in the world
frame, m); ||.|| is the Euclidean norm over the last axis.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Sample times are sums of a float step, so window edges are compared with this slack.
_TIME_SLACK_S = 1.0e-9


def _squared_norms(error: np.ndarray) -> np.ndarray:
    e = np.asarray(error, float)
    if e.ndim == 1:
        return e * e
    if e.ndim == 2:
        return np.einsum("ij,ij->i", e, e)
    raise ValueError(f"an error signal must have shape (N,) or (N, d), got {e.shape}")


def window_mask(time_s: np.ndarray, t_a_s: float | None = None, t_b_s: float | None = None) -> np.ndarray:
    """Boolean mask of the samples with t_a <= t <= t_b (either bound may be None: unbounded)."""
    t = np.asarray(time_s, float)
    mask = np.ones(t.shape, bool)
    if t_a_s is not None:
        mask &= t >= t_a_s - _TIME_SLACK_S
    if t_b_s is not None:
        mask &= t <= t_b_s + _TIME_SLACK_S
    return mask


def _select(error: np.ndarray, time_s: np.ndarray | None, t_a_s: float | None, t_b_s: float | None) -> np.ndarray:
    e = np.asarray(error, float)
    if time_s is None:
        if t_a_s is not None or t_b_s is not None:
            raise ValueError("a window [t_a, t_b] needs the sample times")
        selected = e
    else:
        t = np.asarray(time_s, float)
        if t.ndim != 1 or t.shape[0] != e.shape[0]:
            raise ValueError(f"{t.shape[0] if t.ndim == 1 else t.shape} sample times for {e.shape[0]} samples")
        if t.size > 2:
            steps = np.diff(t)
            if not np.allclose(steps, steps[0], rtol=1e-6, atol=_TIME_SLACK_S) or not steps[0] > 0.0:
                raise ValueError("the L2 index is a sample mean: the sample times must be uniformly increasing")
        selected = e[window_mask(t, t_a_s, t_b_s)]
    if selected.shape[0] == 0:
        raise ValueError(f"no samples in the window [{t_a_s}, {t_b_s}] s")
    return selected


def l2_index(error: np.ndarray, time_s: np.ndarray | None = None,
             t_a_s: float | None = None, t_b_s: float | None = None) -> float:
    """RMS norm of ``error`` over all samples, or over the window [t_a, t_b] of ``time_s`` (same unit as e)."""
    return float(np.sqrt(np.mean(_squared_norms(_select(error, time_s, t_a_s, t_b_s)))))


def running_l2_index(error: np.ndarray) -> np.ndarray:
    """L2(t_k) over [t_0, t_k] for every k (t_a = 0, t_b = t): ends at the whole-run index."""
    sq = _squared_norms(error)
    return np.sqrt(np.cumsum(sq) / np.arange(1, sq.size + 1))


def max_abs_error(error: np.ndarray, time_s: np.ndarray | None = None,
                  t_a_s: float | None = None, t_b_s: float | None = None) -> float:
    """Largest ||e(t_k)|| (|e| for a scalar signal) in the window."""
    return float(np.sqrt(np.max(_squared_norms(_select(error, time_s, t_a_s, t_b_s)))))


def rms_per_channel(signal: np.ndarray, time_s: np.ndarray | None = None,
                    t_a_s: float | None = None, t_b_s: float | None = None) -> np.ndarray:
    """RMS of each column of a (N, d) signal (e.g. the commands u in V, or qdot - qhat_dot in rad/s)."""
    s = _select(signal, time_s, t_a_s, t_b_s)
    return np.sqrt(np.mean(np.asarray(s, float) ** 2, axis=0))


class RunningL2:
    """:func:`l2_index` accumulated over chunks of samples (a run of any length, one chunk at a time):
    sqrt(sum_k ||e(t_k)||^2 / N) of every sample added; :meth:`value` is None before any."""

    def __init__(self) -> None:
        self.sum_squares = 0.0
        self.samples = 0

    def add(self, error: np.ndarray) -> None:
        sq = _squared_norms(error)
        self.sum_squares += float(np.sum(sq))
        self.samples += sq.shape[0]

    def value(self) -> float | None:
        return float(np.sqrt(self.sum_squares / self.samples)) if self.samples else None


class RunningChannelRMS:
    """:func:`rms_per_channel` of a (N, d) signal accumulated over chunks of samples; None before any."""

    def __init__(self) -> None:
        self.sum_squares: np.ndarray | float = 0.0
        self.samples = 0

    def add(self, signal: np.ndarray) -> None:
        s = np.asarray(signal, float)
        self.sum_squares = self.sum_squares + np.sum(s ** 2, axis=0)
        self.samples += s.shape[0]

    def value(self) -> np.ndarray | None:
        return np.sqrt(self.sum_squares / self.samples) if self.samples else None


def saturated_sample_count(saturation_flags: np.ndarray) -> int:
    """Number of samples in which at least one channel was saturated; flags (N,) or (N, d)."""
    flags = np.asarray(saturation_flags, bool)
    return int(np.count_nonzero(flags if flags.ndim == 1 else flags.any(axis=1)))


@dataclass(frozen=True)
class RobotPerformance:
    """Indices of one robot over one window."""

    position_l2_m: float
    force_l2_N: float
    position_max_m: float
    force_max_N: float
    command_rms_V: np.ndarray          # per joint
    velocity_error_rms_rad_s: np.ndarray  # per joint, qdot_true - qhat_dot
    velocity_error_max_rad_s: float    # max over samples and joints of |qdot_true - qhat_dot|
    saturated_samples: int


def robot_performance(time_s: np.ndarray, position_error_m: np.ndarray, force_error_N: np.ndarray,
                      command_V: np.ndarray, velocity_error_rad_s: np.ndarray, saturation_flags: np.ndarray,
                      t_a_s: float | None = None, t_b_s: float | None = None) -> RobotPerformance:
    """All §6 indices of one robot over [t_a, t_b] (default: the whole run)."""
    vel = _select(velocity_error_rad_s, time_s, t_a_s, t_b_s)
    sat = _select(np.asarray(saturation_flags, bool), time_s, t_a_s, t_b_s)
    return RobotPerformance(
        position_l2_m=l2_index(position_error_m, time_s, t_a_s, t_b_s),
        force_l2_N=l2_index(force_error_N, time_s, t_a_s, t_b_s),
        position_max_m=max_abs_error(position_error_m, time_s, t_a_s, t_b_s),
        force_max_N=max_abs_error(force_error_N, time_s, t_a_s, t_b_s),
        command_rms_V=rms_per_channel(command_V, time_s, t_a_s, t_b_s),
        velocity_error_rms_rad_s=np.sqrt(np.mean(vel ** 2, axis=0)),
        velocity_error_max_rad_s=float(np.max(np.abs(vel))),
        saturated_samples=saturated_sample_count(sat),
    )
