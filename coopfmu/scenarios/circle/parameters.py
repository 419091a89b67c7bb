"""The circle task's parameters: ``foundation/data/circle.toml`` read once and built into the typed values of
every block of its system (Pinocchio's Model: built once, passed down).

Each key of the file feeds one field of a block's typed parameters and is checked by that field's own range
or choices (an error names the file and the key); a key that feeds nothing is refused. What the file's
sections become:

* ``robots.<name>`` (geometry), ``.motor``, ``.sensors``, ``.gains`` -> each robot's arm
  (:class:`plant.arm.ArmPlantParams`), observer (:class:`observer.velocity.ObserverParams`), controller
  (:class:`controller.hybrid.HybridControllerParams`) and force sensor, started at the grasp equilibrium
  (spec §3.6: the joint angles that put the tool tips on the pressed-in faces);
* ``object``, ``task``, ``controller`` -> the object/contact block (:class:`plant.contact.ObjectContactParams`),
  the controllers' task and control law;
* ``cell``, ``simulation`` -> fields of those blocks (gravity, steps, amplifier mode, encoders, noise);
* ``cell.sample_time_s``, ``cell.stop_time_s``, ``cosimulation`` -> :class:`CircleRun`, how the system runs.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Mapping

from controller.hybrid import HybridControllerParams, HybridGains, HybridLaw
from controller.trajectory import CircleTask, CircleTaskParams
from foundation import params as P
from foundation.typed import POSITIVE, ParameterReader, Typed, param
from master import ALGORITHMS, FEEDTHROUGH
from observer.velocity import ObserverParams
from plant.arm import ArmPlantParams
from plant.contact import ContactParams, ObjectContactParams
from plant.grasp import initial_joint_angles
from plant.motor import MotorParams
from plant.robot import InverseKinematicsError, RobotModel, RobotParams, robot_model
from plant.sensors import EncoderParams, ForceSensorParams

from ..base import ScenarioParameters, rate_param

#: ``cosimulation.mechanics``: plants and contact as three FMUs, or inside one fmucontainer FMU
MECHANICS = ("separate", "container")
#: the robot indices of the task: index 1 grasps the object's -x face, index 2 its +x face
ROBOT_INDICES = (1, 2)


@dataclass(frozen=True)
class CircleRun(Typed):
    """How the circle system runs (the scenario's own settings, not a block's)."""

    sample_time_s: float = param(0.009, "controller sampling and communication step of controllers and "
                                        "observers", POSITIVE)
    stop_time_s: float = param(13.005, "end of a run", POSITIVE)
    plant_contact_step_s: float = param(0.001, "exchange step of the plants and the object/contact", POSITIVE)
    feedthrough: str = param("resolve", "resolve: direct feedthrough re-evaluated at each communication point; "
                                        "delay: outputs only after doStep", choices=FEEDTHROUGH)
    mechanics: str = param("separate", "separate: plants and contact as three FMUs; container: one fmucontainer "
                                       "FMU", choices=MECHANICS)
    rate: str = rate_param()
    algorithm: str = param("jacobi", "the master's algorithm for this system", choices=ALGORITHMS)


@dataclass(frozen=True)
class CircleRobot:
    """One robot of the task: its name, index, and its blocks' typed parameters (started at the grasp)."""

    name: str
    index: int
    plant: ArmPlantParams
    observer: ObserverParams
    controller: HybridControllerParams


@dataclass(frozen=True, eq=False)
class CircleParameters(ScenarioParameters):
    """The circle task's file values (read by key, as a mapping) and the typed values built from them once."""

    run: CircleRun
    robots: tuple[CircleRobot, ...]      # ordered by index
    contact: ObjectContactParams
    task: CircleTaskParams
    kinematic_models: Mapping[str, RobotModel]   # each arm's model, as the grasp and the task's references use it

    @property
    def robot_names(self) -> list[str]:
        return [r.name for r in self.robots]

    def robot(self, name: str) -> CircleRobot:
        """The robot ``name`` (KeyError naming the known ones)."""
        by_name = {r.name: r for r in self.robots}
        if name not in by_name:
            raise KeyError(f"unknown robot {name!r} (known: {self.robot_names})")
        return by_name[name]

    def circle_task(self) -> CircleTask:
        """The task of both robots, on the kinematic models built with these parameters."""
        return CircleTask(self.task, self.kinematic_models)


def _robot_parts(reader: ParameterReader, name: str) -> dict[str, Any]:
    key = f"robots.{name}"
    return {"robot": reader.take(RobotParams, key), "motor": reader.take(MotorParams, f"{key}.motor"),
            "gains": reader.take(HybridGains, f"{key}.gains"),
            "encoder": reader.take(EncoderParams, None, keys={
                "counts_per_motor_rev": f"{key}.sensors.encoder_counts_per_motor_rev",
                "quantization": "simulation.encoder_quantization"}),
            "observer": reader.take(ObserverParams, None, keys={
                "Lambda_z_per_s": f"{key}.gains.Lambda_z_per_s", "k_d_per_s": f"{key}.gains.k_d_per_s",
                "sample_time_s": "cell.sample_time_s"}, given={"qhat_start_rad": ObserverParams().qhat_start_rad}),
            "sensor": reader.take(ForceSensorParams, None, keys={
                "noise_sigma_N": f"{key}.sensors.force_noise_sigma_N", "noisy": "simulation.force_noise",
                "seed": "simulation.force_noise_seed"})}


def _robot_names(reader: ParameterReader) -> list[str]:
    robots = reader.value("robots")
    indices = {name: reader.value(f"robots.{name}.index") for name in robots}
    if sorted(indices.values()) != list(ROBOT_INDICES):
        raise P.ParameterError(f"{reader.source}: robots.*.index = {indices}: the circle task has one robot of "
                               f"each index {ROBOT_INDICES} (1 grasps the -x face, 2 the +x face)")
    return sorted(indices, key=indices.get)


def _grasp(name: str, index: int, parts: Mapping[str, Any], contact: ContactParams, gravity_m_per_s2: float,
           source: str) -> tuple[RobotModel, tuple[float, float, float]]:
    model = robot_model(name, parts["robot"], parts["motor"], gravity_m_per_s2)
    try:
        return model, tuple(float(q) for q in initial_joint_angles(model, contact, index))
    except InverseKinematicsError as exc:
        raise P.ParameterError(f"{source}: robots.{name} cannot grasp the object at object.centre_initial_m: "
                               f"{exc}") from None


def build_circle_parameters(values: dict[str, Any], source: str) -> CircleParameters:
    """The typed values of every block of the circle system from the file's values (already overridden).

    Raises:
        foundation.params.ParameterError: naming the file and the key (range, choice, type, a key no block
            uses, robot indices, a grasp out of reach).
    """
    reader = ParameterReader(values, source)
    contact = reader.take(ContactParams, "object", keys={"gravity_m_per_s2": "cell.gravity_m_per_s2",
                                                         "squeeze_force_N": "task.squeeze_force_N"})
    task = reader.take(CircleTaskParams, "task", keys={"grasp_length_m": "object.grasp_length_m",
                                                       "centre_initial_m": "object.centre_initial_m"})
    law = reader.take(HybridLaw, "controller")
    run = reader.take(CircleRun, "cosimulation", keys={"sample_time_s": "cell.sample_time_s",
                                                       "stop_time_s": "cell.stop_time_s"})
    plant_common = reader.take(ArmPlantParams, None, keys={
        "gravity_m_per_s2": "cell.gravity_m_per_s2", "internal_step_s": "simulation.internal_step_s",
        "amp_mode": "simulation.amp_mode"}, given={f: getattr(ArmPlantParams(), f) for f in (
            "robot", "motor", "encoder", "q_start_rad")})
    robots, models, sensors = [], {}, {}
    for name in _robot_names(reader):
        index = reader.value(f"robots.{name}.index")
        parts = _robot_parts(reader, name)
        models[name], q0 = _grasp(name, index, parts, contact, plant_common.gravity_m_per_s2, source)
        sensors[index] = dataclasses.replace(parts["sensor"], seed=parts["sensor"].seed + index - 1)
        robots.append(CircleRobot(
            name, index,
            plant=dataclasses.replace(plant_common, robot=parts["robot"], motor=parts["motor"],
                                      encoder=parts["encoder"], q_start_rad=q0),
            observer=dataclasses.replace(parts["observer"], qhat_start_rad=q0),
            controller=HybridControllerParams(robot=parts["robot"], motor=parts["motor"], gains=parts["gains"],
                                              law=law, task=task, gravity_m_per_s2=plant_common.gravity_m_per_s2,
                                              amp_mode=plant_common.amp_mode, sample_time_s=run.sample_time_s)))
    object_contact = ObjectContactParams(object=contact, internal_step_s=plant_common.internal_step_s,
                                         extrapolate_inputs=True, sensor1=sensors[1], sensor2=sensors[2])
    reader.value("controller.gains")  # the gain set: applied by the loader ([presets."controller.gains"])
    unread = reader.unread()
    if unread:
        raise P.ParameterError(f"{source}: {', '.join(unread)}: no block of the circle task uses "
                               f"{'these parameters' if len(unread) > 1 else 'this parameter'}")
    return CircleParameters(file_values=values, source=source, run=run, robots=tuple(robots), contact=object_contact,
                            task=task, kinematic_models=models)
