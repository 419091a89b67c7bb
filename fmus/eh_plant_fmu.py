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

Parameters: :class:`plant.velocity_effector.VelocityEffectorParams` (``velocity_lag_s`` and the initial
end-effector points ``start1_m``, ``start2_m``); the SSP binds the values of the actual run (the grasp points
moved inwards by F_sq/k_g, see coopfmu.scenarios.uncertain_length.parameters).
"""
from __future__ import annotations

from foundation.signals import uncertain_length as sig
from foundation.signals.uncertain_length import AXES, ROBOTS, reference_velocity as vr, position as x, velocity as v
from plant.velocity_effector import VelocityEffectorParams, VelocityEffectors

from .adapter import Seed002Adapter, output_values


class EhPlantAdapter(Seed002Adapter):
    description = ("EH_Plant: two velocity-controlled planar end effectors (dx/dt = v^r, optional first-order "
                   "lag), Erhart-Hirche scenario")
    parameters, inputs_table, outputs_table = VelocityEffectorParams(), sig.PLANT_INPUTS, sig.PLANT_OUTPUTS

    @classmethod
    def dependencies(cls) -> dict[str, list[str]]:
        deps = {x(i, a): [] for i in ROBOTS for a in AXES}
        deps.update({v(i, a): [vr(i, a)] for i in ROBOTS for a in AXES})
        return deps

    def make_block(self, params: VelocityEffectorParams) -> VelocityEffectors:
        return VelocityEffectors.of(params)

    def _set_references(self) -> None:
        for i in ROBOTS:
            self.block.set_reference_velocity(i - 1, [self.inputs[vr(i, a)] for a in AXES])

    def compute_outputs(self) -> list[float]:
        self._set_references()
        values = {f"x{i}": self.block.position_m(i - 1) for i in ROBOTS}
        values.update({f"v{i}": self.block.velocity_m_s(i - 1) for i in ROBOTS})
        return output_values(sig.PLANT_OUTPUTS, values)

    def step_block(self, t: float, h: float) -> None:
        self._set_references()
        self.block.step(h)
