"""The scenario registry: every scenario is one folder here and one line in :data:`SCENARIOS`.

A scenario is data (its parameter file in ``foundation/data/``) plus one small :class:`Scenario` object
that the code which runs, compares or sweeps scenarios uses without branching on names. Its protocol::

    sc = get_scenario("circle")          # or "uncertain-length"; scenario_names() lists them
    sc.name                              # the one spelling: CLI word, summary["scenario"]
    sc.options                           # CLI option -> parameter key, e.g. {"controller": "controller.variant"}
    params = sc.load_params(["controller=baseline", "cell.stop_time_s=1.008"])   # or a mapping
    sc.fmu_models                        # the FMUs it needs (model names, fmus.build.BLOCKS)
    sc.check_run(params, stop_time_s)    # ParameterError before anything is built or run
    sc.system(params, fmu_dir, stop_time_s=None)  # -> master.SystemSpec (written by run_cosim)
    sc.run_keys(params, kind)            # what every summary carries, also a failed run's
    sc.summarize(params, columns)        # its figures from recorded columns (reference and co-simulation)
    sc.figures(summary)                  # flat {name: number} of its scalar figures (campaigns, compare)
    sc.run_reference(params, out_dir, stop_time_s=None, progress=None)  # .summary, .series; same columns
    sc.plot_run(run_dir, params, columns=None)     # -> written PNG paths
    sc.comparison                        # coopfmu.compare.ScenarioComparison: its table rows and figures

:func:`coopfmu.cosim.run_cosim` co-simulates any registered scenario through this protocol.

Adding a scenario: a folder ``coopfmu/scenarios/<name>/`` whose ``__init__.py`` defines ``SCENARIO``
(a :class:`Scenario` subclass instance), its parameter file ``foundation/data/<file>.toml``, and a line in
:data:`SCENARIOS`.
"""
from __future__ import annotations

import importlib

from .base import Scenario

__all__ = ["SCENARIOS", "Scenario", "UnknownScenarioError", "get_scenario", "scenario_names"]

#: scenario name -> the module whose ``SCENARIO`` implements it (imported on first use)
SCENARIOS: dict[str, str] = {
    "circle": "coopfmu.scenarios.circle",
    "uncertain-length": "coopfmu.scenarios.uncertain_length",
}


class UnknownScenarioError(KeyError):
    """No scenario of that name is registered; the message lists the known ones."""

    def __str__(self) -> str:
        return str(self.args[0])


def scenario_names() -> list[str]:
    """The registered scenario names, in registry order."""
    return list(SCENARIOS)


def get_scenario(name: str) -> Scenario:
    """The registered scenario ``name`` (e.g. ``"circle"``, ``"uncertain-length"``).

    Raises:
        UnknownScenarioError: naming the known scenarios.
    """
    if name not in SCENARIOS:
        raise UnknownScenarioError(f"unknown scenario {name!r} (known: {', '.join(SCENARIOS)})")
    return importlib.import_module(SCENARIOS[name]).SCENARIO
