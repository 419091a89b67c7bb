"""foundation.typed on its own: normalization and checks of typed fields, their errors, the readers."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import pytest

from foundation.params import ParameterError
from foundation.typed import (NON_NEGATIVE, POSITIVE, FieldError, ParameterReader, Range, Typed, choices_of,
                              describe, group, param, rebuild)


@dataclass(frozen=True)
class Inner(Typed):
    gain_per_s: float = param(2.0, "a gain", POSITIVE)
    weights_kg: tuple[float, float] = param((1.0, 2.0), "two masses", NON_NEGATIVE)


@dataclass(frozen=True)
class Outer(Typed):
    inner: Inner = group(Inner(), "the inner part")
    count: int = param(3, "how many", POSITIVE)
    mode: str = param("a", "which mode", choices=("a", "b"))
    flag: bool = param(False, "a switch")
    ratio: float = param(0.5, "a fraction", Range(0.0, 1.0, low_open=True))
    start_s: float = param(0.0, "start")
    end_s: float = param(1.0, "end")

    def check_consistency(self) -> None:
        if not self.start_s < self.end_s:
            raise FieldError("start_s", self.start_s, "must be <", ("end_s",))


def test_values_take_the_type_of_their_default():
    value = Outer(count=4.0, ratio=1, inner=Inner(gain_per_s=3, weights_kg=[0, 5]))
    assert type(value.count) is int and type(value.ratio) is float and value.ratio == 1.0
    assert value.inner.weights_kg == (0.0, 5.0) and type(value.inner.gain_per_s) is float


@pytest.mark.parametrize("changes, message", [
    ({"count": 2.5}, "count = 2.5 is not an integer"),
    ({"count": True}, "count = True is not a number (expected int)"),
    ({"flag": 1}, "flag = 1 is not true or false"),
    ({"mode": "c"}, "mode = 'c' is not one of ('a', 'b')"),
    ({"ratio": 0.0}, "ratio = 0.0 is out of range (expected (0, 1])"),
    ({"ratio": float("nan")}, "ratio = nan is not finite"),
    ({"start_s": 2.0}, "start_s = 2.0 must be < end_s"),
])
def test_a_bad_value_names_its_field_and_what_it_must_be(changes, message):
    with pytest.raises(FieldError) as err:
        dataclasses.replace(Outer(), **changes)
    assert str(err.value) == message


@pytest.mark.parametrize("weights, message", [((1.0,), "is not a vector of 2 values"),
                                              ((1.0, -1.0), "is out of range (expected >= 0 kg)"),
                                              ((1.0, "x"), "weights_kg[2] = 'x' is not a number")])
def test_vectors_are_checked_per_element(weights, message):
    with pytest.raises(FieldError, match=message.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")):
        Inner(weights_kg=weights)


def test_a_default_outside_its_choices_is_a_declaration_error():
    with pytest.raises(ValueError, match="not one of its choices"):
        param("c", "x", choices=("a", "b"))


def test_describe_and_rebuild_by_dotted_path():
    paths = [info.path for info in describe(Outer)]
    assert paths[:2] == ["inner.gain_per_s", "inner.weights_kg"] and "mode" in paths
    info = {i.path: i for i in describe(Outer)}
    assert (info["inner.weights_kg"].size, info["inner.weights_kg"].unit, info["count"].kind) == (2, "kg", "Integer")
    assert choices_of(Outer, "mode") == ("a", "b") and choices_of(Outer, "count") is None
    rebuilt = rebuild(Outer(), {"inner.gain_per_s": 5.0, "mode": "b"})
    assert rebuilt.inner.gain_per_s == 5.0 and rebuilt.mode == "b" and rebuilt.count == 3
    with pytest.raises(FieldError, match=r"^inner\.gain_per_s = -1\.0 is out of range"):
        rebuild(Outer(), {"inner.gain_per_s": -1.0})


def test_the_reader_names_the_file_key_of_each_field():
    values = {"part": {"gain_per_s": 2.0, "weights_kg": [1.0, 2.0]}, "other": {"n": 0}}
    reader = ParameterReader(values, "x.toml")
    with pytest.raises(ParameterError, match=r"^x\.toml: other\.n = 0 is out of range \(expected > 0\)$"):
        reader.take(Outer, None, keys={"count": "other.n"}, given={"inner": Inner(), "mode": "a", "flag": False,
                                                                   "ratio": 0.5, "start_s": 0.0, "end_s": 1.0})
    assert reader.take(Inner, "part") == Inner()
    assert reader.unread() == []
    with pytest.raises(ParameterError, match=r"x\.toml: missing parameter 'part\.absent'"):
        reader.value("part.absent")
