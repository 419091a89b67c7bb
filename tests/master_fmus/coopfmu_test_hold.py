"""Test FMU: sample-and-hold with offset.

After fmi2DoStep(t, h) the output is y = u + offset, with u the input value held
during the step.  No direct feedthrough: y only changes in doStep.  y(t0) = y0.
"""
from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Real


class CoopfmuTestHold(Fmi2Slave):
    description = "sample and hold: y(t+h) = u(t) + offset"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.offset = 0.0
        self.y0 = 0.0
        self.u = 0.0
        self.y = 0.0
        self.register_variable(Real("offset", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                                    getter=lambda: self.offset, setter=lambda v: setattr(self, "offset", v)))
        self.register_variable(Real("y0", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                                    getter=lambda: self.y0, setter=self._set_y0))
        self.register_variable(Real("u", causality=Fmi2Causality.input, variability=Fmi2Variability.continuous,
                                    getter=lambda: self.u, setter=lambda v: setattr(self, "u", v)))
        self.register_variable(Real("y", causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                                    initial=Fmi2Initial.exact, getter=lambda: self.y))

    def _set_y0(self, v):
        self.y0 = v
        self.y = v

    def do_step(self, current_time, step_size):
        self.y = self.u + self.offset
        return True
