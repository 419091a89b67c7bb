"""FMU adapter ``EH_Plant``: both velocity-controlled end effectors of the Erhart–Hirche scenario
(plant.velocity_effector.VelocityEffectors, spec §7.5 b, §8.4).

Ports (world frame W, horizontal plane; robot i = 1, 2):

* inputs ``eh_vr{i}_{x,y}`` [m/s]: reference velocity, held over the step;
* outputs ``eh_x{i}_{x,y}`` [m]: end-effector position (state only);
* outputs ``eh_v{i}_{x,y}`` [m/s]: end-effector velocity. Without a lag (``effectors.velocity_lag_s``
  = tau_v = 0) it is the velocity held over the *coming* step, i.e. the reference just set: direct
  feedthrough ``eh_v{i}_a = eh_vr{i}_a``. With tau_v > 0 it is the lag's state and the feedthrough
  vanishes. FMI 2.0 has no parameter-dependent ModelStructure, so the dependency of ``eh_v{i}_a`` on
  ``eh_vr{i}_a`` is declared for every tau_v (for tau_v > 0 a conservative over-declaration: it can
  only add an ordering edge, never hide one; in this scenario it creates no loop because the
  object's force outputs do not depend on ``eh_v``).

Parameters: ``effectors.velocity_lag_s`` from the TOML and the initial end-effector points
``eh_x{i}_start_{x,y}`` [m] (start values: the grasp points of the default parameters moved inwards by
F_sq/k_g; the SSP binds the values of the actual run, see coopfmu.scenarios.uncertain_length.system).
"""
from __future__ import annotations

from typing import Any

from foundation.params import active_squeeze_force_N
from foundation.signals.uncertain_length import (AXES, ROBOTS, reference_velocity as vr,
                                                position as x, velocity as v, position_start as x_start)
from plant.planar_object import initial_effector_positions_m
from plant.velocity_effector import VelocityEffectors

from .adapter import Adapter, ExperimentKeys, PortSpec


class EhPlantAdapter(Adapter):
    description = ("EH_Plant: two velocity-controlled planar end effectors (dx/dt = v^r, optional first-order "
                   "lag), Erhart-Hirche scenario")
    scenario = "uncertain_length"
    default_experiment_keys = ExperimentKeys("simulation.sample_time_s", "simulation.stop_time_s",
                                             "simulation.start_time_s")
    parameter_keys = ("effectors.velocity_lag_s",)

    def configure(self, defaults: dict[str, Any]) -> None:
        self._start = initial_effector_positions_m(defaults, active_squeeze_force_N(defaults))

    def extra_parameters(self) -> list[tuple[PortSpec, Any]]:
        return [(PortSpec(x_start(i, a), "m", f"initial position of end effector {i}, world {a} (at rest)"),
                 float(self._start[i - 1][k])) for i in ROBOTS for k, a in enumerate(AXES)]

    def input_ports(self) -> list[PortSpec]:
        return [PortSpec(vr(i, a), "m/s", f"reference velocity v_{i}^r of end effector {i}, world {a}, held "
                         "over the step") for i in ROBOTS for a in AXES]

    def output_ports(self) -> list[PortSpec]:
        return ([PortSpec(x(i, a), "m", f"position of end effector {i}, world {a}") for i in ROBOTS for a in AXES]
                + [PortSpec(v(i, a), "m/s", f"velocity of end effector {i}, world {a} (no lag: the reference "
                            "velocity held over the coming step)") for i in ROBOTS for a in AXES])

    def dependencies(self) -> dict[str, list[str]]:
        deps = {x(i, a): [] for i in ROBOTS for a in AXES}
        deps.update({v(i, a): [vr(i, a)] for i in ROBOTS for a in AXES})
        return deps

    def make_block(self, params: dict[str, Any]) -> VelocityEffectors:
        start = [[self.parameter_values[x_start(i, a)] for a in AXES] for i in ROBOTS]
        return VelocityEffectors(start, params["effectors"]["velocity_lag_s"])

    def _set_references(self) -> None:
        for i in ROBOTS:
            self.block.set_reference_velocity(i - 1, [self.inputs[vr(i, a)] for a in AXES])

    def compute_outputs(self) -> dict[str, float]:
        self._set_references()
        values: dict[str, float] = {}
        for i in ROBOTS:
            position, velocity = self.block.position_m(i - 1), self.block.velocity_m_s(i - 1)
            for k, a in enumerate(AXES):
                values[x(i, a)] = float(position[k])
                values[v(i, a)] = float(velocity[k])
        return values

    def step_block(self, t: float, h: float) -> None:
        self._set_references()
        self.block.step(h)
