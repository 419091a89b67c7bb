"""Names of the circle system's components and signals (see :mod:`foundation.signals`), and each block's
outputs in the order of its FMU's variables."""
from __future__ import annotations

from foundation.signals import Output, column  # noqa: F401  (the circle's columns are spelled as every scenario's)

AXES = ("x", "y", "z")
JOINTS = (1, 2, 3)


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


def _joints(key: str, unit: str, description: str) -> Output:
    return Output.vector(key, joints(key), JOINTS, unit, description)


def _axes(key: str, unit: str, description: str, names: list[str] | None = None) -> Output:
    return Output.vector(key, names or axes(key), AXES, unit, description)


#: the arm's inputs: the amplifier command (held over a step) and the contact force on its tool tip
PLANT_INPUTS = (_joints("u", "V", "amplifier command of joint {}, held over the step"),
                _axes("Fc", "N", "contact force on the tool tip, world {}"))

#: the arm's outputs (plant.arm.ArmPlant.outputs), all state only
PLANT_OUTPUTS = (
    _joints("q", "rad", "encoder reading of joint {}"),
    _joints("qdot_true", "rad/s", "true velocity of joint {} (logging only: no tachometers)"),
    _axes("ee", "m", "tool-tip position, world {}"),
    _axes("ee_v", "m/s", "tool-tip velocity, world {}", [f"ee_v{a}" for a in AXES]),
    _joints("current", "A", "motor current of joint {}"),
    _joints("tau", "N.m", "motor torque at joint {}"),
)

#: the velocity observer's inputs: the encoder reading and the controller's nominal acceleration
OBSERVER_INPUTS = (_joints("q", "rad", "encoder reading of joint {}"),
                   _joints("qrdd", "rad/s2", "nominal acceleration q_r_ddot of joint {}, from the controller"))

#: the velocity observer's outputs (observer.velocity.VelocityObserver.outputs)
OBSERVER_OUTPUTS = (
    _joints("qhat", "rad", "estimated angle of joint {}"),
    _joints("qhatdot", "rad/s", "estimated velocity of joint {}"),
    _joints("qodot", "rad/s", "velocity-like signal q_o_dot of joint {} used by the control law"),
)

#: the controller's inputs: encoder, force sensor and the observer's outputs
CONTROLLER_INPUTS = (_joints("q", "rad", "encoder reading of joint {}"),
                     Output.scalar("lambda", "N", "measured normal force (> 0 squeezing)"),
                     _joints("qhat", "rad", "observer estimate of joint {}"),
                     _joints("qhatdot", "rad/s", "observer velocity estimate of joint {}"),
                     _joints("qodot", "rad/s", "observer signal q_o_dot of joint {}"))

#: the controller's outputs (controller.hybrid.ControllerOutput)
CONTROLLER_OUTPUTS = (
    _joints("u", "V", "amplifier command of joint {} (saturated)"),
    _joints("qrdd", "rad/s2", "nominal acceleration q_r_ddot of joint {}, to the observer"),
    _axes("xd", "m", "desired tool-tip position, world {}"),
    Output.scalar("lambda_d", "N", "desired normal force"),
    Output.scalar("dF", "N.s", "integral of the normal-force error"),
    _joints("tau_cmd", "N.m", "commanded torque of joint {}"),
    _joints("usat", "1", "1 while the command of joint {} is saturated"),
)


def tool_tip_inputs(i: int) -> tuple[Output, Output]:
    """The contact block's inputs from robot ``i``'s tool tip: position and velocity, world frame."""
    return (Output.vector(f"x{i}", [contact_port(i, f"ee_{a}") for a in AXES], AXES, "m",
                          f"tool tip {i} position, world {{}}"),
            Output.vector(f"v{i}", [contact_port(i, f"ee_v{a}") for a in AXES], AXES, "m/s",
                          f"tool tip {i} velocity, world {{}}"))


#: the object/contact block's inputs
CONTACT_INPUTS = (*tool_tip_inputs(1), *tool_tip_inputs(2))


def contact_force_outputs(i: int) -> tuple[Output, ...]:
    """Contact ``i``'s outputs (robot index i = 1, 2): force on its tool tip, sensed normal force, penetration,
    slip flag."""
    return (Output.vector(f"Fc{i}", [contact_port(i, f"Fc_{a}") for a in AXES], AXES, "N",
                          f"contact force on tool tip {i}, world {{}}"),
            Output.scalar(contact_port(i, "lambda"), "N", f"normal force at contact {i} as the force sensor "
                          "reads it (> 0 squeezing)"),
            Output.scalar(contact_port(i, "pen"), "m", f"penetration of tool tip {i} into the face"),
            Output.scalar(contact_port(i, "slip"), "1", f"1 while contact {i} slides (or is lost)"))


#: the object/contact block's outputs (plant.contact.ObjectContact.outputs)
CONTACT_OUTPUTS = (*contact_force_outputs(1), *contact_force_outputs(2),
                   _axes("obj", "m", "object centre, world {}"),
                   _axes("obj_v", "m/s", "object velocity, world {}", [f"obj_v{a}" for a in AXES]))
