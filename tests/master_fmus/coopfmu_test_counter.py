"""Test FMU: counts its steps.  Outputs n (Integer, number of completed steps),
odd (Boolean, n is odd), label (String, "n=<n>").  No inputs."""
from pythonfmu import Boolean, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, String


class CoopfmuTestCounter(Fmi2Slave):
    description = "step counter with Integer, Boolean and String outputs"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.n = 0
        self.register_variable(Integer("n", causality=Fmi2Causality.output, variability=Fmi2Variability.discrete,
                                       initial=Fmi2Initial.exact, getter=lambda: self.n))
        self.register_variable(Boolean("odd", causality=Fmi2Causality.output, variability=Fmi2Variability.discrete,
                                       initial=Fmi2Initial.exact, getter=lambda: self.n % 2 == 1))
        self.register_variable(String("label", causality=Fmi2Causality.output, variability=Fmi2Variability.discrete,
                                      initial=Fmi2Initial.exact, getter=lambda: f"n={self.n}"))

    def do_step(self, current_time, step_size):
        self.n += 1
        return True
