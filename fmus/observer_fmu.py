"""FMU adapter of one robot's velocity observer (observer.velocity), sampled every ``cell.sample_time_s``.

Whatever the master's step (fmus/sampled.py), outputs at a sample instant t_k come from the observer state
and the encoder input q_k: q_hat is state only, while q_hat_dot and q_o_dot depend directly on q; they are
held until the next instant. The update over [t_k, t_k + T_s] holds the innovation and the nominal
acceleration input (exact zero-order hold for the sample period it is discretized for, spec §5.8 step 7).
"""
from __future__ import annotations

from typing import Any

import numpy as np

from foundation.signals import circle as sig
from observer.velocity import VelocityObserver
from plant.grasp import initial_joint_angles

from .adapter import ExperimentKeys, PortSpec
from .sampled import SampledAdapter

ROBOT = "A465"


class ObserverAdapter(SampledAdapter):
    description = "Velocity observer of one arm (no tachometers): joint-velocity estimate from the encoders"
    #: runs at the controller sample
    default_experiment_keys = ExperimentKeys("cell.sample_time_s", "cell.stop_time_s")
    parameter_keys = (f"robots.{ROBOT}.gains.Lambda_z_per_s", f"robots.{ROBOT}.gains.k_d_per_s", "cell.sample_time_s")
    parameter_rename = {f"robots.{ROBOT}": "robot"}
    sample_period_key = "cell.sample_time_s"

    def configure(self, defaults: dict[str, Any]) -> None:
        self._q0 = initial_joint_angles(defaults, ROBOT)

    def extra_parameters(self) -> list[tuple[PortSpec, Any]]:
        return [(PortSpec(n, "rad", f"initial estimate of joint {j + 1} (= q(0))"), float(self._q0[j]))
                for j, n in enumerate(sig.joints("qhat_start"))]

    def input_ports(self) -> list[PortSpec]:
        return ([PortSpec(n, "rad", f"encoder reading of joint {j + 1}") for j, n in enumerate(sig.joints("q"))]
                + [PortSpec(n, "rad/s2", f"nominal acceleration q_r_ddot of joint {j + 1}, from the controller")
                   for j, n in enumerate(sig.joints("qrdd"))])

    def input_start(self, name: str) -> float:
        return float(self._q0[sig.joints("q").index(name)]) if name in sig.joints("q") else 0.0

    def output_ports(self) -> list[PortSpec]:
        return ([PortSpec(n, "rad", f"estimated angle of joint {j + 1}") for j, n in enumerate(sig.joints("qhat"))]
                + [PortSpec(n, "rad/s", f"estimated velocity of joint {j + 1}")
                   for j, n in enumerate(sig.joints("qhatdot"))]
                + [PortSpec(n, "rad/s", f"velocity-like signal q_o_dot of joint {j + 1} used by the control law")
                   for j, n in enumerate(sig.joints("qodot"))])

    def dependencies(self) -> dict[str, list[str]]:
        deps = {n: [] for n in sig.joints("qhat")}
        deps.update({n: sig.joints("q") for n in sig.joints("qhatdot") + sig.joints("qodot")})
        return deps

    def make_block(self, params: dict[str, Any]) -> VelocityObserver:
        q0 = np.array([self.parameter_values[n] for n in sig.joints("qhat_start")])
        return VelocityObserver.from_params(params, ROBOT, q0)

    def _q(self) -> np.ndarray:
        return np.array([self.inputs[n] for n in sig.joints("q")], float)

    def compute_outputs(self) -> dict[str, float]:
        qhat, qhatdot, qodot = self.block.outputs(self._q())
        values = dict(zip(sig.joints("qhat"), map(float, qhat)))
        values.update(zip(sig.joints("qhatdot"), map(float, qhatdot)))
        values.update(zip(sig.joints("qodot"), map(float, qodot)))
        return values

    def step_block(self, t: float, h: float) -> None:
        # one sample: the ZOH matrices are those of cell.sample_time_s, the period the sample clock counts
        self.block.update(self._q(), np.array([self.inputs[n] for n in sig.joints("qrdd")], float))
