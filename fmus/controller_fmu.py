"""FMU adapter of one robot's decentralized hybrid force/position controller (controller.hybrid).

Sampled every ``cell.sample_time_s`` whatever the master's step (fmus/sampled.py): the outputs at a sample
instant t_k are computed from the inputs at t_k (direct feedthrough from the encoder, the force sensor and
the observer outputs) and held until the next instant; the update at t_k commits the force-error integral.
``controller.variant`` selects the baseline law (5.6) or the proposed tanh law (5.7).
"""
from __future__ import annotations

from typing import Any

import numpy as np

from foundation.signals import circle as sig
from controller.hybrid import HybridController
from plant.grasp import initial_joint_angles

from .adapter import ExperimentKeys, PortSpec
from .sampled import SampledAdapter

ROBOT = "A465"
_STATE_INPUTS = sig.joints("q") + ["lambda"] + sig.joints("qhat") + sig.joints("qhatdot") + sig.joints("qodot")


class ControllerAdapter(SampledAdapter):
    description = "Hybrid force/position controller of one arm (orthogonalization, observer-based; baseline or tanh)"
    #: runs at its sample
    default_experiment_keys = ExperimentKeys("cell.sample_time_s", "cell.stop_time_s")
    sample_period_key = "cell.sample_time_s"
    parameter_keys = (f"robots.{ROBOT}", "task", "object.grasp_length_m", "object.centre_initial_m",
                      "cell.sample_time_s", "cell.stop_time_s", "cell.gravity_m_per_s2", "controller.variant",
                      "controller.tanh_variant", "controller.coriolis_arg", "controller.model_scale",
                      "simulation.amp_mode")  # not the gain-set name controller.gains: the SSP binds the gains
    parameter_rename = {f"robots.{ROBOT}": "robot"}

    def configure(self, defaults: dict[str, Any]) -> None:
        self._q0 = initial_joint_angles(defaults, ROBOT)
        self._lambda_d = float(defaults["task"]["squeeze_force_N"])

    def input_start(self, name: str) -> float:
        # the grasp equilibrium (spec §3.6), so that outputs evaluated before the first exchange are valid
        if name == "lambda":
            return self._lambda_d
        for vector in ("q", "qhat"):
            if name in sig.joints(vector):
                return float(self._q0[sig.joints(vector).index(name)])
        return 0.0

    def input_ports(self) -> list[PortSpec]:
        return ([PortSpec(n, "rad", f"encoder reading of joint {j + 1}") for j, n in enumerate(sig.joints("q"))]
                + [PortSpec("lambda", "N", "measured normal force (> 0 squeezing)")]
                + [PortSpec(n, "rad", f"observer estimate of joint {j + 1}") for j, n in enumerate(sig.joints("qhat"))]
                + [PortSpec(n, "rad/s", f"observer velocity estimate of joint {j + 1}")
                   for j, n in enumerate(sig.joints("qhatdot"))]
                + [PortSpec(n, "rad/s", f"observer signal q_o_dot of joint {j + 1}")
                   for j, n in enumerate(sig.joints("qodot"))])

    def output_ports(self) -> list[PortSpec]:
        return ([PortSpec(n, "V", f"amplifier command of joint {j + 1} (saturated)") for j, n in enumerate(sig.joints("u"))]
                + [PortSpec(n, "rad/s2", f"nominal acceleration q_r_ddot of joint {j + 1}, to the observer")
                   for j, n in enumerate(sig.joints("qrdd"))]
                + [PortSpec(n, "m", f"desired tool-tip position, world {a}") for n, a in zip(sig.axes("xd"), sig.AXES)]
                + [PortSpec("lambda_d", "N", "desired normal force"),
                   PortSpec("dF", "N.s", "integral of the normal-force error")]
                + [PortSpec(n, "N.m", f"commanded torque of joint {j + 1}") for j, n in enumerate(sig.joints("tau_cmd"))]
                + [PortSpec(n, "1", f"1 while the command of joint {j + 1} is saturated")
                   for j, n in enumerate(sig.joints("usat"))])

    def dependencies(self) -> dict[str, list[str]]:
        deps = {n: _STATE_INPUTS for n in sig.joints("u") + sig.joints("qrdd") + sig.joints("tau_cmd")
                + sig.joints("usat")}
        # the references depend on time only, the force integral on the state only
        deps.update({n: [] for n in sig.axes("xd") + ["lambda_d", "dF"]})
        return deps

    def output_bounds(self, params: dict[str, Any]) -> dict[str, tuple[float | None, float | None]]:
        u_max = float(params["robots"][ROBOT]["motor"]["command_max_V"])  # the amplifier command's range (§2.1)
        bounds: dict[str, tuple[float | None, float | None]] = {n: (-u_max, u_max) for n in sig.joints("u")}
        bounds.update({n: (0.0, 1.0) for n in sig.joints("usat")})
        return bounds

    def make_block(self, params: dict[str, Any]) -> HybridController:
        return HybridController(params, ROBOT)

    def _vector(self, name: str) -> np.ndarray:
        return np.array([self.inputs[n] for n in sig.joints(name)], float)

    def compute_outputs(self) -> dict[str, float]:
        out = self.block.outputs(self.time_s, self._vector("q"), float(self.inputs["lambda"]), self._vector("qhat"),
                                 self._vector("qhatdot"), self._vector("qodot"))
        values = dict(zip(sig.joints("u"), map(float, out.u_V)))
        values.update(zip(sig.joints("qrdd"), map(float, out.qrdd_rad_s2)))
        values.update(zip(sig.axes("xd"), map(float, out.x_d_m)))
        values["lambda_d"] = float(out.lambda_d_N)
        values["dF"] = float(out.dF_N_s)
        values.update(zip(sig.joints("tau_cmd"), map(float, out.tau_cmd_N_m)))
        values.update(zip(sig.joints("usat"), map(float, out.usat)))
        return values

    def step_block(self, t: float, h: float) -> None:
        self.block.update(h, float(self.inputs["lambda"]))
