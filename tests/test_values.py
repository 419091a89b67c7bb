"""foundation.values: the one text/value/FMI-type family every layer uses."""

import math
import random

import pytest

from foundation.values import (FMI_TYPES, ValueTypeError, coerce, format_value, infer_type, parse_literal,
                               parse_typed)


def test_real_text_round_trips_bit_exactly():
    rng = random.Random(8)
    values = [rng.uniform(-1e6, 1e6) for _ in range(200)] + [5e-324, 1e308, -0.0, 0.1 + 0.2]
    for v in values:
        back = parse_typed(format_value(v, "Real"), "Real")
        assert back == v and math.copysign(1.0, back) == math.copysign(1.0, v)


@pytest.mark.parametrize("value", [True, False, 0, -7, 2**40, "a b", ""])
def test_every_type_round_trips_through_its_text(value):
    t = infer_type(value)
    assert t in FMI_TYPES
    back = parse_typed(format_value(value, t), t)
    assert back == value and type(back) is type(value)


def test_infer_type_puts_bool_before_int():
    assert [infer_type(v) for v in (True, 1, 1.0, "1")] == ["Boolean", "Integer", "Real", "String"]
    with pytest.raises(ValueTypeError, match="robot.q0") as e:
        infer_type([1.0], where="robot.q0")
    assert isinstance(e.value, TypeError) and isinstance(e.value, ValueError)


@pytest.mark.parametrize("text, value", [("TRUE", True), (" false ", False), ("1", True), ("0", False)])
def test_boolean_text(text, value):
    assert parse_typed(text, "Boolean") is value


@pytest.mark.parametrize("text, type_", [("yes", "Boolean"), ("1.5", "Integer"), ("x", "Real"), (None, "Real")])
def test_bad_typed_text_names_where(text, type_):
    with pytest.raises(ValueTypeError) as e:
        parse_typed(text, type_, where="parameter 'k'")
    assert str(e.value).startswith("parameter 'k': ") and e.value.fmi_type == type_


@pytest.mark.parametrize("value, type_, out", [
    (1, "Real", 1.0), (2.0, "Integer", 2), (1, "Boolean", True), (0, "Boolean", False), ("s", "String", "s")])
def test_coerce_converts_without_loss(value, type_, out):
    got = coerce(value, type_)
    assert got == out and type(got) is type(out)


@pytest.mark.parametrize("value, type_, expected", [
    (True, "Real", "a number"), ("1.0", "Real", "a number"), (1.5, "Integer", "an integer"),
    (True, "Integer", "an integer"), (2, "Boolean", "true/false"), (1.0, "Boolean", "true/false"),
    (1, "String", "a string")])
def test_coerce_rejects_lossy_or_foreign_values(value, type_, expected):
    with pytest.raises(ValueTypeError) as e:
        coerce(value, type_, where="g.k")
    assert str(e.value).startswith("g.k: ") and expected in e.value.reason and repr(value) in e.value.reason


def test_coerce_rejects_unknown_types():
    with pytest.raises(ValueTypeError, match="Enumeration cannot be set"):
        coerce(1, "Enumeration")


@pytest.mark.parametrize("text, value", [
    ("1", 1), ("2.5e-3", 2.5e-3), ("true", True), ('"a b"', "a b"), ("[12, 15.5]", [12, 15.5]),
    ("proposed", "proposed"), ("gauss-seidel", "gauss-seidel")])
def test_literal_text_is_toml_and_bare_words_are_strings(text, value):
    got = parse_literal(text)
    assert got == value and type(got) is type(value)


def test_unparseable_literal_names_where():
    with pytest.raises(ValueTypeError, match=r"^--param g.k: cannot parse value '1 2'"):
        parse_literal("1 2", where="--param g.k")
