"""The uncertain-length scenario's parameters: ``foundation/data/uncertain_length.toml`` read once and built
into the typed values of its three blocks (EH_Plant, EH_Object, EH_Ctrl).

Each key feeds one typed field and is checked by that field's range or choices (errors name the file and the
key); a key that feeds nothing is refused. What the file's sections become:

* ``object`` -> :class:`plant.planar_object.PlanarObjectParameters` (``true_length_m`` is its ``length_m``;
  the inertia by ``object.inertia_rule``: a slender rod ``m d^2 / 12`` or ``object.inertia_kg_m2``);
* ``effectors`` -> :class:`plant.velocity_effector.VelocityEffectorParams`, started at the grasp points moved
  inwards by ``F_sq / k_g`` (the springs then carry the squeeze at t0: the run starts grasped, §10 item 4);
* ``controller.gains``, ``controller.projection``, ``task``, ``sensing`` ->
  :class:`controller.adaptive_length.AdaptiveLengthParameters` (``F_sq`` is ``sensing.<mode>.squeeze_force_N``
  of the chosen mode);
* ``simulation``, ``cosimulation`` -> :class:`UncertainLengthRun`, how the system runs.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from controller.adaptive_length import AdaptiveLengthParameters
from foundation import params as P
from foundation.typed import POSITIVE, ParameterReader, Typed, param
from master import ALGORITHMS, FEEDTHROUGH
from plant.planar_object import PlanarObjectParameters, initial_effector_positions_m, slender_rod_inertia_kg_m2
from plant.velocity_effector import VelocityEffectorParams

from ..base import ScenarioParameters, rate_param

#: ``object.inertia_rule``: I_o of a uniform slender rod of the true length, or ``object.inertia_kg_m2``
INERTIA_RULES = ("slender_rod", "explicit")


@dataclass(frozen=True)
class UncertainLengthRun(Typed):
    """How the seed-002 system runs (the scenario's own settings, not a block's)."""

    start_time_s: float = param(0.0, "t0; grid times are t0 + n * sample_time_s")
    sample_time_s: float = param(0.009, "controller sampling and communication step h", POSITIVE)
    stop_time_s: float = param(120.006, "end of a run (a whole number of steps from t0)", POSITIVE)
    feedthrough: str = param("resolve", "resolve: direct feedthrough re-evaluated at each communication point; "
                                        "delay: outputs only after doStep", choices=FEEDTHROUGH)
    rate: str = rate_param()
    algorithm: str = param("jacobi", "the master's algorithm for this system", choices=ALGORITHMS)


@dataclass(frozen=True)
class ObjectInertia(Typed):
    """How the object's inertia is given (``object.inertia_rule``, ``object.inertia_kg_m2``)."""

    inertia_rule: str = param("slender_rod", "slender_rod: I_o = m_o d^2 / 12; explicit: inertia_kg_m2",
                              choices=INERTIA_RULES)
    inertia_kg_m2: float = param(0.0384, "I_o, used with inertia_rule = explicit", POSITIVE)


@dataclass(frozen=True, eq=False)
class UncertainLengthParameters(ScenarioParameters):
    """The scenario's file values (read by key, as a mapping) and the typed values built from them once."""

    run: UncertainLengthRun
    effectors: VelocityEffectorParams
    object: PlanarObjectParameters
    controller: AdaptiveLengthParameters

    @property
    def squeeze_force_N(self) -> float:
        """F_sq of the chosen sensing mode (f^d = -F_sq)."""
        return self.controller.squeeze_force_N


_CONTROLLER_KEYS = {
    "k_p_m_per_N_s": "controller.gains.k_p_m_per_N_s", "k_eps_per_s": "controller.gains.k_eps_per_s",
    "gamma_per_rad_m2": "controller.gains.gamma_per_rad_m2", "sensing_mode": "sensing.mode",
    "force_direction": "sensing.force.direction",
    "projection_min_length_m": "controller.projection.min_length_m",
    "projection_max_length_m": "controller.projection.max_length_m", "sample_time_s": "simulation.sample_time_s"}


def _planar_object(reader: ParameterReader) -> PlanarObjectParameters:
    inertia = reader.take(ObjectInertia, "object")
    given = {}
    if inertia.inertia_rule == "slender_rod":  # from the file's values; PlanarObjectParameters checks them
        given["inertia_kg_m2"] = slender_rod_inertia_kg_m2(reader.value("object.mass_kg"),
                                                           reader.value("object.true_length_m"))
    return reader.take(PlanarObjectParameters, "object", keys={"length_m": "object.true_length_m"}, given=given)


def build_uncertain_length_parameters(values: dict[str, Any], source: str) -> UncertainLengthParameters:
    """The typed values of EH_Plant, EH_Object and EH_Ctrl from the file's values (already overridden).

    Raises:
        foundation.params.ParameterError: naming the file and the key (range, choice, type, a rule such as
            force sensing without a squeeze, a key no block uses).
    """
    reader = ParameterReader(values, source)
    run = reader.take(UncertainLengthRun, "simulation", keys={"feedthrough": "cosimulation.feedthrough",
                                                              "rate": "cosimulation.rate",
                                                              "algorithm": "cosimulation.algorithm"})
    obj = _planar_object(reader)
    mode = reader.checked(AdaptiveLengthParameters, "sensing_mode", "sensing.mode")
    for other in values["sensing"]:
        if isinstance(values["sensing"][other], dict):  # every mode's squeeze is checked, the chosen one used
            reader.checked(AdaptiveLengthParameters, "squeeze_force_N", f"sensing.{other}.squeeze_force_N")
    controller = reader.take(AdaptiveLengthParameters, "task", keys={
        **_CONTROLLER_KEYS, "squeeze_force_N": f"sensing.{mode}.squeeze_force_N"})
    start1, start2 = initial_effector_positions_m(obj, controller.squeeze_force_N)
    effectors = reader.take(VelocityEffectorParams, "effectors", given={"start1_m": start1, "start2_m": start2})
    unread = reader.unread()
    if unread:
        raise P.ParameterError(f"{source}: {', '.join(unread)}: no block of the uncertain-length scenario uses "
                               f"{'these parameters' if len(unread) > 1 else 'this parameter'}")
    return UncertainLengthParameters(file_values=values, source=source, run=run, effectors=effectors, object=obj,
                                     controller=controller)
