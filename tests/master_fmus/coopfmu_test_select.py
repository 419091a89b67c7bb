"""Test FMU with Integer/Boolean/String inputs, all direct feedthrough:
y = i if b else -i (Real), n_out = i (Integer), s_out = s + "!" (String)."""
from pythonfmu import Boolean, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real, String


class CoopfmuTestSelect(Fmi2Slave):
    description = "sign selector over Integer/Boolean/String ports"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.i = 0
        self.b = False
        self.s = ""
        self.register_variable(Integer("i", causality=Fmi2Causality.input, variability=Fmi2Variability.discrete,
                                       getter=lambda: self.i, setter=lambda v: setattr(self, "i", v)))
        self.register_variable(Boolean("b", causality=Fmi2Causality.input, variability=Fmi2Variability.discrete,
                                       getter=lambda: self.b, setter=lambda v: setattr(self, "b", v)))
        self.register_variable(String("s", causality=Fmi2Causality.input, variability=Fmi2Variability.discrete,
                                      getter=lambda: self.s, setter=lambda v: setattr(self, "s", v)))
        self.register_variable(Real("y", causality=Fmi2Causality.output, variability=Fmi2Variability.discrete,
                                    initial=Fmi2Initial.exact, getter=lambda: float(self.i if self.b else -self.i)))
        self.register_variable(Integer("n_out", causality=Fmi2Causality.output, variability=Fmi2Variability.discrete,
                                       initial=Fmi2Initial.exact, getter=lambda: self.i))
        self.register_variable(String("s_out", causality=Fmi2Causality.output, variability=Fmi2Variability.discrete,
                                      initial=Fmi2Initial.exact, getter=lambda: self.s + "!"))

    def do_step(self, current_time, step_size):
        return True
