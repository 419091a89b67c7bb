"""Test FMU: static gain y = k*u (direct feedthrough, no state)."""
from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Real


class CoopfmuTestGain(Fmi2Slave):
    description = "static gain y = k*u"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.k = 1.0
        self.u = 0.0
        self.register_variable(Real("k", causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable,
                                    getter=lambda: self.k, setter=lambda v: setattr(self, "k", v)))
        self.register_variable(Real("u", causality=Fmi2Causality.input, variability=Fmi2Variability.continuous,
                                    getter=lambda: self.u, setter=lambda v: setattr(self, "u", v)))
        self.register_variable(Real("y", causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                                    initial=Fmi2Initial.exact, getter=lambda: self.k * self.u))

    def do_step(self, current_time, step_size):
        return True
