"""FMU adapter of one arm with its DC drives and encoders (plant.arm.ArmPlant).

One FMU serves both robots: its parameters are the arm's typed parameters (:class:`plant.arm.ArmPlantParams`,
start values the A465's) and a scenario binds each instance's values (the circle's SSP: the A465's to one,
the A255's to the other). It names its robot in messages from ``robot.index`` (``robot 2``; no String
parameter, which some SSP engines refuse). All outputs depend on the state only (no direct feedthrough).
"""
from __future__ import annotations

from operator import itemgetter
from typing import Any

import numpy as np

from foundation.signals import circle as sig
from plant.arm import ArmPlant, ArmPlantParams

from .adapter import Adapter, DefaultExperiment

#: the command voltages and the contact force among the inputs, as tuples (the plant takes any sequence of 3)
_U, _FC = itemgetter(*sig.joints("u")), itemgetter(*sig.axes("Fc"))


class PlantAdapter(Adapter):
    description = "One CRS arm (joints 1-3): Pinocchio rigid-body dynamics, DC motors behind gears, encoders"
    parameters, inputs_table, outputs_table = ArmPlantParams(), sig.PLANT_INPUTS, sig.PLANT_OUTPUTS
    #: exchanged with a contact at its internal step (the contact mode lies above a 9 ms Nyquist rate, spec §8.3)
    default_experiment = DefaultExperiment(step_size_s=ArmPlantParams().internal_step_s, stop_time_s=13.005)

    @classmethod
    def dependencies(cls) -> dict[str, list[str]]:
        return {p.name: [] for p in cls.output_ports()}

    def make_block(self, params: ArmPlantParams) -> ArmPlant:
        return ArmPlant(params)

    def compute_outputs(self) -> list[float]:
        return self.block.output_row()

    def step_block(self, t: float, h: float) -> None:
        plant, inputs = self.block, self.inputs
        plant.command_V, plant.contact_force_N = _U(inputs), _FC(inputs)
        plant.step(h)

    def block_state(self) -> Any:
        return self.block.state.copy()

    def set_block_state(self, state: Any) -> None:
        self.block.state = np.array(state, float)
