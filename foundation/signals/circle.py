"""Names of the circle system's components and signals (see :mod:`foundation.signals`)."""
from __future__ import annotations

from foundation.signals import column  # noqa: F401  (the circle's columns are spelled as every scenario's)

AXES = ("x", "y", "z")


def plant_component(robot: str) -> str:
    return f"plant_{robot}"


def observer_component(robot: str) -> str:
    return f"observer_{robot}"


def controller_component(robot: str) -> str:
    return f"controller_{robot}"


CONTACT_COMPONENT = "contact"


def joint(name: str, j: int) -> str:
    """Structured FMI name of joint ``j`` (0-based) of a vector signal: ``q[1]``."""
    return f"{name}[{j + 1}]"


def joints(name: str) -> list[str]:
    return [joint(name, j) for j in range(3)]


def axes(name: str) -> list[str]:
    """Cartesian components in the world frame: ``ee_x``, ``ee_y``, ``ee_z``."""
    return [f"{name}_{a}" for a in AXES]


def contact_port(robot_index: int, name: str) -> str:
    """Port of the contact block for robot 1 (A465) or 2 (A255): ``r1_lambda``, ``r2_Fc_x``."""
    return f"r{robot_index}_{name}"
