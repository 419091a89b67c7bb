"""The circle task as data: an SSP system of our FMUs with every parameter bound from the typed parameters.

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

from foundation.signals import circle as sig
from master import ComponentSpec, ConnectionSpec, SystemSpec

from ...bindings import parameter_values
from .parameters import CircleParameters

PLANT_FMU = "CoopfmuPlant.fmu"
CONTACT_FMU = "CoopfmuObjectContact.fmu"
OBSERVER_FMU = "CoopfmuVelocityObserver.fmu"
CONTROLLER_FMU = "CoopfmuHybridController.fmu"


def circle_system(params: CircleParameters, fmu_dir: Path) -> SystemSpec:
    """The circle system of our FMUs in ``fmu_dir`` with ``params`` bound (not yet written)."""
    fmu_dir = Path(fmu_dir)
    run = params.run
    h, fast = run.sample_time_s, run.plant_contact_step_s
    components = [ComponentSpec(sig.CONTACT_COMPONENT, str(fmu_dir / CONTACT_FMU),
                                parameters=parameter_values(params.contact, params.source), step_size=fast)]
    connections: list[ConnectionSpec] = []

    def connect(a: str, va: str, b: str, vb: str) -> None:
        connections.append(ConnectionSpec(a, va, b, vb))

    for robot in params.robots:
        i = robot.index
        plant, obs, ctrl = (sig.plant_component(robot.name), sig.observer_component(robot.name),
                            sig.controller_component(robot.name))
        components += [
            ComponentSpec(plant, str(fmu_dir / PLANT_FMU), parameters=parameter_values(robot.plant, params.source),
                          step_size=fast),
            ComponentSpec(obs, str(fmu_dir / OBSERVER_FMU),
                          parameters=parameter_values(robot.observer, params.source), step_size=h),
            ComponentSpec(ctrl, str(fmu_dir / CONTROLLER_FMU),
                          parameters=parameter_values(robot.controller, params.source), step_size=h),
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
    spec = SystemSpec(name=f"circle_{params.robots[0].controller.law.variant}", components=components,
                      connections=connections, start_time=0.0, stop_time=run.stop_time_s,
                      step_size=fast, algorithm=run.algorithm, feedthrough=run.feedthrough)
    if run.mechanics == "container":
        from .mechanics import container_system
        # fmucontainer's build log holds only its "loop of links" warnings for the plant-contact feedback;
        # the container system is single-rate already (every component at sample_time_s)
        spec, _build_log = container_system(spec, params, fmu_dir)
    elif run.rate == "uniform":
        for component in spec.components:  # every component at the base step; the sampled blocks keep 9 ms
            component.step_size = None
    return spec
