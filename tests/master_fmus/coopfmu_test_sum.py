"""Test FMU: y = u1 + u2 (direct feedthrough from both inputs)."""
from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Real


class CoopfmuTestSum(Fmi2Slave):
    description = "adder y = u1 + u2"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u1 = 0.0
        self.u2 = 0.0
        self.register_variable(Real("u1", causality=Fmi2Causality.input, variability=Fmi2Variability.continuous,
                                    getter=lambda: self.u1, setter=lambda v: setattr(self, "u1", v)))
        self.register_variable(Real("u2", causality=Fmi2Causality.input, variability=Fmi2Variability.continuous,
                                    getter=lambda: self.u2, setter=lambda v: setattr(self, "u2", v)))
        self.register_variable(Real("y", causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                                    initial=Fmi2Initial.exact, getter=lambda: self.u1 + self.u2))

    def do_step(self, current_time, step_size):
        return True
