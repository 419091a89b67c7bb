"""FMU adapter of one robot's decentralized hybrid force/position controller (controller.hybrid).

Sample-at-start semantics: the outputs at t_k are computed from the inputs at t_k (direct feedthrough
from the encoder, the force sensor and the observer outputs) and held by the plant over the step; the
step commits the force-error integral. ``law.variant`` selects the baseline law (5.6) or the proposed
tanh law (5.7).
"""
from __future__ import annotations

import numpy as np

from controller.hybrid import HybridController, HybridControllerParams
from foundation.signals import circle as sig, named, names
from plant.robot import MID_RANGE_POSE_RAD

from .adapter import Adapter, DefaultExperiment, output_values

_STATE_INPUTS = names(sig.CONTROLLER_INPUTS)   # every output of the law depends on all of them


class ControllerAdapter(Adapter):
    description = "Hybrid force/position controller of one arm (orthogonalization, observer-based; baseline or tanh)"
    parameters, inputs_table, outputs_table = HybridControllerParams(), sig.CONTROLLER_INPUTS, sig.CONTROLLER_OUTPUTS
    #: runs at its sample (spec: 9 ms)
    default_experiment = DefaultExperiment(step_size_s=0.009, stop_time_s=13.005)

    def input_starts(self) -> dict[str, float]:
        # at rest in the blocks' common default pose, squeezing with lambda_d: outputs evaluated before the
        # first exchange are valid (at q = 0 the arm cannot move along the face normal: J_phi = 0)
        return named(sig.CONTROLLER_INPUTS, {"q": MID_RANGE_POSE_RAD, "qhat": MID_RANGE_POSE_RAD, "qhatdot": (0.0,) * 3,
                                             "qodot": (0.0,) * 3, "lambda": self.parameters.task.squeeze_force_N})

    @classmethod
    def dependencies(cls) -> dict[str, list[str]]:
        deps = {n: _STATE_INPUTS for n in sig.joints("u") + sig.joints("qrdd") + sig.joints("tau_cmd")
                + sig.joints("usat")}
        # the references depend on time only, the force integral on the state only
        deps.update({n: [] for n in sig.axes("xd") + ["lambda_d", "dF"]})
        return deps

    def make_block(self, params: HybridControllerParams) -> HybridController:
        return HybridController(params)

    def _vector(self, name: str) -> np.ndarray:
        return np.array([self.inputs[n] for n in sig.joints(name)], float)

    def compute_outputs(self) -> dict[str, float]:
        out = self.block.outputs(self.time_s, self._vector("q"), float(self.inputs["lambda"]), self._vector("qhat"),
                                 self._vector("qhatdot"), self._vector("qodot"))
        return output_values(sig.CONTROLLER_OUTPUTS, out.signals())

    def step_block(self, t: float, h: float) -> None:
        self.block.update(h, float(self.inputs["lambda"]))

