"""SI units written in names: a name ends in its unit's tokens, ``per`` separating numerator and denominator.

``d1_m`` -> "m", ``I2_kg_m2`` -> "kg.m2", ``K_R_N_m_s_per_rad`` -> "N.m.s/rad", ``mu_T_per_N_s`` -> "1/(N.s)",
``gear_ratio`` -> "1". Parameter-file keys, typed parameter fields (:mod:`foundation.typed`) and the FMI
variables made from them all carry their unit this way, so the unit is written once, in the name.
"""
from __future__ import annotations

UNIT_TOKENS = {"m", "m2", "s", "s2", "kg", "N", "rad", "A", "V", "ohm", "H"}


def unit_from_key(key: str) -> str:
    """SI unit encoded in the last part of a dotted name (see module docstring)."""
    tokens = key.split(".")[-1].split("[")[0].split("_")
    k = len(tokens) - 1
    tail: list[str] = []
    while k >= 1 and (tokens[k] in UNIT_TOKENS or (tokens[k] == "per" and tail)):
        tail.insert(0, tokens[k])
        k -= 1
    if "per" in tail:
        i = tail.index("per")
        num, den = tail[:i], tail[i + 1:]
    else:
        num, den = tail, []
    if not num and not den:
        return "1"
    top = ".".join(num) if num else "1"
    if not den:
        return top
    bottom = ".".join(den)
    return f"{top}/({bottom})" if len(den) > 1 else f"{top}/{bottom}"


# SI base-unit exponents of each unit token (FMI 2.0 BaseUnit attributes)
_BASE = {"m": {"m": 1}, "m2": {"m": 2}, "s": {"s": 1}, "s2": {"s": 2}, "kg": {"kg": 1},
         "N": {"kg": 1, "m": 1, "s": -2}, "rad": {"rad": 1}, "A": {"A": 1},
         "V": {"kg": 1, "m": 2, "s": -3, "A": -1}, "ohm": {"kg": 1, "m": 2, "s": -3, "A": -2},
         "H": {"kg": 1, "m": 2, "s": -2, "A": -2}}


def base_unit(unit: str) -> dict[str, int]:
    """SI exponents of a unit written as by :func:`unit_from_key` ("N.m.s/rad" -> kg m2 s-1 rad-1)."""
    if unit in ("", "1"):
        return {}
    top, _, bottom = unit.partition("/")
    exponents: dict[str, int] = {}

    def add(tokens: str, sign: int) -> None:
        for token in tokens.strip("()").split("."):
            if token in ("", "1"):
                continue
            if token not in _BASE:
                raise ValueError(f"unit {unit!r}: unknown token {token!r}")
            for base, e in _BASE[token].items():
                exponents[base] = exponents.get(base, 0) + sign * e

    add(top, 1)
    add(bottom, -1)
    return {k: v for k, v in exponents.items() if v}
