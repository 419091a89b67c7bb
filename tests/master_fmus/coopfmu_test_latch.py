"""Test FMU: latches its input at initialization.  In Initialization Mode y = u
(direct feedthrough, declared in ModelStructure/InitialUnknowns); at
fmi2ExitInitializationMode the value is latched and y stays constant afterwards
(no feedthrough while stepping)."""
from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Real


class CoopfmuTestLatch(Fmi2Slave):
    description = "latches the input seen during initialization"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.latched = 0.0
        self.initializing = False
        self.register_variable(Real("u", causality=Fmi2Causality.input, variability=Fmi2Variability.continuous,
                                    getter=lambda: self.u, setter=lambda v: setattr(self, "u", v)))
        self.register_variable(Real("y", causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                                    initial=Fmi2Initial.exact,
                                    getter=lambda: self.u if self.initializing else self.latched))

    def enter_initialization_mode(self):
        self.initializing = True

    def exit_initialization_mode(self):
        self.initializing = False
        self.latched = self.u

    def do_step(self, current_time, step_size):
        return True
