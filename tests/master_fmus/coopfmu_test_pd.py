"""Test FMU: PD force law F = kp*(r - x) - kd*v (static, direct feedthrough)."""
from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Real


class CoopfmuTestPd(Fmi2Slave):
    description = "PD controller"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.kp = 0.0
        self.kd = 0.0
        self.r = 0.0
        self.x = 0.0
        self.v = 0.0
        par = dict(causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable)
        for name in ("kp", "kd", "r"):
            self.register_variable(Real(name, **par, getter=lambda n=name: getattr(self, n),
                                        setter=lambda v, n=name: setattr(self, n, v)))
        inp = dict(causality=Fmi2Causality.input, variability=Fmi2Variability.continuous)
        self.register_variable(Real("x", **inp, getter=lambda: self.x, setter=lambda v: setattr(self, "x", v)))
        self.register_variable(Real("v", **inp, getter=lambda: self.v, setter=lambda v: setattr(self, "v", v)))
        self.register_variable(Real("F", causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                                    initial=Fmi2Initial.exact,
                                    getter=lambda: self.kp * (self.r - self.x) - self.kd * self.v))

    def do_step(self, current_time, step_size):
        return True
