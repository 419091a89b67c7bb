"""The scenario registry: the scenarios of this package, those other packages register, and their protocol.

A scenario is data (its parameter file) plus one small :class:`Scenario` object that the code which runs,
compares or sweeps scenarios uses without branching on names. Its protocol::

    sc = get_scenario("circle")          # or "uncertain-length"; scenario_names() lists them
    sc.name                              # the one spelling: CLI word, summary["scenario"]
    sc.options                           # CLI option -> parameter key, e.g. {"controller": "controller.variant"}
    params = sc.load_params(["controller=baseline", "cell.stop_time_s=1.008"])   # or a mapping: the file read
                                         # once, its blocks' typed parameters built once (a ScenarioParameters)
    sc.choices(key)                      # the choices of a string parameter (the CLI option's choices)
    sc.fmu_models                        # the FMUs it needs (model names, fmus.build.BLOCKS)
    sc.check_run(params, stop_time_s)    # ParameterError before anything is built or run
    sc.system(params, fmu_dir, stop_time_s=None)  # -> master.SystemSpec (written by run_cosim)
    sc.run_keys(params, kind)            # what every summary carries, also a failed run's
    sc.summarize(params, columns)        # its figures from recorded columns (reference and co-simulation)
    sc.figures(summary)                  # flat {name: number} of its scalar figures (campaigns, compare)
    sc.figure_names(params, stop_time_s) # every name figures() can give such a run (runs.csv header)
    sc.summarize_chunks(params, chunks)  # the same from consecutive chunks of rows (sc.summarize_file: a CSV)
    sc.run_reference(params, out_dir, stop_time_s=None, progress=None, keep_series=True)  # .summary, .series
    sc.plot_run(run_dir, params, columns=None)     # -> written PNG paths
    sc.comparison                        # coopfmu.compare.ScenarioComparison: its table rows and figures

:func:`coopfmu.cosim.run_cosim` co-simulates any registered scenario through this protocol.

Where scenarios come from (README "Adding a scenario"): :data:`SCENARIOS` (this package's); the entry points
of group ``coopfmu.scenarios`` of every installed distribution (``name = "module"`` or ``"module:ATTR"``, the
module's ``SCENARIO`` by default: every process that imports coopfmu sees them, campaign workers too); and
:func:`register_scenario` (this process only). A name is registered once.
"""
from __future__ import annotations

import functools
import importlib
from importlib.metadata import entry_points

from .base import Scenario, ScenarioParameters

__all__ = ["SCENARIOS", "ENTRY_POINT_GROUP", "Scenario", "ScenarioParameters", "UnknownScenarioError",
           "get_scenario", "register_scenario", "scenario_names"]

#: scenario name -> the module whose ``SCENARIO`` implements it (imported on first use)
SCENARIOS: dict[str, str] = {
    "circle": "coopfmu.scenarios.circle",
    "uncertain-length": "coopfmu.scenarios.uncertain_length",
}
#: the entry-point group through which an installed package registers its scenarios
ENTRY_POINT_GROUP = "coopfmu.scenarios"
_REGISTERED: dict[str, str] = {}


class UnknownScenarioError(KeyError):
    """No scenario of that name is registered; the message lists the known ones."""

    def __str__(self) -> str:
        return str(self.args[0])


@functools.lru_cache(maxsize=1)
def _installed() -> dict[str, str]:
    """The ``coopfmu.scenarios`` entry points of the installed distributions (read once per process)."""
    return {ep.name: ep.value for ep in entry_points(group=ENTRY_POINT_GROUP)}


def _registry() -> dict[str, str]:
    """name -> ``"module"`` or ``"module:ATTR"``: this package's, the entry points', the registered ones."""
    names = dict(SCENARIOS)
    for source, found in ((f"entry point of group {ENTRY_POINT_GROUP!r}", _installed()),
                          ("register_scenario", _REGISTERED)):
        for name, target in found.items():
            if name in names and names[name] != target:
                raise ValueError(f"scenario {name!r} ({source}: {target}) is already registered as {names[name]}")
            names[name] = target
    return names


def register_scenario(name: str, target: str) -> None:
    """Register scenario ``name`` for this process: ``target`` is ``"module"`` (its ``SCENARIO``) or
    ``"module:ATTR"``. Campaign workers are other processes: register an installed package's scenarios
    through the ``coopfmu.scenarios`` entry points instead."""
    known = _registry()
    if name in known and known[name] != target:
        raise ValueError(f"scenario {name!r} is already registered as {known[name]}")
    _REGISTERED[name] = target


def scenario_names() -> list[str]:
    """The registered scenario names: this package's first, in registry order."""
    return list(_registry())


def get_scenario(name: str) -> Scenario:
    """The registered scenario ``name`` (e.g. ``"circle"``, ``"uncertain-length"``).

    Raises:
        UnknownScenarioError: naming the known scenarios.
        TypeError: the registered object is not a :class:`Scenario` of that name.
    """
    registry = _registry()
    if name not in registry:
        raise UnknownScenarioError(f"unknown scenario {name!r} (known: {', '.join(registry)})")
    module, _, attr = registry[name].partition(":")
    scenario = getattr(importlib.import_module(module), attr or "SCENARIO")
    if not isinstance(scenario, Scenario) or scenario.name != name:
        raise TypeError(f"{registry[name]} registers scenario {name!r} but is {scenario!r} (expected a "
                        f"coopfmu.scenarios.Scenario whose name is {name!r})")
    return scenario
