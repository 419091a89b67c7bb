"""The grasp equilibrium the circle task starts from (spec §3.6)."""
from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from .contact import ContactModel, ContactParams
from .robot import RobotModel, RobotParams


def initial_tool_tips(params: Mapping[str, Any]) -> np.ndarray:
    """Tool-tip positions (2, 3) [m, world] at t = 0: each face pressed in by lambda_d / k_n."""
    return ContactModel(ContactParams.from_params(params)).initial_state()[1]


def initial_joint_angles(params: Mapping[str, Any], name: str) -> np.ndarray:
    """Joint angles q(0) [rad] of robot ``name`` holding the object at the grasp equilibrium."""
    index = int(params["robots"][name]["index"])
    return RobotModel(RobotParams.from_params(params, name)).ik(initial_tool_tips(params)[index - 1])
