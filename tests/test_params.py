"""The parameter source (foundation.params, foundation/data/*.toml) and the typed parameters it feeds
(foundation.typed): overrides, flatten, every key checked by the range or choices of the typed field it feeds,
and the unit/description conventions the FMUs and docs rely on (foundation.units)."""
from __future__ import annotations

import math
import re

import numpy as np
import pytest

from coopfmu.scenarios import get_scenario
from foundation.params import ParameterError, flatten, get_by_key, load, scenario_file
from foundation.typed import describe
from foundation.units import UNIT_TOKENS, unit_from_key

CIRCLE = scenario_file("circle")


def load_circle(overrides=None):
    """The circle scenario's parameters: the file's values, checked through its blocks' typed parameters."""
    return get_scenario("circle").load_params(overrides)

# Numeric leaves that are genuinely dimensionless (unit "1"); any other unit-less number is a naming bug.
DIMENSIONLESS = {"index", "gear_ratio", "gear_efficiency", "encoder_counts_per_motor_rev", "friction_coefficient",
                 "slip_ratio", "model_scale", "force_noise_seed"}

# Parameters allowed to have no description (none: every parameter is described).
KNOWN_MISSING_DESCRIPTIONS: set[str] = set()


def numeric_leaves(params):
    return {k: v for k, v in flatten(params).items()
            if not isinstance(v, (bool, str)) and (not isinstance(v, list) or not isinstance(v[0], (bool, str)))}


# --- unknown keys, types, lengths, ranges, choices ---------------------------------------------------
@pytest.mark.parametrize("key, fragment", [
    ("object.bogus_kg", "unknown parameter 'object.bogus_kg'"),
    ("nosuch.section.key", "no section 'nosuch'"),
    ("robots.A999.d1_m", "no section 'robots.A999'"),
    ("robots.A465.motor", "unknown parameter 'robots.A465.motor'"),      # a section, not a leaf
])
def test_unknown_keys_are_rejected_by_name(key, fragment):
    with pytest.raises(ParameterError) as err:
        load("circle", {key: 1.0})
    assert fragment in str(err.value)
    assert str(CIRCLE) in str(err.value)


@pytest.mark.parametrize("key, value, expected", [
    ("object.mass_kg", "heavy", "expects float"),
    ("object.mass_kg", True, "expects float"),
    ("controller.variant", 1, "expects str"),
    ("simulation.encoder_quantization", 2, "expects bool"),
    ("simulation.encoder_quantization", "yes", "expects bool"),
    ("robots.A465.I2_kg_m2", 0.004, "expects a list of 3 values"),
    ("robots.A465.I2_kg_m2", [0.004, 0.046], "expects a list of 3 values"),
    ("robots.A255.gains.K_R_N_m_s_per_rad", [12.0, 15.0, 10.5, 1.0], "expects a list of 3 values"),
    ("robots.A465.base_position_m", [0.0, "x", 0.0], "robots.A465.base_position_m[1]"),
])
def test_type_changes_and_wrong_lengths_are_rejected(key, value, expected):
    with pytest.raises(ParameterError) as err:
        load("circle", {key: value})
    assert expected in str(err.value) and key in str(err.value)


@pytest.mark.parametrize("key, value, expected", [
    ("object.mass_kg", -0.4, "> 0 kg"),
    ("robots.A465.m2_kg", 0.0, "> 0 kg"),
    ("robots.A255.I3_kg_m2", [0.002, -0.028, 0.028], ">= 0 kg.m2"),
    ("robots.A465.gains.k_d_per_s", 0.0, "> 0"),
    ("robots.A255.gains.K_R_N_m_s_per_rad", [12.0, -15.0, 10.5], "> 0"),
    ("robots.A465.gains.K_T_N", -1.0, ">= 0 N"),
    ("simulation.internal_step_s", 0.0, "> 0 s"),
    ("cell.sample_time_s", -0.009, "> 0 s"),
    ("object.friction_coefficient", -0.1, ">= 0"),
    ("object.normal_stiffness_N_per_m", -2e4, ">= 0"),
    ("task.circle_radius_m", 0.0, "> 0 m"),
    ("robots.A465.motor.gear_ratio", 0.0, "> 0"),
    ("robots.A255.motor.current_loop_time_constant_s", -1e-3, "> 0 s"),
    ("task.controller_stiffness_estimate_N_per_m", 0.0, "> 0 N/m"),
    ("cell.stop_time_s", float("inf"), "not finite"),
    ("object.mass_kg", float("nan"), "not finite"),
    ("robots.A465.coulomb_smoothing_rad_per_s", 0.0, "> 0 rad/s"),   # v_s divides: tanh(qdot / v_s)
    ("object.slip_ratio", 1.5, "(0, 1]"),
    ("simulation.force_noise_seed", -1, ">= 0"),
])
def test_out_of_range_values_name_the_key_and_the_range(key, value, expected):
    with pytest.raises(ParameterError) as err:
        load_circle({key: value})
    message = str(err.value)
    assert key in message and expected in message and str(CIRCLE) in message


@pytest.mark.parametrize("key", ["robots.A465.motor.gear_efficiency", "robots.A255.motor.gear_efficiency"])
@pytest.mark.parametrize("value, accepted", [(50.0, False), (1.0001, False), (0.0, False), (-0.5, False),
                                             (1.0, True), (0.85, True)])
def test_an_efficiency_is_in_the_half_open_unit_interval(key, value, accepted):
    """Issue 17: ``--set ...gear_efficiency=50`` was accepted (the only rule was > 0); an efficiency is in (0, 1]."""
    if accepted:
        robot = key.split(".")[1]
        assert load_circle({key: value}).robot(robot).plant.motor.gear_efficiency == value
        return
    with pytest.raises(ParameterError) as err:
        load_circle({key: value})
    assert f"{key} = {value!r} is out of range (expected (0, 1])" in str(err.value)


def test_the_cli_refuses_an_efficiency_of_50_naming_the_key(tmp_path, capsys):
    from coopfmu.cli import main

    assert main(["reference", "circle", "--out", str(tmp_path / "r"), "--stop-time", "0.009",
                 "--set", "robots.A465.motor.gear_efficiency=50"]) == 2
    err = capsys.readouterr().err
    assert "robots.A465.motor.gear_efficiency = 50.0 is out of range (expected (0, 1])" in err
    assert not (tmp_path / "r").exists()


def test_task_times_must_be_ordered():
    with pytest.raises(ParameterError, match=r"task.start_time_s = 12.0 must be < task.end_time_s = 11.0"):
        load_circle({"task.start_time_s": 12.0})


def test_joint_limits_must_be_ordered():
    with pytest.raises(ParameterError, match=r"robots.A255.joint_min_rad\[3\] = 0.5 must be < "
                                             r"robots.A255.joint_max_rad\[3\] = 0.349"):
        load_circle({"robots.A255.joint_min_rad": [-3.0, 0.0, 0.5]})


@pytest.mark.parametrize("key, value", [("controller.variant", "fast"), ("controller.tanh_variant", "mul"),
                                        ("controller.coriolis_arg", "qd"), ("simulation.amp_mode", "I"),
                                        ("cosimulation.mechanics", "fused"), ("cosimulation.algorithm", "newton")])
def test_bad_choices_are_rejected_with_the_allowed_values(key, value):
    with pytest.raises(ParameterError) as err:
        load_circle({key: value})
    assert key in str(err.value) and "is not one of" in str(err.value)


def test_typed_values_are_checked_from_a_programmatically_changed_dict():
    values = load("circle")
    values["object"]["mass_kg"] = -1.0
    with pytest.raises(ParameterError, match=r"object.mass_kg = -1.0 is out of range"):
        get_scenario("circle").build_parameters(values, "changed in code")


def test_a_key_that_no_block_uses_is_refused(tmp_path):
    """Every key feeds a typed field: a key nothing reads would be set (or swept) without any effect."""
    text = CIRCLE.read_text(encoding="utf-8").replace("[object]\n", "[object]\ncolour_index = 3\n", 1)
    path = tmp_path / "circle.toml"
    path.write_text(text, encoding="utf-8")
    values = load(path=path)
    with pytest.raises(ParameterError, match=r"object.colour_index: no block of the circle task uses this parameter"):
        get_scenario("circle").build_parameters(values, str(path))


def test_unknown_scenario_lists_the_known_ones():
    with pytest.raises(ParameterError, match=r"unknown scenario 'nope'.*circle"):
        load("nope")


@pytest.mark.parametrize("text", ["object.mass_kg", "object.mass_kg=[1,", "object.mass_kg=1 2"])
def test_malformed_string_overrides_are_rejected(text):
    with pytest.raises(ParameterError):
        load("circle", [text])


@pytest.mark.parametrize("key", ["robots.A465.index", "simulation.force_noise_seed",
                                 "robots.A465.sensors.encoder_counts_per_motor_rev"])
def test_integer_leaves_reject_non_integer_values(key):
    with pytest.raises(ParameterError):
        load("circle", {key: 1.5})


@pytest.mark.parametrize("value", [0.0, -0.002])
def test_release_time_must_be_positive(value):
    with pytest.raises(ParameterError, match="object.release_time_s"):
        load_circle({"object.release_time_s": value})


# --- overrides keep types ---------------------------------------------------------------------------
def test_overrides_keep_types():
    params = load("circle", ["object.mass_kg=1", "controller.variant=baseline", "simulation.force_noise=true",
                             "robots.A465.gains.K_R_N_m_s_per_rad=[12, 15, 10]", "simulation.encoder_quantization=1",
                             "robots.A465.sensors.encoder_counts_per_motor_rev=2000"])
    assert params["object"]["mass_kg"] == 1.0 and type(params["object"]["mass_kg"]) is float
    assert params["controller"]["variant"] == "baseline"
    assert params["simulation"]["force_noise"] is True
    assert params["simulation"]["encoder_quantization"] is True
    K_R = params["robots"]["A465"]["gains"]["K_R_N_m_s_per_rad"]
    assert K_R == [12.0, 15.0, 10.0] and all(type(v) is float for v in K_R)
    assert type(params["robots"]["A465"]["sensors"]["encoder_counts_per_motor_rev"]) is int
    # every other leaf is untouched and of the file's type
    default = load("circle")
    for key, value in flatten(default).items():
        assert type(get_by_key(params, key)) is type(value), key


def test_load_returns_a_fresh_dict_every_time():
    a = load("circle")
    a["object"]["mass_kg"] = 99.0
    a["robots"]["A465"]["I2_kg_m2"][0] = 99.0
    b = load("circle")
    assert b["object"]["mass_kg"] == 0.4 and b["robots"]["A465"]["I2_kg_m2"][0] == 0.004


def test_set_by_key_rejects_new_keys_in_code_too():
    from foundation.params import set_by_key
    params = load("circle")
    with pytest.raises(ParameterError, match="unknown parameter 'object.color'"):
        set_by_key(params, "object.color", "white")


# --- flatten ----------------------------------------------------------------------------------------
def test_flatten_is_the_set_of_leaves():
    params = load("circle")
    flat = flatten(params)
    assert all("." in k for k in flat)
    assert all(not isinstance(v, dict) for v in flat.values())
    for key, value in flat.items():
        assert get_by_key(params, key) == value
    # rebuilding the nested dict from the flat view gives the original back
    nested: dict = {}
    for key, value in flat.items():
        node = nested
        *sections, leaf = key.split(".")
        for s in sections:
            node = node.setdefault(s, {})
        node[leaf] = value
    assert nested == params
    # and flatten sees overrides
    assert flatten(load("circle", {"object.mass_kg": 0.5}))["object.mass_kg"] == 0.5


# --- units and descriptions (the FMU variables are generated from them) ------------------------------
# SI base dimensions (kg, m, s, A, rad) of each unit token; rad is kept apart so that it can be checked.
_DIMS = {"kg": (1, 0, 0, 0, 0), "m": (0, 1, 0, 0, 0), "m2": (0, 2, 0, 0, 0), "s": (0, 0, 1, 0, 0),
         "s2": (0, 0, 2, 0, 0), "A": (0, 0, 0, 1, 0), "rad": (0, 0, 0, 0, 1), "N": (1, 1, -2, 0, 0),
         "V": (1, 2, -3, -1, 0), "ohm": (1, 2, -3, -2, 0), "H": (1, 2, -2, -2, 0)}
_UNIT_SYNTAX = re.compile(r"^(1|T(\.T)*)(/(T|\(T(\.T)+\)))?$".replace("T", "(?:" + "|".join(sorted(UNIT_TOKENS)) + ")"))


def dimension(unit: str) -> np.ndarray:
    """Exponents of (kg, m, s, A, rad) of a unit string produced by unit_from_key."""
    top, _, bottom = unit.partition("/")
    dims = np.zeros(5)
    for sign, part in ((1, top), (-1, bottom.strip("()"))):
        for token in filter(None, part.split(".")):
            if token != "1":
                dims += sign * np.array(_DIMS[token])
    return dims


def test_every_numeric_leaf_has_a_valid_si_unit():
    assert set(_DIMS) == set(UNIT_TOKENS)
    leaves = numeric_leaves(load("circle"))
    assert len(leaves) > 80
    for key in leaves:
        unit = unit_from_key(key)
        assert _UNIT_SYNTAX.match(unit), f"{key}: unit {unit!r} is not a combination of SI tokens"
        if unit == "1":
            assert key.split(".")[-1] in DIMENSIONLESS, f"{key}: a physical quantity without a unit suffix"


def test_units_are_dimensionally_consistent_with_the_model():
    """The unit suffixes make the model's equations dimensionally consistent (spec §2, §3, §5)."""
    u = {k.split(".")[-1]: dimension(unit_from_key(k)) for k in numeric_leaves(load("circle"))}
    torque, force = dimension("N.m"), dimension("N")
    no_rad = np.array([1, 1, 1, 1, 0])
    # K_t i is a torque; K_b (r qdot) a voltage; K_t = K_b in SI (rad dimensionless)
    np.testing.assert_array_equal(u["torque_constant_N_m_per_A"] + dimension("A"), torque)
    np.testing.assert_array_equal(u["back_emf_V_s_per_rad"] + dimension("rad/s"), dimension("V"))
    np.testing.assert_array_equal(u["torque_constant_N_m_per_A"] * no_rad, u["back_emf_V_s_per_rad"] * no_rad)
    # L_a / R_a and tau_c are times; K_amp u is a current
    np.testing.assert_array_equal(u["armature_inductance_H"] - u["armature_resistance_ohm"], dimension("s"))
    np.testing.assert_array_equal(u["amp_gain_A_per_V"] + u["command_max_V"], dimension("A"))
    # rigid body: I qdd, b qdot, f_c are torques (qdd in rad/s^2 and a torque per rad of motion)
    np.testing.assert_array_equal(u["I1z_kg_m2"] + dimension("rad/s2"), torque + dimension("rad"))
    np.testing.assert_array_equal(u["viscous_N_m_s_per_rad"] + dimension("rad/s"), torque)
    np.testing.assert_array_equal(u["coulomb_N_m"], torque)
    np.testing.assert_array_equal(u["coulomb_smoothing_rad_per_s"], dimension("rad/s"))
    np.testing.assert_array_equal(u["mass_kg"] + u["gravity_m_per_s2"], force)
    # contact: k delta and b deltadot are forces; sqrt(k / m) is a rate; mu lambda a force
    np.testing.assert_array_equal(u["normal_stiffness_N_per_m"] + dimension("m"), force)
    np.testing.assert_array_equal(u["normal_damping_N_s_per_m"] + dimension("m/s"), force)
    np.testing.assert_array_equal(u["normal_stiffness_N_per_m"] - u["mass_kg"], dimension("1/s2"))
    np.testing.assert_array_equal(u["friction_coefficient"] + u["squeeze_force_N"], force)
    # controller (5.1)-(5.7): beta dp and xi dF are constraint velocities (m/s); k_F dF and K_T are forces;
    # mu_T dF is a pure number; K_R s_o is a torque; Lambda (q - q_d) and k_d Lambda_z z are rates
    dF = dimension("N.s")
    np.testing.assert_array_equal(u["beta_per_s"] + dimension("m"), dimension("m/s"))
    np.testing.assert_array_equal(u["xi_m_per_N_s2"] + dF, dimension("m/s"))
    np.testing.assert_array_equal(u["k_F_per_s"] + dF, force)
    np.testing.assert_array_equal(u["K_T_N"], force)
    np.testing.assert_array_equal(u["mu_T_per_N_s"] + dF, np.zeros(5))
    np.testing.assert_array_equal(u["K_R_N_m_s_per_rad"] + dimension("rad/s"), torque)
    np.testing.assert_array_equal(u["Lambda_per_s"] + dimension("rad"), dimension("rad/s"))
    np.testing.assert_array_equal(u["k_d_per_s"] + u["Lambda_z_per_s"] + dimension("rad"), dimension("rad/s2"))
    np.testing.assert_array_equal(u["squeeze_force_N"] - u["controller_stiffness_estimate_N_per_m"], dimension("m"))


def _block_classes():
    """Every block's typed parameters and the scenarios' own settings (foundation.typed)."""
    from controller.adaptive_length import AdaptiveLengthParameters
    from controller.hybrid import HybridControllerParams
    from coopfmu.scenarios.circle.parameters import CircleRun
    from coopfmu.scenarios.uncertain_length.parameters import ObjectInertia, UncertainLengthRun
    from observer.velocity import ObserverParams
    from plant.arm import ArmPlantParams
    from plant.contact import ObjectContactParams
    from plant.planar_object import PlanarObjectParameters
    from plant.velocity_effector import VelocityEffectorParams
    return (ArmPlantParams, ObjectContactParams, ObserverParams, HybridControllerParams, AdaptiveLengthParameters,
            PlanarObjectParameters, VelocityEffectorParams, CircleRun, UncertainLengthRun, ObjectInertia)


@pytest.mark.parametrize("cls", _block_classes(), ids=lambda c: c.__name__)
def test_every_typed_field_has_a_description_a_unit_and_its_default_within_its_range(cls):
    for info in describe(cls):
        assert info.description.strip(), f"{cls.__name__}.{info.path} has no description"
        if info.kind == "Real":
            assert _UNIT_SYNTAX.match(info.unit), f"{cls.__name__}.{info.path}: unit {info.unit!r}"
            if info.unit == "1":
                assert info.path.split(".")[-1] in DIMENSIONLESS, f"{info.path}: no unit suffix"
        for v in (info.default if info.size else (info.default,)):
            if info.range is not None:
                assert info.range.contains(v), f"{cls.__name__}.{info.path} default {v} outside {info.range}"
            if info.choices is not None:
                assert v in info.choices


def test_the_ranges_are_data():
    """What a model description's min/max is made from: field -> (min, max), unit, description."""
    from plant.motor import MotorParams
    efficiency = {i.path: i for i in describe(MotorParams)}["gear_efficiency"]
    assert (efficiency.minimum, efficiency.maximum, efficiency.unit) == (0.0, 1.0, "1")
    assert efficiency.range.low_open and not efficiency.range.high_open and str(efficiency.range) == "(0, 1]"


def test_uncertain_length_scenario_loads_and_has_units():
    params = get_scenario("uncertain-length").load_params().file_values
    for key in numeric_leaves(params):
        assert _UNIT_SYNTAX.match(unit_from_key(key)), key
    assert math.isfinite(sum(float(np.sum(v)) for v in numeric_leaves(params).values()))


def test_robust_gain_set_is_nominal_with_damping_gain_divided_by_three():
    """Spec §5.6: G-robust = G-nominal with K_R / 3, every other parameter unchanged."""
    nominal, robust = load("circle"), load("circle", ["controller.gains=robust"])
    changed = {k for k, v in flatten(nominal).items() if get_by_key(robust, k) != v}
    assert changed == {"controller.gains", "robots.A465.gains.K_R_N_m_s_per_rad",
                       "robots.A255.gains.K_R_N_m_s_per_rad"}
    for robot in ("A465", "A255"):
        K_nominal = nominal["robots"][robot]["gains"]["K_R_N_m_s_per_rad"]
        K_robust = robust["robots"][robot]["gains"]["K_R_N_m_s_per_rad"]
        assert K_robust == pytest.approx([k / 3 for k in K_nominal], rel=1e-12)


def test_gain_set_choice_and_explicit_override():
    params = load("circle", ["controller.gains=robust", "robots.A465.gains.K_R_N_m_s_per_rad=[1, 2, 3]"])
    assert params["robots"]["A465"]["gains"]["K_R_N_m_s_per_rad"] == [1.0, 2.0, 3.0]  # the explicit value wins
    assert params["robots"]["A255"]["gains"]["K_R_N_m_s_per_rad"] == [4.0, 5.0, 3.5]
    with pytest.raises(ParameterError, match=r"controller.gains = 'fast' is not one of \['nominal', 'robust'\]"):
        load("circle", ["controller.gains=fast"])
    with pytest.raises(ParameterError, match=r"cosimulation.feedthrough = 'later' is not one of"):
        load_circle(["cosimulation.feedthrough=later"])


@pytest.mark.parametrize("scenario", ["circle", "uncertain-length"])
def test_the_parameter_choices_of_the_master_are_the_masters(scenario):
    """The scenarios' algorithm and feedthrough choices are the master's own lists, not copies."""
    from master import ALGORITHMS, FEEDTHROUGH

    sc = get_scenario(scenario)
    assert sc.choices("cosimulation.feedthrough") is FEEDTHROUGH
    with pytest.raises(ParameterError, match="cosimulation.algorithm = 'newton' is not one of"):
        sc.load_params({"cosimulation.algorithm": "newton"})
    assert all(sc.load_params({"cosimulation.algorithm": a}).run.algorithm == a for a in ALGORITHMS)
