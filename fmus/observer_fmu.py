"""FMU adapter of one robot's velocity observer (observer.velocity), sampled every ``sample_time_s``.

Whatever the master's step (fmus/sampled.py), outputs at a sample instant t_k come from the observer state
and the encoder input q_k: q_hat is state only, while q_hat_dot and q_o_dot depend directly on q; they are
held until the next instant. The update over [t_k, t_k + T_s] holds the innovation and the nominal
acceleration input (exact zero-order hold for the sample period it is discretized for, spec §5.8 step 7).
"""
from __future__ import annotations

from operator import itemgetter

import numpy as np

from foundation.signals import circle as sig, named
from observer.velocity import ObserverParams, VelocityObserver

from .adapter import DefaultExperiment, output_values
from .sampled import SampledAdapter

#: the encoder reading and the nominal acceleration among the inputs, by name
_Q, _QRDD = itemgetter(*sig.joints("q")), itemgetter(*sig.joints("qrdd"))


class ObserverAdapter(SampledAdapter):
    description = "Velocity observer of one arm (no tachometers): joint-velocity estimate from the encoders"
    parameters, inputs_table, outputs_table = ObserverParams(), sig.OBSERVER_INPUTS, sig.OBSERVER_OUTPUTS
    #: runs at the sample time it is discretized for
    default_experiment = DefaultExperiment(step_size_s=ObserverParams().sample_time_s, stop_time_s=13.005)

    def input_starts(self) -> dict[str, float]:
        # the encoder at the initial estimate: a zero innovation before the first exchange
        return named(sig.OBSERVER_INPUTS, {"q": self.parameters.qhat_start_rad, "qrdd": (0.0,) * 3})

    @classmethod
    def dependencies(cls) -> dict[str, list[str]]:
        deps = {n: [] for n in sig.joints("qhat")}
        deps.update({n: sig.joints("q") for n in sig.joints("qhatdot") + sig.joints("qodot")})
        return deps

    def make_block(self, params: ObserverParams) -> VelocityObserver:
        return VelocityObserver(params)

    def _q(self) -> np.ndarray:
        return np.array(_Q(self.inputs), float)

    def compute_outputs(self) -> list[float]:
        qhat, qhatdot, qodot = self.block.outputs(self._q())
        return output_values(sig.OBSERVER_OUTPUTS, {"qhat": qhat, "qhatdot": qhatdot, "qodot": qodot})

    def step_block(self, t: float, h: float) -> None:
        # one sample: the ZOH matrices are those of sample_time_s, the period the sample clock counts
        self.block.update(self._q(), np.array(_QRDD(self.inputs), float))
