"""Test FMU: ramp source y(t) = offset + slope*t (no inputs, no feedthrough)."""
from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Real


class CoopfmuTestRamp(Fmi2Slave):
    description = "ramp source y = offset + slope*t"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.offset = 0.0
        self.slope = 0.0
        self.t = 0.0
        self.y = 0.0
        self.register_variable(Real("offset", causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable,
                                    getter=lambda: self.offset, setter=self._set_offset))
        self.register_variable(Real("slope", causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable,
                                    getter=lambda: self.slope, setter=self._set_slope))
        self.register_variable(Real("y", causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                                    initial=Fmi2Initial.exact, getter=lambda: self.y))

    def _set_offset(self, v):
        self.offset = v
        self.y = self.offset + self.slope * self.t

    def _set_slope(self, v):
        self.slope = v
        self.y = self.offset + self.slope * self.t

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self.t = start_time
        self.y = self.offset + self.slope * self.t

    def do_step(self, current_time, step_size):
        self.t = current_time + step_size
        self.y = self.offset + self.slope * self.t
        return True
