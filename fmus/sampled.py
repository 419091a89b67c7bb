"""Sampled blocks keep their own clock: updates at their sample instants ``t0 + n*T_s``, outputs held between.

The controller, the velocity observer and EH_Ctrl are discrete-time laws with the sample period ``T_s`` they
were designed for (9 ms). A master may step them with any communication step; FMI 2.0 co-simulation holds the
inputs the master set over each step. :class:`SampledAdapter` gives them the semantics of a sampled block:

* the sample instants are ``t0 + n*T_s`` from the integer counter ``n`` (:class:`SampleClock`), never
  accumulated;
* a step ``[t, t + h]`` samples the block at every instant it covers, ``t <= t0 + n*T_s < t + h``, with the
  inputs held over the step: a step shorter than ``T_s`` (a 1 ms master) updates only when it starts on an
  instant, a longer one (fmpy's default 18 ms) samples at each instant inside it;
* at a sample instant the outputs follow the current inputs (the declared direct feedthrough: a master that
  resolves feedthrough at communication points computes exactly what it computed before), between instants
  they are the values of the last instant (setting an input changes no output).

An instant that is a communication point is evaluated at the time the master names it (``t0 + m*h`` of
its grid, equal to ``t0 + n*T_s`` up to round-off), and a step that is exactly one sample interval is
integrated over the master's step length: a master stepping at the sample period hands the block exactly
the times and update lengths it handed it before the blocks had their own clock.
"""
from __future__ import annotations

from typing import Any, Mapping, Sequence

from .adapter import Adapter

#: two times closer than this fraction of the sample period are the same instant (master grids are t0 + m*h
#: with round-off of ~1e-16 relative; no meaningful step is a millionth of a sample)
INSTANT_TOLERANCE = 1e-6


class SampleClock:
    """The sample instants ``start + n*period`` [s] of one block and the first one not yet sampled."""

    def __init__(self, start_time_s: float, period_s: float):
        if not period_s > 0.0:
            raise ValueError(f"sample period must be > 0 s, got {period_s!r}")
        self.start_time_s = float(start_time_s)
        self.period_s = float(period_s)
        self.next_index = 0
        self._tolerance_s = INSTANT_TOLERANCE * self.period_s

    def instant(self, n: int) -> float:
        """Time of sample ``n`` [s]."""
        return self.start_time_s + n * self.period_s

    def same_time(self, a_s: float, b_s: float) -> bool:
        """Whether two times name the same instant (they differ by round-off only)."""
        return abs(a_s - b_s) <= self._tolerance_s

    def take(self, current_time_s: float, step_size_s: float) -> list[int]:
        """The instants a step ``[current, current + step)`` covers, in order; they count as sampled.

        Raises:
            ValueError: the step starts after an instant no step covered (the master skipped time).
        """
        missed = self.instant(self.next_index)
        if missed < current_time_s - self._tolerance_s:
            raise ValueError(f"the step from t = {current_time_s:.12g} s starts after the sample instant "
                             f"t = {missed:.12g} s that no step covered (steps must follow each other)")
        end = current_time_s + step_size_s
        taken = []
        while self.instant(self.next_index) < end - self._tolerance_s:
            taken.append(self.next_index)
            self.next_index += 1
        return taken

    def at_instant(self, time_s: float) -> bool:
        """Whether ``time_s`` is the next sample instant (outputs then follow the inputs)."""
        return self.same_time(time_s, self.instant(self.next_index))

    def get_state(self) -> tuple[float, float, int]:
        return self.start_time_s, self.period_s, self.next_index

    @classmethod
    def from_state(cls, state: tuple[float, float, int]) -> "SampleClock":
        start, period, index = state
        clock = cls(start, period)
        clock.next_index = int(index)
        return clock


class SampledAdapter(Adapter):
    """An adapter of a block sampled every ``sample_time_s`` seconds, a field of its typed parameters (see the
    module docstring).

    ``step_block(t_n, T)`` is called once per sample instant ``t_n`` with the length ``T`` of the sample
    interval; ``compute_outputs`` is evaluated at instants only (``time_s`` is then the instant).
    """

    #: outputs change only at sample instants (modelDescription ``variability="discrete"``)
    output_variability = "discrete"

    def __init__(self, slave: Any):
        self._clock: SampleClock | None = None
        #: outputs of the last instant while between instants; None at an instant (outputs follow the inputs)
        self._held: Sequence[float] | None = None
        super().__init__(slave)

    def sample_period_s(self) -> float:
        """The block's sample period T_s [s]: its parameter ``sample_time_s`` as bound to this instance."""
        return self.model_parameters().sample_time_s

    def setup_experiment(self, start_time: float) -> None:
        super().setup_experiment(start_time)
        self._clock, self._held = None, None

    def _sample_clock(self) -> SampleClock:
        if self._clock is None:
            self.ensure_block()
            self._clock = SampleClock(self.start_time_s, self.sample_period_s())
        return self._clock

    def outputs(self) -> Sequence[float]:
        if self._held is not None:
            self._outputs = self._held
            return self._outputs
        return super().outputs()

    def step_over(self, current_time: float, step_size: float) -> None:
        clock = self._sample_clock()
        samples = clock.take(current_time, step_size)
        lands = clock.at_instant(current_time + step_size)
        held = self._held
        for n in samples:
            # an instant that is this communication point has the time the block already holds for it
            at_start = clock.same_time(clock.instant(n), current_time)
            t_n = self.time_s if at_start else clock.instant(n)
            if n == samples[-1] and not lands:  # the outputs to hold until the next instant
                held = self._outputs_at(t_n, at_start)
            # a step that is exactly one sample interval integrates over the master's step length
            one_interval = at_start and lands and len(samples) == 1
            self.step_block(t_n, step_size if one_interval else clock.period_s)
        self._advance_time(current_time, step_size)
        self._held = None if lands else held

    def _outputs_at(self, t_n: float, at_start: bool) -> Sequence[float]:
        """The outputs at instant ``t_n`` from the state there and the inputs held over the step (at the step's
        start those already computed for exactly that, when the master read them and set no input since)."""
        if at_start and self._held is None and self._outputs is not None:
            return self._outputs
        self.time_s = t_n
        return self.compute_outputs()

    # --- FMU state: the clock and the held outputs are part of it --------------------------------
    def get_state(self) -> dict[str, Any]:
        state = super().get_state()
        state["sample_clock"] = None if self._clock is None else self._clock.get_state()
        # by name, as a state has always held them (the list's order is this build's)
        state["held_outputs"] = None if self._held is None else dict(zip(self._output_index, self._held))
        return state

    def set_state(self, state: Mapping[str, Any]) -> None:
        super().set_state(state)
        clock = state.get("sample_clock")
        self._clock = None if clock is None else SampleClock.from_state(clock)
        held = state.get("held_outputs")
        self._held = None if held is None else [held[name] for name in self._output_index]
