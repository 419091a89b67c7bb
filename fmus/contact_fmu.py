"""FMU adapter of the grasped object and both contacts with their force sensors (plant.contact).

Inputs are the two tool-tip states; inside a step the tool tips move linearly from them
(``extrapolate_inputs``), which removes the drag a held position would add (spec §8.5). Outputs read after a
step, before new inputs are set, are those of the extrapolated tips (the block's own state). Contact i's force,
normal force, penetration and slip flag depend directly on tool tip i's inputs (not on the other tip's);
the object state does not depend on any input.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from foundation.signals import circle as sig
from plant.contact import ContactParams, ObjectContact
from plant.sensors import force_sensors

from .adapter import Adapter, ExperimentKeys, PortSpec

_CONTACT_OUTPUTS = [([sig.contact_port(i, f"Fc_{a}") for a in sig.AXES], sig.contact_port(i, "lambda"),
                     sig.contact_port(i, "pen"), sig.contact_port(i, "slip")) for i in (1, 2)]
_OBJ, _OBJ_V = sig.axes("obj"), [f"obj_v{a}" for a in sig.AXES]
_TIP_INPUTS = {i: sig.axes(sig.contact_port(i, "ee")) + [sig.contact_port(i, f"ee_v{a}") for a in sig.AXES]
               for i in (1, 2)}


class ContactAdapter(Adapter):
    description = "The grasped box (3 DOF) and its two compliant contacts with Coulomb limit and force sensors"
    #: exchanges with the plants at their fast step (spec §8.3), inside the circle run
    default_experiment_keys = ExperimentKeys("cosimulation.plant_contact_step_s", "cell.stop_time_s")
    parameter_keys = ("object", "task.squeeze_force_N", "cell.gravity_m_per_s2", "simulation.internal_step_s",
                      "simulation.force_noise", "simulation.force_noise_seed", "robots.A465.index",
                      "robots.A465.sensors.force_noise_sigma_N", "robots.A255.index",
                      "robots.A255.sensors.force_noise_sigma_N")
    parameter_rename = {"robots.A465": "r1", "robots.A255": "r2"}

    def configure(self, defaults: dict[str, Any]) -> None:
        self._tips0 = ObjectContact(ContactParams.from_params(defaults), 1.0).tips_x

    def extra_parameters(self) -> list[tuple[PortSpec, Any]]:
        return [(PortSpec("extrapolate_inputs", "", "move the tool tips linearly inside a step (true) or hold "
                          "them (false)", kind="Boolean"), True)]

    def input_ports(self) -> list[PortSpec]:
        ports = []
        for i in (1, 2):
            names = _TIP_INPUTS[i]
            ports += [PortSpec(n, "m", f"tool tip {i} position, world {a}") for n, a in zip(names[:3], sig.AXES)]
            ports += [PortSpec(n, "m/s", f"tool tip {i} velocity, world {a}") for n, a in zip(names[3:], sig.AXES)]
        return ports

    def input_start(self, name: str) -> float:
        # the grasp equilibrium, so that the outputs before the first exchange are the preload
        for i in (1, 2):
            if name in _TIP_INPUTS[i][:3]:
                return float(self._tips0[i - 1][_TIP_INPUTS[i].index(name)])
        return 0.0

    def _force_outputs(self, i: int) -> list[PortSpec]:
        return ([PortSpec(sig.contact_port(i, f"Fc_{a}"), "N", f"contact force on tool tip {i}, world {a}")
                 for a in sig.AXES]
                + [PortSpec(sig.contact_port(i, "lambda"), "N", f"normal force at contact {i} as the force "
                            "sensor reads it (> 0 squeezing)"),
                   PortSpec(sig.contact_port(i, "pen"), "m", f"penetration of tool tip {i} into the face"),
                   PortSpec(sig.contact_port(i, "slip"), "1", f"1 while contact {i} slides (or is lost)")])

    def output_ports(self) -> list[PortSpec]:
        out = self._force_outputs(1) + self._force_outputs(2)
        out += [PortSpec(n, "m", f"object centre, world {a}") for n, a in zip(sig.axes("obj"), sig.AXES)]
        out += [PortSpec(f"obj_v{a}", "m/s", f"object velocity, world {a}") for a in sig.AXES]
        return out

    def dependencies(self) -> dict[str, list[str]]:
        # contact i's force, sensed force, penetration and slip depend on its own tool tip (and the state)
        deps = {p.name: _TIP_INPUTS[i] for i in (1, 2) for p in self._force_outputs(i)}
        deps.update({p.name: [] for p in self.output_ports() if p.name.startswith("obj_")})
        return deps

    def output_bounds(self, params: dict[str, Any]) -> dict[str, tuple[float | None, float | None]]:
        return {sig.contact_port(i, "slip"): (0.0, 1.0) for i in (1, 2)}  # a flag

    def make_block(self, params: dict[str, Any]) -> ObjectContact:
        return ObjectContact(ContactParams.from_params(params), params["simulation"]["internal_step_s"],
                             extrapolate=bool(self.parameter_values["extrapolate_inputs"]),
                             force_sensors=force_sensors(params))

    def _set_tips(self) -> None:
        # Only new inputs move the tips: after a step the block holds the tips where it extrapolated them to.
        if not self.take_inputs():
            return
        x = [[self.inputs[n] for n in _TIP_INPUTS[i][:3]] for i in (1, 2)]
        v = [[self.inputs[n] for n in _TIP_INPUTS[i][3:]] for i in (1, 2)]
        self.block.set_tips(np.array(x), np.array(v))

    def compute_outputs(self) -> dict[str, float]:
        self._set_tips()
        F_c, lam, delta, slip, x_o, v_o = self.block.outputs()
        values: dict[str, float] = {}
        for i, (forces, lam_name, pen_name, slip_name) in enumerate(_CONTACT_OUTPUTS):
            values.update(zip(forces, F_c[i].tolist()))
            values[lam_name] = float(lam[i])
            values[pen_name] = float(delta[i])
            values[slip_name] = float(slip[i])
        values.update(zip(_OBJ, x_o.tolist()))
        values.update(zip(_OBJ_V, v_o.tolist()))
        return values

    def step_block(self, t: float, h: float) -> None:
        self._set_tips()
        self.block.step(h)
