"""Test FMU: first-order lag dx/dt = (u - x)/T, integrated exactly for an input
held over the step: x(t+h) = u + (x(t) - u)*exp(-h/T).  Output x, no feedthrough."""
import math

from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Real


class CoopfmuTestLag(Fmi2Slave):
    description = "first-order lag, exact integration"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.T = 1.0
        self.x0 = 0.0
        self.u = 0.0
        self.x = 0.0
        self.register_variable(Real("T", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                                    getter=lambda: self.T, setter=lambda v: setattr(self, "T", v)))
        self.register_variable(Real("x0", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                                    getter=lambda: self.x0, setter=self._set_x0))
        self.register_variable(Real("u", causality=Fmi2Causality.input, variability=Fmi2Variability.continuous,
                                    getter=lambda: self.u, setter=lambda v: setattr(self, "u", v)))
        self.register_variable(Real("x", causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                                    initial=Fmi2Initial.exact, getter=lambda: self.x))

    def _set_x0(self, v):
        self.x0 = v
        self.x = v

    def do_step(self, current_time, step_size):
        self.x = self.u + (self.x - self.u) * math.exp(-step_size / self.T)
        return True
