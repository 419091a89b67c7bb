"""The circle task as data: an SSP system of our FMUs with every parameter bound from the parameter file.

Seven components (spec §8.1, Architecture B): ``plant_A465``, ``plant_A255`` (the same plant FMU, bound
to each robot's values), ``contact`` (object and both contacts), ``observer_<robot>`` and
``controller_<robot>``. The plants and the contact exchange every ``cosimulation.plant_contact_step_s``
(a multiple of the 9 ms controller step divides it), because the object's contact mode (316 rad/s at
k_n = 2e4 N/m) lies above the 9 ms Nyquist frequency (spec §8.3, §8.5); controllers and observers run at
the 9 ms sample. The step sizes travel in the SSP as libcosim's ``osp:StepSizeHint`` annotations.

``cosimulation.rate = "uniform"`` writes the single-rate system for engines that give every component one
step (OMSimulator): every component at ``plant_contact_step_s`` and no component annotation. The controllers
and observers then get 1 ms steps and keep their own 9 ms sample clock (:mod:`fmus.sampled`): a master that
resolves feedthrough computes the same system as on the multi-rate one, a master that reads outputs only
after ``doStep`` acts one base step (1 ms) late instead of one sample.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

from foundation.params import robot_names
from foundation.signals import circle as sig
from master import ComponentSpec, ConnectionSpec, ParameterValue, SystemSpec

from ...bindings import adapter_bindings

PLANT_FMU = "CoopfmuPlant.fmu"
CONTACT_FMU = "CoopfmuObjectContact.fmu"
OBSERVER_FMU = "CoopfmuVelocityObserver.fmu"
CONTROLLER_FMU = "CoopfmuHybridController.fmu"


def _bindings(adapter_cls: type, params: Mapping[str, Any], robot: str) -> list[ParameterValue]:
    """The adapter's file-backed parameters for ``robot``, plus its initial joint angles (grasp equilibrium)."""
    from fmus.adapter import MetadataProbe
    from plant.grasp import initial_joint_angles

    values = adapter_bindings(adapter_cls, params, robot)
    names = {n.split("[")[0] for n in adapter_cls(MetadataProbe()).parameter_values}
    q0 = initial_joint_angles(params, robot)
    for start_name in ("q_start", "qhat_start"):
        if start_name in names:
            values += [ParameterValue(n, "Real", float(q0[j]), origin="grasp equilibrium (spec §3.6)")
                       for j, n in enumerate(sig.joints(start_name))]
    return values


def circle_system(params: Mapping[str, Any], fmu_dir: Path) -> SystemSpec:
    """The circle system of our FMUs in ``fmu_dir`` with ``params`` bound (not yet written)."""
    from fmus.contact_fmu import ContactAdapter
    from fmus.controller_fmu import ControllerAdapter
    from fmus.observer_fmu import ObserverAdapter
    from fmus.plant_fmu import PlantAdapter

    fmu_dir = Path(fmu_dir)
    h = float(params["cell"]["sample_time_s"])
    fast = float(params["cosimulation"]["plant_contact_step_s"])
    components = [ComponentSpec(sig.CONTACT_COMPONENT, str(fmu_dir / CONTACT_FMU),
                                parameters=adapter_bindings(ContactAdapter, params), step_size=fast)]
    connections: list[ConnectionSpec] = []

    def connect(a: str, va: str, b: str, vb: str) -> None:
        connections.append(ConnectionSpec(a, va, b, vb))

    for robot in robot_names(params):
        i = int(params["robots"][robot]["index"])
        plant, obs, ctrl = sig.plant_component(robot), sig.observer_component(robot), sig.controller_component(robot)
        components += [
            ComponentSpec(plant, str(fmu_dir / PLANT_FMU), parameters=_bindings(PlantAdapter, params, robot),
                          step_size=fast),
            ComponentSpec(obs, str(fmu_dir / OBSERVER_FMU), parameters=_bindings(ObserverAdapter, params, robot),
                          step_size=h),
            ComponentSpec(ctrl, str(fmu_dir / CONTROLLER_FMU),
                          parameters=_bindings(ControllerAdapter, params, robot), step_size=h),
        ]
        for a in sig.AXES:
            connect(plant, f"ee_{a}", sig.CONTACT_COMPONENT, sig.contact_port(i, f"ee_{a}"))
            connect(plant, f"ee_v{a}", sig.CONTACT_COMPONENT, sig.contact_port(i, f"ee_v{a}"))
            connect(sig.CONTACT_COMPONENT, sig.contact_port(i, f"Fc_{a}"), plant, f"Fc_{a}")
        connect(sig.CONTACT_COMPONENT, sig.contact_port(i, "lambda"), ctrl, "lambda")
        for q, u, rdd in zip(sig.joints("q"), sig.joints("u"), sig.joints("qrdd")):
            connect(plant, q, obs, q)
            connect(plant, q, ctrl, q)
            connect(ctrl, u, plant, u)
            connect(ctrl, rdd, obs, rdd)
        for name in ("qhat", "qhatdot", "qodot"):
            for v in sig.joints(name):
                connect(obs, v, ctrl, v)
    spec = SystemSpec(name=f"circle_{params['controller']['variant']}", components=components,
                      connections=connections, start_time=0.0, stop_time=float(params["cell"]["stop_time_s"]),
                      step_size=fast, algorithm=str(params["cosimulation"]["algorithm"]),
                      feedthrough=str(params["cosimulation"]["feedthrough"]))
    if params["cosimulation"]["mechanics"] == "container":
        from .mechanics import container_system
        # fmucontainer's build log holds only its "loop of links" warnings for the plant-contact feedback;
        # the container system is single-rate already (every component at cell.sample_time_s)
        spec, _build_log = container_system(spec, params, fmu_dir)
    elif params["cosimulation"]["rate"] == "uniform":
        for component in spec.components:  # every component at the base step; the sampled blocks keep 9 ms
            component.step_size = None
    return spec

