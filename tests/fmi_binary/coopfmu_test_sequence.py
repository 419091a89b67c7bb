"""A pythonfmu slave with a variable of every kind FMI 2.0's calling-sequence footnotes tell apart, of every type,
built with our binary (fmus.native_build.build_script_fmu) for the calling-sequence and misuse tests.

For each type T in Real, Integer, Boolean, String: ``p_T`` a fixed parameter, ``t_T`` a tunable parameter,
``u_T`` an input, ``y_T`` an output that depends directly on ``u_T`` (declared by the test's build), computed from
``p_T``, ``t_T``, ``u_T`` and the step count. The fixed Integer parameter ``mode`` makes ``do_step`` misbehave on
purpose: 1 returns False (fmi2Discard, the model ends the simulation), 2 raises RuntimeError, 3 raises
KeyboardInterrupt (as Ctrl-C in a Python host would while the model runs). Only pythonfmu and
the standard library are imported, so a host may finalize the interpreter under it.
"""
from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Initial

KINDS = {"Real": (Real, 0.5, Fmi2Variability.continuous), "Integer": (Integer, 2, Fmi2Variability.discrete),
         "Boolean": (Boolean, False, Fmi2Variability.discrete), "String": (String, "a", Fmi2Variability.discrete)}


class CoopfmuTestSequence(Fmi2Slave):
    description = "every variable kind of the FMI 2.0 calling-sequence table, and do_step faults on purpose"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.mode = 0
        self.steps = 0
        self.values = {}
        self.register_variable(Integer("mode", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                                       getter=lambda: self.mode, setter=lambda v: setattr(self, "mode", v)))
        for kind, (cls, start, variability) in KINDS.items():
            for prefix, causality, var_variability in (("p", Fmi2Causality.parameter, Fmi2Variability.fixed),
                                                       ("t", Fmi2Causality.parameter, Fmi2Variability.tunable),
                                                       ("u", Fmi2Causality.input, variability)):
                name = f"{prefix}_{kind}"
                self.values[name] = start
                self.register_variable(cls(name, causality=causality, variability=var_variability,
                                           getter=lambda n=name: self.values[n],
                                           setter=lambda v, n=name: self.values.__setitem__(n, v)))
            self.register_variable(cls(f"y_{kind}", causality=Fmi2Causality.output, variability=variability,
                                       initial=Fmi2Initial.exact, getter=lambda k=kind: self.output(k)))

    def output(self, kind: str):
        p, t, u = (self.values[f"{x}_{kind}"] for x in "ptu")
        if kind == "Real":
            return p + t + u + self.steps
        if kind == "Integer":
            return p + t + u + self.steps
        if kind == "Boolean":
            return bool(p) ^ bool(t) ^ bool(u) ^ bool(self.steps % 2)
        return f"{p}{t}{u}{self.steps}"

    def do_step(self, current_time, step_size):
        if self.mode == 1:
            return False
        if self.mode == 2:
            raise RuntimeError(f"coopfmu test failure: the model failed on purpose at t={current_time:.6g}")
        if self.mode == 3:
            raise KeyboardInterrupt
        self.steps += 1
        return True
