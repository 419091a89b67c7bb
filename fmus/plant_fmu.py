"""FMU adapter of one arm with its DC drives and encoders (plant.arm.ArmPlant).

One FMU serves both robots: its parameters are the robot section of the parameter source
(``robot.*``, start values from the A465) and the SSP binds the A255's values to a second instance.
All outputs depend on the state only (no direct feedthrough).
"""
from __future__ import annotations

from typing import Any

import numpy as np

from foundation.params import robot_names
from foundation.signals import circle as sig
from plant.arm import ArmPlant
from plant.grasp import initial_joint_angles

from .adapter import Adapter, ExperimentKeys, PortSpec

ROBOT = "A465"  # the robot whose values are the start values
_U, _FC = sig.joints("u"), sig.axes("Fc")
_OUTPUT_NAMES = (("q", sig.joints("q")), ("qdot_true", sig.joints("qdot_true")), ("ee", sig.axes("ee")),
                 ("ee_v", [f"ee_v{a}" for a in sig.AXES]), ("current", sig.joints("current")),
                 ("tau", sig.joints("tau")))


def _robot_keys(params: dict[str, Any]) -> tuple[str, ...]:
    # The plant needs geometry, masses, friction, motor and encoder data, not the controller gains.
    robot = params["robots"][ROBOT]
    keys = [f"robots.{ROBOT}.{k}" for k in robot if k not in ("gains", "sensors")]
    keys.append(f"robots.{ROBOT}.sensors.encoder_counts_per_motor_rev")
    return tuple(keys)


def _robot_named(defaults: dict[str, Any], index: int) -> str:
    """The robot of the parameter file with this ``index`` (its name in this instance's messages)."""
    return next((name for name in robot_names(defaults) if defaults["robots"][name]["index"] == index), f"robot {index}")


class PlantAdapter(Adapter):
    description = "One CRS arm (joints 1-3): Pinocchio rigid-body dynamics, DC motors behind gears, encoders"
    #: exchanges with the contact at its fast step (spec §8.3), inside the circle run
    default_experiment_keys = ExperimentKeys("cosimulation.plant_contact_step_s", "cell.stop_time_s")
    parameter_rename = {f"robots.{ROBOT}": "robot"}

    def configure(self, defaults: dict[str, Any]) -> None:
        self.parameter_keys = _robot_keys(defaults) + (
            "cell.gravity_m_per_s2", "simulation.internal_step_s", "simulation.amp_mode",
            "simulation.encoder_quantization")
        self._q_start_default = initial_joint_angles(defaults, ROBOT)

    def extra_parameters(self) -> list[tuple[PortSpec, Any]]:
        return [(PortSpec(n, "rad", f"initial joint angle q{j + 1}(0), at rest, currents balancing gravity"),
                 float(self._q_start_default[j])) for j, n in enumerate(sig.joints("q_start"))]

    def input_ports(self) -> list[PortSpec]:
        return ([PortSpec(n, "V", f"amplifier command of joint {j + 1}, held over the step")
                 for j, n in enumerate(sig.joints("u"))]
                + [PortSpec(n, "N", f"contact force on the tool tip, world {a}")
                   for n, a in zip(sig.axes("Fc"), sig.AXES)])

    def output_ports(self) -> list[PortSpec]:
        out = [PortSpec(n, "rad", f"encoder reading of joint {j + 1}") for j, n in enumerate(sig.joints("q"))]
        out += [PortSpec(n, "rad/s", f"true velocity of joint {j + 1} (logging only: no tachometers)")
                for j, n in enumerate(sig.joints("qdot_true"))]
        out += [PortSpec(n, "m", f"tool-tip position, world {a}") for n, a in zip(sig.axes("ee"), sig.AXES)]
        out += [PortSpec(f"ee_v{a}", "m/s", f"tool-tip velocity, world {a}") for a in sig.AXES]
        out += [PortSpec(n, "A", f"motor current of joint {j + 1}") for j, n in enumerate(sig.joints("current"))]
        out += [PortSpec(n, "N.m", f"motor torque at joint {j + 1}") for j, n in enumerate(sig.joints("tau"))]
        return out

    def dependencies(self) -> dict[str, list[str]]:
        return {p.name: [] for p in self.output_ports()}

    def make_block(self, params: dict[str, Any]) -> ArmPlant:
        plant = ArmPlant(params, ROBOT, label=_robot_named(self._defaults, params["robots"][ROBOT]["index"]))
        q0 = np.array([self.parameter_values[n] for n in sig.joints("q_start")])
        plant.state = plant.dynamics.gravity_balanced_state(q0)
        return plant

    def compute_outputs(self) -> dict[str, float]:
        o = self.block.outputs()
        values: dict[str, float] = {}
        for key, names in _OUTPUT_NAMES:
            values.update(zip(names, o[key].tolist()))
        return values

    def step_block(self, t: float, h: float) -> None:
        plant, inputs = self.block, self.inputs
        plant.command_V = np.array([inputs[n] for n in _U], float)
        plant.contact_force_N = np.array([inputs[n] for n in _FC], float)
        plant.step(h)

    def block_state(self) -> Any:
        return self.block.state.copy()

    def set_block_state(self, state: Any) -> None:
        self.block.state = np.array(state, float)
