"""The parameter source (foundation.params, foundation/data/circle.toml): loader validation, overrides, flatten,
and the unit/description conventions the FMUs and docs rely on (fmus.ports)."""
from __future__ import annotations

import math
import re

import numpy as np
import pytest

from foundation.params import ParameterError, flatten, get_by_key, load, scenario_file, set_by_key, validate
from fmus.ports import UNIT_TOKENS, toml_comments, unit_from_key

CIRCLE = scenario_file("circle")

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
    ("robots.A255.I3_kg_m2", [0.002, -0.028, 0.028], ">= 0 kg m^2"),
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
])
def test_out_of_range_values_name_the_key_and_the_range(key, value, expected):
    with pytest.raises(ParameterError) as err:
        load("circle", {key: value})
    message = str(err.value)
    assert key in message and expected in message


def test_task_times_must_be_ordered():
    with pytest.raises(ParameterError, match=r"task.start_time_s = 12.0 must be < task.end_time_s = 11.0"):
        load("circle", {"task.start_time_s": 12.0})


@pytest.mark.parametrize("key, value", [("controller.variant", "fast"), ("controller.tanh_variant", "mul"),
                                        ("controller.coriolis_arg", "qd"), ("simulation.amp_mode", "I")])
def test_bad_choices_are_rejected_with_the_allowed_values(key, value):
    with pytest.raises(ParameterError) as err:
        load("circle", {key: value})
    assert key in str(err.value) and "is not one of" in str(err.value)


def test_validate_checks_a_programmatically_changed_dict():
    params = load("circle")
    params["object"]["mass_kg"] = -1.0
    with pytest.raises(ParameterError, match="object.mass_kg"):
        validate(params)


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
        load("circle", {"object.release_time_s": value})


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


def test_every_leaf_has_a_description():
    descriptions = toml_comments(CIRCLE)
    leaves = flatten(load("circle"))
    missing = {k for k in leaves if not descriptions.get(k, "").strip()}
    assert missing <= KNOWN_MISSING_DESCRIPTIONS, f"parameters without a description: {sorted(missing)}"
    assert set(descriptions) <= set(leaves), "a description belongs to no parameter"


def test_uncertain_length_scenario_loads_and_has_units():
    params = load("uncertain_length")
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
        load("circle", ["cosimulation.feedthrough=later"])


def test_the_parameter_choices_of_the_master_are_the_masters():
    """foundation/ cannot import the master, so it lists the master's algorithm and feedthrough names itself."""
    from foundation import params as P
    from master.algorithm import ALGORITHMS, FEEDTHROUGH

    assert P._CHOICES["cosimulation.algorithm"] == ALGORITHMS
    assert P._CHOICES["cosimulation.feedthrough"] == FEEDTHROUGH
