"""FMU adapter of one robot's decentralized hybrid force/position controller (controller.hybrid).

Sampled every ``sample_time_s`` whatever the master's step (fmus/sampled.py): the outputs at a sample instant
t_k are computed from the inputs at t_k (direct feedthrough from the encoder, the force sensor and the
observer outputs) and held until the next instant; the update at t_k commits the force-error integral.
``law.variant`` selects the baseline law (5.6) or the proposed tanh law (5.7).
"""
from __future__ import annotations

from operator import itemgetter

import numpy as np

from controller.hybrid import HybridController, HybridControllerParams
from foundation.signals import circle as sig, named, names
from plant.robot import MID_RANGE_POSE_RAD

from .adapter import DefaultExperiment, output_values
from .sampled import SampledAdapter

_STATE_INPUTS = names(sig.CONTROLLER_INPUTS)   # every output of the law depends on all of them
#: the three joints' values of each joint input, from the inputs by name
_JOINT_INPUTS = {name: itemgetter(*sig.joints(name)) for name in ("q", "qhat", "qhatdot", "qodot")}


class ControllerAdapter(SampledAdapter):
    description = "Hybrid force/position controller of one arm (orthogonalization, observer-based; baseline or tanh)"
    parameters, inputs_table, outputs_table = HybridControllerParams(), sig.CONTROLLER_INPUTS, sig.CONTROLLER_OUTPUTS
    #: exchanged at its sample (spec: 9 ms)
    default_experiment = DefaultExperiment(step_size_s=HybridControllerParams().sample_time_s, stop_time_s=13.005)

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

    @classmethod
    def output_bounds(cls, params: HybridControllerParams) -> dict[str, tuple[float | None, float | None]]:
        u_max = params.motor.command_max_V  # the amplifier command's range (spec §2.1)
        bounds: dict[str, tuple[float | None, float | None]] = {n: (-u_max, u_max) for n in sig.joints("u")}
        bounds.update({n: (0.0, 1.0) for n in sig.joints("usat")})  # flags
        return bounds

    def make_block(self, params: HybridControllerParams) -> HybridController:
        return HybridController(params)

    def _vector(self, name: str) -> np.ndarray:
        return np.array(_JOINT_INPUTS[name](self.inputs), float)

    def compute_outputs(self) -> list[float]:
        out = self.block.outputs(self.time_s, self._vector("q"), float(self.inputs["lambda"]), self._vector("qhat"),
                                 self._vector("qhatdot"), self._vector("qodot"))
        return output_values(sig.CONTROLLER_OUTPUTS, out.signals())

    def step_block(self, t: float, h: float) -> None:
        self.block.update(h, float(self.inputs["lambda"]))

