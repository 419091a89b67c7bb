"""Names of the uncertain-length (Erhart–Hirche, seed 002) system's components and ports, shared by the
EH_Plant, EH_Object and EH_Ctrl adapters, the SSP system and the in-process reference.

Robots ``i`` = 1, 2; axes ``a`` = x, y of the world frame W (horizontal plane).
"""
from __future__ import annotations

PLANT, OBJECT, CTRL = "eh_plant", "eh_object", "eh_ctrl"
AXES = ("x", "y")
ROBOTS = (1, 2)


def position(i: int, a: str) -> str:
    """End-effector position [m] (EH_Plant output, EH_Object input)."""
    return f"eh_x{i}_{a}"


def velocity(i: int, a: str) -> str:
    """End-effector velocity [m/s] (EH_Plant output, EH_Object input)."""
    return f"eh_v{i}_{a}"


def force(i: int, a: str) -> str:
    """Force on end effector ``i`` [N] (EH_Object output, EH_Ctrl input)."""
    return f"eh_f{i}_{a}"


def reference_velocity(i: int, a: str) -> str:
    """Reference velocity [m/s] (EH_Ctrl output, EH_Plant input)."""
    return f"eh_vr{i}_{a}"


def position_start(i: int, a: str) -> str:
    """EH_Plant parameter: initial end-effector position [m]."""
    return f"eh_x{i}_start_{a}"
