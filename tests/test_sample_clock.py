"""The sample clock of the sampled blocks (fmus/sampled.py): instants t0 + n*T_s by integer counting, whatever
steps a master takes (its FMU-level behaviour: tests/test_fmus.py)."""
from __future__ import annotations

import pytest

from fmus.sampled import SampleClock

T_S = 0.009


def test_a_step_samples_exactly_the_instants_it_covers():
    clock = SampleClock(0.0, T_S)
    assert clock.take(0.0, 0.0225) == [0, 1, 2]      # [0, 22.5 ms) covers 0, 9, 18 ms
    assert not clock.at_instant(0.0225)
    assert clock.take(0.0225, 0.0045) == []          # [22.5, 27) ms covers none; 27 ms is the next instant
    assert clock.at_instant(0.027) and clock.instant(clock.next_index) == 3 * T_S
    assert clock.take(0.027, 0.001) == [3]           # a short step starting on an instant samples it


def test_an_accumulating_master_meets_every_instant_once():
    """OMSimulator and ecos add the step to their time (t + h): the round-off never loses or doubles a sample."""
    clock = SampleClock(2.0, T_S)
    t, taken = 2.0, []
    for _ in range(13005):
        taken += clock.take(t, 0.001)
        t += 0.001
    assert taken == list(range(1445))
    assert clock.at_instant(t) and abs(clock.instant(clock.next_index) - (2.0 + 1445 * T_S)) < 1e-12


def test_a_master_that_skips_time_is_refused():
    clock = SampleClock(0.0, T_S)
    clock.take(0.0, 0.001)
    with pytest.raises(ValueError, match=r"starts after the sample instant t = 0\.009 s"):
        clock.take(0.010, 0.001)


def test_the_state_restores_the_clock():
    clock = SampleClock(0.5, T_S)
    clock.take(0.5, 0.02)
    again = SampleClock.from_state(clock.get_state())
    assert again.get_state() == clock.get_state() and again.take(0.52, 0.01) == clock.take(0.52, 0.01) == [3]


def test_a_non_positive_period_is_refused():
    with pytest.raises(ValueError, match="sample period must be > 0 s"):
        SampleClock(0.0, 0.0)
