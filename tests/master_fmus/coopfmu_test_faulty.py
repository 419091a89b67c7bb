"""Fault-injection test FMU in Python (pythonfmu); the mode numbers are those of coopfmu_test_cfault.c.

The fault acts in every step that starts at or after fail_at (s); otherwise y = time at the end of the step:
mode 0: never; 2: do_step returns False (pythonfmu -> fmi2Discard with fmi2Terminated = true: the FMU ends
   the simulation);
4: raise RuntimeError in do_step (pythonfmu -> fmi2Fatal); 5: output y becomes NaN;
6: sleep sleep_s of wall time in every such step (real-time overruns);
7: block once: write the file ``marker`` (text: the step's start time), then wait inside do_step until the file
   ``marker + ".release"`` exists (at most 60 s, then raise) -- a signal sent to the process after the marker
   appeared lands while this FMU's Python code runs, deterministically.
A discard without termination (C mode 2) and fmi2Error (mode 3) need the C FMU: pythonfmu cannot return them.
"""
import os
import time

from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status

BLOCK_TIMEOUT_S = 60.0


class CoopfmuTestFaulty(Fmi2Slave):
    description = "fails on purpose"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.mode = 0
        self.fail_at = 1e300
        self.sleep_s = 0.0
        self.marker = ""
        self.blocked = False
        self.y = 0.0
        par = dict(causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed)
        self.register_variable(Integer("mode", **par, getter=lambda: self.mode, setter=lambda v: setattr(self, "mode", v)))
        self.register_variable(Real("fail_at", **par, getter=lambda: self.fail_at, setter=lambda v: setattr(self, "fail_at", v)))
        self.register_variable(Real("sleep_s", **par, getter=lambda: self.sleep_s, setter=lambda v: setattr(self, "sleep_s", v)))
        self.register_variable(String("marker", **par, getter=lambda: self.marker, setter=lambda v: setattr(self, "marker", v)))
        self.register_variable(Real("y", causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                                    initial=Fmi2Initial.exact, getter=lambda: self.y))

    def do_step(self, current_time, step_size):
        if current_time >= self.fail_at - 1e-12:
            if self.mode == 2:
                self.log(f"cannot complete step at t={current_time:.6g}", Fmi2Status.discard)
                return False
            if self.mode == 4:
                raise RuntimeError(f"coopfmu test failure: solver diverged at t={current_time:.6g}")
            if self.mode == 5:
                self.y = float("nan")
                return True
            if self.mode == 6:
                time.sleep(self.sleep_s)
            if self.mode == 7 and not self.blocked:
                self.blocked = True
                self._block(current_time)
        self.y = current_time + step_size
        return True

    def _block(self, current_time):
        with open(self.marker, "w", encoding="utf-8") as f:
            f.write(repr(current_time))
        deadline = time.monotonic() + BLOCK_TIMEOUT_S
        while not os.path.exists(self.marker + ".release"):
            if time.monotonic() > deadline:
                raise TimeoutError(f"{self.marker}.release did not appear within {BLOCK_TIMEOUT_S} s")
            time.sleep(0.005)
