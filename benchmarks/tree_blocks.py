"""How a source tree of coopfmu builds the circle task's blocks, for the benchmarks that compare two trees.

The construction API changed with issue 18: before it (e.g. bf20c29) every block took the scenario's nested
parameter dict (``foundation.params.load``) and the name of its robot; since then a scenario reads its file once
into typed values (``get_scenario("circle").load_params``) and each block takes its own typed parameters. A
benchmark that compares two trees builds each tree's blocks with that tree's own construction, chosen by what the
tree offers (:func:`construction`), from the same file values (``circle.toml`` with the same overrides), so
both sides compute the same task with the same parameters.
"""
from __future__ import annotations

from pathlib import Path
from types import ModuleType

import numpy as np

from revision_trees import ROOT, export_revision, import_tree

#: the modules of a tree that the constructions below use (present in every tree since bf20c29)
MODULES = ("foundation.params", "coopfmu.scenarios.circle", "coopfmu.scenarios.circle.reference", "plant.arm",
           "plant.contact", "plant.sensors", "plant.grasp", "controller.hybrid", "controller.trajectory",
           "observer.velocity")


class DictConstruction:
    """Trees before the typed parameters: the blocks of robot ``name`` built from the nested parameter dict."""

    api = "parameter dict"

    def __init__(self, m: dict[str, ModuleType]) -> None:
        self.m = m

    def load(self, overrides: dict):
        return self.m["foundation.params"].load("circle", overrides)

    def arm_plant(self, params, name: str):
        return self.m["plant.arm"].ArmPlant(params, name)

    def initial_joint_angles(self, params, name: str) -> np.ndarray:
        return self.m["plant.grasp"].initial_joint_angles(params, name)

    def object_contact(self, params):
        contact = self.m["plant.contact"]
        return contact.ObjectContact(contact.ContactParams.from_params(params),
                                     params["simulation"]["internal_step_s"], extrapolate=True,
                                     force_sensors=self.m["plant.sensors"].force_sensors(params))

    def contact_model(self, params):
        contact = self.m["plant.contact"]
        return contact.ContactModel(contact.ContactParams.from_params(params))

    def controller(self, params, name: str):
        """The controller as its FMU builds it: with a task of its own, no reachability check."""
        return self.m["controller.hybrid"].HybridController(params, name)

    def observer(self, params, name: str):
        return self.m["observer.velocity"].VelocityObserver.from_params(params, name,
                                                                        self.initial_joint_angles(params, name))

    def task(self, params):
        return self.m["controller.trajectory"].CircleTask(params)

    def run_reference(self, params, stop_time_s: float | None):
        return self.m["coopfmu.scenarios.circle.reference"].run_reference(params, stop_time_s=stop_time_s)


class TypedConstruction(DictConstruction):
    """Trees with typed per-block parameters (issue 18 on): each block from its own typed values."""

    api = "typed parameters"

    def load(self, overrides: dict):
        # the tree's own scenario object: get_scenario would import the scenario of this process's tree
        return self.m["coopfmu.scenarios.circle"].SCENARIO.load_params(overrides)

    def arm_plant(self, params, name: str):
        return self.m["plant.arm"].ArmPlant(params.robot(name).plant)

    def initial_joint_angles(self, params, name: str) -> np.ndarray:
        return np.array(params.robot(name).plant.q_start_rad, float)

    def object_contact(self, params):
        return self.m["plant.contact"].ObjectContact.of(params.contact)

    def contact_model(self, params):
        return self.m["plant.contact"].ContactModel(params.contact.object)

    def controller(self, params, name: str):
        """The controller as its FMU builds it: with a task of its own, no reachability check."""
        return self.m["controller.hybrid"].HybridController(params.robot(name).controller)

    def observer(self, params, name: str):
        return self.m["observer.velocity"].VelocityObserver(params.robot(name).observer)

    def task(self, params):
        return params.circle_task()


def construction(m: dict[str, ModuleType]) -> DictConstruction:
    """The construction the tree of modules ``m`` (imported from :data:`MODULES`) offers."""
    typed = hasattr(m["plant.arm"], "ArmPlantParams")
    return (TypedConstruction if typed else DictConstruction)(m)


def tree_at(rev: str | None, folder: Path) -> DictConstruction:
    """The construction of this tree (``rev`` None) or of the tree at git revision ``rev``, exported below
    ``folder`` and imported beside this one."""
    return construction(import_tree(ROOT if rev is None else export_revision(rev, folder), MODULES))
