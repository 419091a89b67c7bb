"""FMU adapter ``EH_Object``: the planar rigid object and its two grasp spring-dampers
(plant.planar_object.PlanarGraspedObject, spec §7.5 b, §8.4).

Ports (world frame W; robot i = 1, 2):

* inputs ``eh_x{i}_{x,y}`` [m], ``eh_v{i}_{x,y}`` [m/s]: end-effector position and velocity at t_k;
* outputs ``eh_f{i}_{x,y}`` [N]: force on end effector i from the object, as a sampled force sensor
  reads it at t_k; ``eh_phio`` [rad]: object angle (oracle, unwrapped); ``eh_dist`` [m]: distance
  between the end effectors; ``eh_fint`` [N]: internal force c_o^T (f_2 - f_1)/2, > 0 compressed.

Inside a step the object moves the end effectors linearly from the inputs at the step start,
x_i(t_k) + v_i(t_k) (t - t_k) -- exact for velocity-held end effectors -- and sub-steps itself with
RK4 at ``object.internal_step_s`` (0.5 ms) inside the 9 ms exchange step.

**Which velocity the force output uses (the true feedthrough).** The end-effector velocity jumps at
t_k when the new reference takes effect; the force a sensor samples at t_k is the left limit, with
the positions x_i(t_k) and the velocity the object integrated with over the step that just ended
(kept as state, zero at t0: the run starts at rest). So ``eh_f{i}_*`` depends directly on
``eh_x{i}_*`` only, ``eh_dist``/``eh_fint`` on all four positions, ``eh_phio`` on none; the
``eh_v`` inputs act only through the step (they are what the extrapolation over the coming step
uses). Had the outputs used the current ``eh_v`` (right limit), the ports would form a true
algebraic loop object -> controller (force feedback) -> plant (eh_v = eh_vr) -> object (damper),
which the master solves by fixed-point iteration (loop gain k_p b_g = 0.2, about 15 sweeps per step)
to a non-causal solution that biases the force-sensed length estimate by about -2 mm (0.4759 m
instead of 0.4779 m at 60 s, measured in-process). The left limit reproduces the exchange order of
the in-process reference (coopfmu.scenarios.uncertain_length.reference) exactly.
"""
from __future__ import annotations

from typing import Any

from foundation.signals import named, uncertain_length as sig
from foundation.signals.uncertain_length import AXES, ROBOTS, position as x, velocity as v, force as f
from plant.planar_object import PlanarGraspedObject, PlanarObjectParameters, initial_grasp_points_m

from .adapter import Seed002Adapter, output_values


class EhObjectAdapter(Seed002Adapter):
    description = ("EH_Object: planar rigid object held at two grasp points by isotropic spring-dampers "
                   "(RK4 sub-steps), Erhart-Hirche scenario")
    parameters, inputs_table, outputs_table = PlanarObjectParameters(), sig.OBJECT_INPUTS, sig.OBJECT_OUTPUTS

    def input_starts(self) -> dict[str, float]:
        # the end effectors at rest on the grasp points, so outputs before the first exchange are valid
        p1, p2 = initial_grasp_points_m(self.parameters)
        return named(sig.OBJECT_INPUTS, {"x1": p1, "x2": p2, "v1": (0.0, 0.0), "v2": (0.0, 0.0)})

    @classmethod
    def dependencies(cls) -> dict[str, list[str]]:
        positions = [x(i, a) for i in ROBOTS for a in AXES]
        deps = {f(i, a): [x(i, b) for b in AXES] for i in ROBOTS for a in AXES}
        deps.update({"eh_phio": [], "eh_dist": positions, "eh_fint": positions})
        return deps

    def make_block(self, params: PlanarObjectParameters) -> PlanarGraspedObject:
        block = PlanarGraspedObject(params)
        # at rest at t0 (the left limit of the velocity at the first sample)
        block.set_effectors(self._positions()[0], (0.0, 0.0), self._positions()[1], (0.0, 0.0))
        return block

    def _positions(self) -> list[list[float]]:
        return [[self.inputs[x(i, a)] for a in AXES] for i in ROBOTS]

    def compute_outputs(self) -> list[float]:
        p1, p2 = self._positions()
        self.block.set_effector_positions(p1, p2)  # velocities: those held over the step just ended
        return output_values(sig.OBJECT_OUTPUTS, self.block.outputs().signals())

    def step_block(self, t: float, h: float) -> None:
        (p1, p2), vel = self._positions(), [[self.inputs[v(i, a)] for a in AXES] for i in ROBOTS]
        self.block.set_effectors(p1, vel[0], p2, vel[1])
        self.block.step(t, h)

    def block_state(self) -> Any:
        return {"object": self.block.get_state(), "effectors": self.block.effector_inputs()}

    def set_block_state(self, state: Any) -> None:
        self.block.set_state(state["object"])
        self.block.set_effector_inputs(state["effectors"])
