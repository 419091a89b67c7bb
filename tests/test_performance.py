"""Performance indices (spec §6)."""
from __future__ import annotations

import numpy as np
import pytest

from controller.performance import (l2_index, max_abs_error, rms_per_channel, robot_performance, running_l2_index,
                                    saturated_sample_count, window_mask)

H = 0.009


def sample_times(duration_s: float) -> np.ndarray:
    return np.arange(int(round(duration_s / H)) + 1) * H


def test_l2_of_a_constant_is_its_magnitude():
    t = sample_times(2.0)
    assert l2_index(np.full(t.size, -0.7)) == pytest.approx(0.7, rel=1e-14)
    vector = np.tile([0.003, -0.004, 0.0], (t.size, 1))       # |e| = 5 mm
    assert l2_index(vector) == pytest.approx(0.005, rel=1e-14)
    assert max_abs_error(vector) == pytest.approx(0.005, rel=1e-14)


def test_l2_of_a_sine_over_whole_periods():
    period = 0.9                                     # 100 samples per period
    t = np.arange(5 * 100) * H                       # five whole periods, endpoint excluded
    amplitude = 2.5
    e = amplitude * np.sin(2 * np.pi * t / period + 0.3)
    assert l2_index(e) == pytest.approx(amplitude / np.sqrt(2), rel=1e-12)
    # A circle of radius r traced uniformly: |e| = r at every sample.
    circle = np.column_stack([np.zeros_like(t), np.cos(2 * np.pi * t / period), np.sin(2 * np.pi * t / period)])
    assert l2_index(0.05 * circle) == pytest.approx(0.05, rel=1e-12)
    np.testing.assert_allclose(rms_per_channel(circle), [0.0, 1 / np.sqrt(2), 1 / np.sqrt(2)], rtol=1e-12, atol=1e-15)


def test_running_index_ends_at_the_whole_run_value():
    rng = np.random.default_rng(0)
    e = rng.normal(size=(1445, 3))
    running = running_l2_index(e)
    assert running.shape == (1445,)
    assert running[-1] == pytest.approx(l2_index(e), rel=1e-12)
    assert running[0] == pytest.approx(np.linalg.norm(e[0]), rel=1e-12)
    k = 400
    assert running[k] == pytest.approx(l2_index(e[:k + 1]), rel=1e-12)


def test_window_selection():
    t = sample_times(13.005)
    e = np.where((t >= 1.0) & (t <= 11.0), 2.0, 0.0)    # non-zero only in the motion window
    inside = window_mask(t, 1.0, 11.0)
    assert np.all(e[inside] == 2.0) and np.all(e[~inside] == 0.0)
    assert l2_index(e, t, 1.0, 11.0) == pytest.approx(2.0)
    assert l2_index(e, t) == pytest.approx(2.0 * np.sqrt(inside.sum() / t.size))
    assert l2_index(e, t, None, 0.5) == 0.0
    # Window edges that sit on a sample are inclusive even though k * h is not exact in floating point.
    assert window_mask(t, 9 * H, 10 * H).sum() == 2
    with pytest.raises(ValueError, match="no samples"):
        l2_index(e, t, 20.0, 30.0)
    with pytest.raises(ValueError, match="needs the sample times"):
        l2_index(e, None, 1.0, 2.0)
    with pytest.raises(ValueError, match="uniformly"):
        l2_index(e[:3], np.array([0.0, 0.009, 0.03]))


def test_secondary_metrics():
    t = sample_times(1.0)
    n = t.size
    flags = np.zeros((n, 3), bool)
    flags[[3, 3, 7], [0, 2, 1]] = True
    assert saturated_sample_count(flags) == 2
    u = np.column_stack([np.full(n, 1.0), np.full(n, -2.0), np.zeros(n)])
    velocity_error = np.column_stack([np.full(n, 0.01), np.zeros(n), np.linspace(-0.03, 0.02, n)])
    report = robot_performance(t, np.tile([0.0, 0.001, 0.0], (n, 1)), np.full(n, 0.4), u, velocity_error, flags)
    assert report.position_l2_m == pytest.approx(0.001)
    assert report.force_l2_N == pytest.approx(0.4) and report.force_max_N == pytest.approx(0.4)
    np.testing.assert_allclose(report.command_rms_V, [1.0, 2.0, 0.0])
    assert report.velocity_error_rms_rad_s[0] == pytest.approx(0.01)
    assert report.velocity_error_max_rad_s == pytest.approx(0.03)
    assert report.saturated_samples == 2
    windowed = robot_performance(t, np.zeros((n, 3)), np.zeros(n), u, velocity_error, flags, t_a_s=0.5)
    assert windowed.saturated_samples == 0


def test_bad_shapes_are_rejected():
    with pytest.raises(ValueError, match="shape"):
        l2_index(np.zeros((2, 2, 2)))
    with pytest.raises(ValueError, match="sample times"):
        l2_index(np.zeros(5), np.arange(4) * H)
