"""Test FMU that misbehaves on purpose once t >= fail_at (s):
mode 0: never; 1: raise RuntimeError in do_step (pythonfmu -> fmi2Fatal);
2: output y becomes NaN; 3: do_step returns False (pythonfmu -> fmi2Discard).
Otherwise y = time at the end of the step."""
from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status


class CoopfmuTestFaulty(Fmi2Slave):
    description = "fails on purpose"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.mode = 0
        self.fail_at = 1e300
        self.y = 0.0
        par = dict(causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed)
        self.register_variable(Integer("mode", **par, getter=lambda: self.mode, setter=lambda v: setattr(self, "mode", v)))
        self.register_variable(Real("fail_at", **par, getter=lambda: self.fail_at, setter=lambda v: setattr(self, "fail_at", v)))
        self.register_variable(Real("y", causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                                    initial=Fmi2Initial.exact, getter=lambda: self.y))

    def do_step(self, current_time, step_size):
        if current_time >= self.fail_at - 1e-12:
            if self.mode == 1:
                raise RuntimeError(f"coopfmu test failure: solver diverged at t={current_time:.6g}")
            if self.mode == 2:
                self.y = float("nan")
                return True
            if self.mode == 3:
                self.log(f"cannot complete step at t={current_time:.6g}", Fmi2Status.discard)
                return False
        self.y = current_time + step_size
        return True
