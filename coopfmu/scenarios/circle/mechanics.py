"""The circle system with its mechanics as one FMU (``cosimulation.mechanics = "container"``).

Both plants and the object/contact FMU go into one fmucontainer FMU, component ``mechanics``, which steps
them inside at ``cosimulation.plant_contact_step_s`` (1 ms); outside, the system has five components
(``mechanics``, two observers, two controllers), every one at ``cell.sample_time_s`` (9 ms). This is the
export for masters that cannot run components at different steps or resolve the plant-contact exchange
(spec §8.5: "ship plant + ObjectContact also as one composite FMU").

The container's ports are the members' variables as ``<component>__<variable>`` (``mechanics.contact__r1_lambda``
in a results CSV); :func:`member_columns` gives the recorded columns under the seven-component names
(``contact.r1_lambda``), so the summary, the plots and the comparison with the reference read them as usual.
"""
from __future__ import annotations

from pathlib import Path
from typing import Mapping

import numpy as np

from foundation.signals import circle as sig
from master.ssp import SystemSpec

from ...container import SEPARATOR, merge_components, split_container_port
from .parameters import CircleParameters

MECHANICS_COMPONENT = "mechanics"
MECHANICS_FMU = "CoopfmuMechanics.fmu"


def mechanics_members(params: CircleParameters) -> list[str]:
    """The components the container holds: every plant and the contact."""
    return [sig.plant_component(r) for r in params.robot_names] + [sig.CONTACT_COMPONENT]


def container_system(spec: SystemSpec, params: CircleParameters, fmu_dir: Path) -> tuple[SystemSpec, list[str]]:
    """``spec`` (the seven-component circle system) with the mechanics merged into ``fmu_dir/CoopfmuMechanics.fmu``.

    Returns the five-component system and fmucontainer's build log (its "loop of links" warnings: the plants
    and the contact feed each other, a loop the container's one-inner-step link delay breaks).
    """
    return merge_components(spec, mechanics_members(params), MECHANICS_COMPONENT, Path(fmu_dir) / MECHANICS_FMU,
                            step_size_s=params.run.sample_time_s)


def member_name(name: str) -> str | None:
    """``<component>.<variable>`` of a recorded ``mechanics.<component>__<variable>``; None for another name."""
    prefix = MECHANICS_COMPONENT + "."
    if name.startswith(prefix) and SEPARATOR in name:
        return sig.column(*split_container_port(name[len(prefix):]))
    return None


def member_columns(columns: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """``columns`` with each ``mechanics.<component>__<variable>`` also under ``<component>.<variable>``."""
    named = dict(columns)
    for name, values in columns.items():
        member = member_name(name)
        if member is not None:
            named[member] = values
    return named
