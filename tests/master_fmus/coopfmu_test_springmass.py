"""Test FMU: mass m2 attached by a spring-damper (k, c) to a point whose position
x_in and velocity v_in are inputs (held over the step).

    m2*a2 = k*(x_in - x) + c*(v_in - v)
    F     = k*(x - x_in) + c*(v - v_in)     force the spring-damper exerts on the point

State integrated with classical RK4 on n_sub sub-steps per step.  F depends
directly on x_in, v_in (direct feedthrough); x, v do not."""
from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real


class CoopfmuTestSpringmass(Fmi2Slave):
    description = "spring-damper plus mass, force output"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.m = 1.0
        self.k = 1.0
        self.c = 0.0
        self.n_sub = 20
        self.x = 0.0
        self.v = 0.0
        self.x_in = 0.0
        self.v_in = 0.0
        par = dict(causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed)
        for name in ("m", "k", "c"):
            self.register_variable(Real(name, **par, getter=lambda n=name: getattr(self, n),
                                        setter=lambda v, n=name: setattr(self, n, v)))
        self.register_variable(Integer("n_sub", **par, getter=lambda: self.n_sub, setter=lambda v: setattr(self, "n_sub", v)))
        self.register_variable(Real("x0", **par, getter=lambda: self.x, setter=lambda v: setattr(self, "x", v)))
        self.register_variable(Real("v0", **par, getter=lambda: self.v, setter=lambda v: setattr(self, "v", v)))
        inp = dict(causality=Fmi2Causality.input, variability=Fmi2Variability.continuous)
        self.register_variable(Real("x_in", **inp, getter=lambda: self.x_in, setter=lambda v: setattr(self, "x_in", v)))
        self.register_variable(Real("v_in", **inp, getter=lambda: self.v_in, setter=lambda v: setattr(self, "v_in", v)))
        out = dict(causality=Fmi2Causality.output, variability=Fmi2Variability.continuous, initial=Fmi2Initial.exact)
        self.register_variable(Real("F", **out, getter=lambda: self.k * (self.x - self.x_in) + self.c * (self.v - self.v_in)))
        self.register_variable(Real("x", **out, getter=lambda: self.x))
        self.register_variable(Real("v", **out, getter=lambda: self.v))

    def _acc(self, x, v):
        return (self.k * (self.x_in - x) + self.c * (self.v_in - v)) / self.m

    def do_step(self, current_time, step_size):
        n = max(1, int(self.n_sub))
        dt = step_size / n
        x, v = self.x, self.v
        for _ in range(n):
            k1x, k1v = v, self._acc(x, v)
            k2x, k2v = v + 0.5 * dt * k1v, self._acc(x + 0.5 * dt * k1x, v + 0.5 * dt * k1v)
            k3x, k3v = v + 0.5 * dt * k2v, self._acc(x + 0.5 * dt * k2x, v + 0.5 * dt * k2v)
            k4x, k4v = v + dt * k3v, self._acc(x + dt * k3x, v + dt * k3v)
            x += dt / 6.0 * (k1x + 2 * k2x + 2 * k3x + k4x)
            v += dt / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
        self.x, self.v = x, v
        return True
