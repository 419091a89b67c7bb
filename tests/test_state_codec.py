"""The data-only FMU-state encoding (fmus/state_codec.py): what the blocks hold round-trips to the bit, anything
else is refused when encoded, and bytes that are not such records are refused when decoded, without building
anything but numbers, strings and containers."""
from __future__ import annotations

import pickle
import re
import struct

import numpy as np
import pytest

from fmus import state_codec as codec
from fmus.adapter import state_from_bytes, state_to_bytes


def _states_of_the_blocks() -> dict:
    rng = np.random.default_rng(12345)
    rng.normal(size=3)  # a generator part-way through its stream
    return {"time_s": 0.123, "step_count": 7, "grid_step_s": float("nan"), "start_time_s": -0.0,
            "parameters": {"robot.m2_kg": 1.5, "robot.index": 2, "simulation.force_noise": True, "label": "A255"},
            "inputs": {"u[1]": 0.25}, "inputs_changed": False,
            "block": {"state": np.arange(12.0) / 7.0, "tips_x": np.full((2, 3), 1e-300), "tips_v": np.zeros((2, 3)),
                      "sensors": [{"rng": rng.bit_generator.state, "noise_N": np.float64(0.5)}, None],
                      "effectors": (0.1, 0.2, -0.3, 0.0, 1.0, 2.0, 3.0, 4.0), "flags": np.array([True, False]),
                      "counts": np.arange(3, dtype=np.int64), "big": -(2 ** 127) + 3}}


def test_what_the_blocks_hold_round_trips_to_the_bit():
    state = _states_of_the_blocks()
    back = codec.decode(codec.encode(state))
    assert codec.same_structure(state, back) is None
    assert back["block"]["sensors"][0]["rng"] == state["block"]["sensors"][0]["rng"]  # 128-bit integers exact
    np.testing.assert_array_equal(back["block"]["state"], state["block"]["state"])
    assert back["block"]["state"].tobytes() == state["block"]["state"].tobytes()
    assert back["block"]["flags"].dtype == np.bool_ and back["block"]["counts"].dtype == np.int64
    assert np.isnan(back["grid_step_s"]) and str(back["start_time_s"]) == "-0.0"
    assert back["block"]["effectors"] == state["block"]["effectors"] and back["block"]["big"] == state["block"]["big"]
    # the generator restored from the decoded state draws what the original draws
    a, b = np.random.default_rng(), np.random.default_rng()
    a.bit_generator.state = state["block"]["sensors"][0]["rng"]
    b.bit_generator.state = back["block"]["sensors"][0]["rng"]
    assert a.normal() == b.normal()


@pytest.mark.parametrize("value, where", [
    ({"rng": np.random.default_rng(1)}, "state['rng']: a numpy.random._generator.Generator is not data"),
    ({"f": print}, "state['f']: a builtins.builtin_function_or_method is not data"),
    ([1, {2, 3}], "state[1]: a builtins.set is not data"),
    ({1: "x"}, "state: dict key 1 is not a str (it is a int)"),
    ({"a": np.array(["x"])}, "state['a']: a numpy array of dtype <U1"),
])
def test_anything_else_is_refused_when_encoded(value, where):
    with pytest.raises(codec.StateFormatError, match=re.escape(where)):
        codec.encode(value)


def test_bytes_that_are_not_records_are_refused_when_decoded():
    good = codec.encode(_states_of_the_blocks())
    deep = codec.MAGIC + b"l\x01\x00\x00\x00" * (codec.MAX_DEPTH + 2) + b"N"
    cases = {
        "a pickle": (pickle.dumps({"x": 1}), "not a coopfmu state"),
        "truncated": (good[:-3], "truncated state"),
        "trailing bytes": (good + b"N", "bytes after its end"),
        "a huge count": (codec.MAGIC + b"l" + struct.pack("<I", 2 ** 31), "claims 2147483648 items"),
        "an unknown tag": (codec.MAGIC + b"X", "unknown record tag"),
        "a dict key that is no str": (codec.MAGIC + b"d" + struct.pack("<I", 1) + b"f" + struct.pack("<d", 1.0) + b"N",
                                      "is not a str"),
        "nested too deep": (deep, "nested deeper than"),
        "an unknown dtype": (codec.MAGIC + b"a\x63\x01" + struct.pack("<I", 1), "dtype code 99"),
        "bad UTF-8": (codec.MAGIC + b"s" + struct.pack("<I", 2) + b"\xff\xfe", "not UTF-8"),
    }
    for name, (data, reason) in cases.items():
        with pytest.raises(codec.StateFormatError, match=reason):
            codec.decode(data)


def test_pythonfmus_path_serializes_data_only_and_names_the_fmu():
    """pythonfmu's own binaries (win64) serialize through the slave's _fmu_state_to_bytes: the same records, with the
    FMU and build they belong to; a pickle payload or another FMU's bytes are refused."""
    state = _states_of_the_blocks()
    data = state_to_bytes(state, "CoopfmuPlant 0123abcd")
    assert codec.same_structure(state, state_from_bytes(data, "CoopfmuPlant 0123abcd")) is None
    with pytest.raises(codec.StateFormatError, match="a state of 'CoopfmuPlant 0123abcd', not of this FMU"):
        state_from_bytes(data, "CoopfmuObjectContact 0123abcd")
    with pytest.raises(codec.StateFormatError, match="not a coopfmu state"):
        state_from_bytes(pickle.dumps(state), "CoopfmuPlant 0123abcd")


def test_structure_checks_name_what_differs():
    state = _states_of_the_blocks()
    other = codec.decode(codec.encode(state))
    other["block"]["state"] = np.arange(11.0)
    assert codec.same_structure(state, other) == "state['block']['state']: expected an array float64 (12,), " \
                                                 "got float64 (11,)"
    other = codec.decode(codec.encode(state))
    del other["parameters"]["label"]
    assert "state['parameters']: expected the keys" in codec.same_structure(state, other)
    other = codec.decode(codec.encode(state))
    other["step_count"] = "7"
    assert codec.same_structure(state, other) == "state['step_count']: expected a number, got a str"


def test_a_part_held_only_at_times_may_be_none_on_either_side():
    """A sampled block's clock (None before its first step) and held outputs (None on a sample instant): a state
    saved without them fits an instance that has them, and the reverse; what they hold is still checked."""
    running = {"sample_clock": (0.0, 0.009, 3), "held_outputs": {"u[1]": 1.5}, "step_count": 30}
    fresh = {"sample_clock": None, "held_outputs": None, "step_count": 0}
    assert codec.same_structure(running, codec.decode(codec.encode(fresh))) is None
    assert codec.same_structure(fresh, codec.decode(codec.encode(running))) is None
    forged = dict(running, sample_clock=(0.0, 0.009))
    assert codec.same_structure(running, forged) == "state['sample_clock']: expected a sequence of 3 items, got 2"
