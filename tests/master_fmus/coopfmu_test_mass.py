"""Test FMU: point mass m*a = F1 + F2 with inputs held over the step, integrated
exactly (constant acceleration): x += v*h + a*h^2/2, v += a*h.  Outputs x, v are
states (no direct feedthrough)."""
from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Real


class CoopfmuTestMass(Fmi2Slave):
    description = "point mass driven by two forces"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.m = 1.0
        self.x = 0.0
        self.v = 0.0
        self.F1 = 0.0
        self.F2 = 0.0
        par = dict(causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed)
        self.register_variable(Real("m", **par, getter=lambda: self.m, setter=lambda v: setattr(self, "m", v)))
        self.register_variable(Real("x0", **par, getter=lambda: self.x, setter=lambda v: setattr(self, "x", v)))
        self.register_variable(Real("v0", **par, getter=lambda: self.v, setter=lambda v: setattr(self, "v", v)))
        inp = dict(causality=Fmi2Causality.input, variability=Fmi2Variability.continuous)
        self.register_variable(Real("F1", **inp, getter=lambda: self.F1, setter=lambda v: setattr(self, "F1", v)))
        self.register_variable(Real("F2", **inp, getter=lambda: self.F2, setter=lambda v: setattr(self, "F2", v)))
        out = dict(causality=Fmi2Causality.output, variability=Fmi2Variability.continuous, initial=Fmi2Initial.exact)
        self.register_variable(Real("x", **out, getter=lambda: self.x))
        self.register_variable(Real("v", **out, getter=lambda: self.v))

    def do_step(self, current_time, step_size):
        a = (self.F1 + self.F2) / self.m
        self.x += self.v * step_size + 0.5 * a * step_size * step_size
        self.v += a * step_size
        return True
