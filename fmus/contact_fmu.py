"""FMU adapter of the grasped object and both contacts with their force sensors (plant.contact).

Inputs are the two tool-tip states; inside a step the tool tips move linearly from them
(``extrapolate_inputs``), which removes the drag a held position would add (spec §8.5). Outputs read after a
step, before new inputs are set, are those of the extrapolated tips (the block's own state). Contact i's force,
normal force, penetration and slip flag depend directly on tool tip i's inputs (not on the other tip's);
the object state does not depend on any input.
"""
from __future__ import annotations

from operator import itemgetter

from foundation.signals import circle as sig, named, names
from plant.contact import ContactModel, ObjectContact, ObjectContactParams

from .adapter import Adapter, DefaultExperiment, ports

_TIP_INPUTS = {i: names(sig.tool_tip_inputs(i)) for i in (1, 2)}   # positions, then velocities
#: both tool tips' positions, then both velocities, among the inputs (set_tips takes them as 6 values each)
_TIPS_X = itemgetter(*_TIP_INPUTS[1][:3], *_TIP_INPUTS[2][:3])
_TIPS_V = itemgetter(*_TIP_INPUTS[1][3:], *_TIP_INPUTS[2][3:])


class ContactAdapter(Adapter):
    description = "The grasped box (3 DOF) and its two compliant contacts with Coulomb limit and force sensors"
    parameters, inputs_table, outputs_table = ObjectContactParams(), sig.CONTACT_INPUTS, sig.CONTACT_OUTPUTS
    #: exchanged with the plants at its internal step (spec §8.3)
    default_experiment = DefaultExperiment(step_size_s=ObjectContactParams().internal_step_s, stop_time_s=13.005)

    def input_starts(self) -> dict[str, float]:
        # the tool tips at the grasp equilibrium of the block's own object, at rest: the outputs before the
        # first exchange are the preload
        tips = ContactModel(self.parameters.object).initial_state()[1]
        return named(sig.CONTACT_INPUTS, {"x1": tips[0], "x2": tips[1], "v1": (0.0,) * 3, "v2": (0.0,) * 3})

    @classmethod
    def dependencies(cls) -> dict[str, list[str]]:
        # contact i's force, sensed force, penetration and slip depend on its own tool tip (and the state)
        deps = {p.name: _TIP_INPUTS[i] for i in (1, 2) for p in ports(sig.contact_force_outputs(i))}
        deps.update({p.name: [] for p in cls.output_ports() if p.name.startswith("obj_")})
        return deps

    @classmethod
    def output_bounds(cls, params: ObjectContactParams) -> dict[str, tuple[float | None, float | None]]:
        return {sig.contact_port(i, "slip"): (0.0, 1.0) for i in (1, 2)}  # flags

    def make_block(self, params: ObjectContactParams) -> ObjectContact:
        return ObjectContact.of(params)

    def _set_tips(self) -> None:
        # Only new inputs move the tips: after a step the block holds the tips where it extrapolated them to.
        if not self.take_inputs():
            return
        self.block.set_tips(_TIPS_X(self.inputs), _TIPS_V(self.inputs))

    def compute_outputs(self) -> list[float]:
        self._set_tips()
        return self.block.output_row()  # the order of sig.CONTACT_OUTPUTS (tests/test_fmus.py)

    def step_block(self, t: float, h: float) -> None:
        self._set_tips()
        self.block.step(h)
