"""The grasp equilibrium the circle task starts from (spec §3.6)."""
from __future__ import annotations

import numpy as np

from .contact import ContactModel, ContactParams
from .robot import RobotModel


def initial_tool_tips(contact: ContactParams) -> np.ndarray:
    """Tool-tip positions (2, 3) [m, world] at t = 0: each face pressed in by lambda_d / k_n (row i - 1: the
    tool tip of robot index i)."""
    return ContactModel(contact).initial_state()[1]


def initial_joint_angles(model: RobotModel, contact: ContactParams, index: int) -> np.ndarray:
    """Joint angles q(0) [rad] of the arm ``model`` (robot index ``index``: 1 grasps the -x face) holding the
    object at the grasp equilibrium."""
    return model.ik(initial_tool_tips(contact)[index - 1])
