"""FMU adapter of the grasped object and both contacts with their force sensors (plant.contact).

Inputs are the two tool-tip states; inside a step the tool tips move linearly from them
(``extrapolate_inputs``), which removes the drag a held position would add (spec §8.5). Outputs read after a
step, before new inputs are set, are those of the extrapolated tips (the block's own state). Contact i's force,
normal force, penetration and slip flag depend directly on tool tip i's inputs (not on the other tip's);
the object state does not depend on any input.
"""
from __future__ import annotations

import numpy as np

from foundation.signals import circle as sig
from plant.contact import ContactModel, ObjectContact, ObjectContactParams

from .adapter import Adapter, DefaultExperiment, PortSpec, output_ports, output_values

_TIP_INPUTS = {i: sig.axes(sig.contact_port(i, "ee")) + [sig.contact_port(i, f"ee_v{a}") for a in sig.AXES]
               for i in (1, 2)}


class ContactAdapter(Adapter):
    description = "The grasped box (3 DOF) and its two compliant contacts with Coulomb limit and force sensors"
    parameters = ObjectContactParams()
    #: exchanged with the plants at its internal step (spec §8.3)
    default_experiment = DefaultExperiment(step_size_s=ObjectContactParams().internal_step_s, stop_time_s=13.005)

    @classmethod
    def input_ports(cls) -> list[PortSpec]:
        ports = []
        for i in (1, 2):
            names = _TIP_INPUTS[i]
            ports += [PortSpec(n, "m", f"tool tip {i} position, world {a}") for n, a in zip(names[:3], sig.AXES)]
            ports += [PortSpec(n, "m/s", f"tool tip {i} velocity, world {a}") for n, a in zip(names[3:], sig.AXES)]
        return ports

    def input_start(self, name: str) -> float:
        # the grasp equilibrium of the block's own object, so that the outputs before the first exchange are
        # the preload
        for i in (1, 2):
            if name in _TIP_INPUTS[i][:3]:
                tips = ContactModel(self.parameters.object).initial_state()[1]
                return float(tips[i - 1][_TIP_INPUTS[i].index(name)])
        return 0.0

    @classmethod
    def output_ports(cls) -> list[PortSpec]:
        return output_ports(sig.CONTACT_OUTPUTS)

    @classmethod
    def dependencies(cls) -> dict[str, list[str]]:
        # contact i's force, sensed force, penetration and slip depend on its own tool tip (and the state)
        deps = {p.name: _TIP_INPUTS[i] for i in (1, 2) for p in output_ports(sig.contact_force_outputs(i))}
        deps.update({p.name: [] for p in cls.output_ports() if p.name.startswith("obj_")})
        return deps

    def make_block(self, params: ObjectContactParams) -> ObjectContact:
        return ObjectContact.of(params)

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
        values = {"obj": x_o, "obj_v": v_o}
        for i in (1, 2):
            values.update({f"Fc{i}": F_c[i - 1], sig.contact_port(i, "lambda"): lam[i - 1],
                           sig.contact_port(i, "pen"): delta[i - 1], sig.contact_port(i, "slip"): slip[i - 1]})
        return output_values(sig.CONTACT_OUTPUTS, values)

    def step_block(self, t: float, h: float) -> None:
        self._set_tips()
        self.block.step(h)
