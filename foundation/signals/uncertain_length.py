"""Names of the uncertain-length (Erhart–Hirche, seed 002) system's components and ports, shared by the
EH_Plant, EH_Object and EH_Ctrl adapters, the SSP system and the in-process reference.

Robots ``i`` = 1, 2; axes ``a`` = x, y of the world frame W (horizontal plane).
"""
from __future__ import annotations

from foundation.signals import Output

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


def _per_robot(key: str, name, unit: str, description: str) -> tuple[Output, ...]:
    """One vector output per robot i: ``name(i, a)`` for the axes a, ``description`` formatted with i."""
    return tuple(Output.vector(f"{key}{i}", [name(i, a) for a in AXES], AXES, unit,
                               description.replace("{i}", str(i))) for i in ROBOTS)


#: EH_Plant's inputs: the reference velocities, held over the step
PLANT_INPUTS = _per_robot("vr", reference_velocity, "m/s", "reference velocity v_{i}^r of end effector {i}, world {}, "
                                                          "held over the step")
#: EH_Object's inputs: the end effectors' positions and the velocities held over the coming step
OBJECT_INPUTS = (*_per_robot("x", position, "m", "position of end effector {i}, world {}"),
                 *_per_robot("v", velocity, "m/s", "velocity of end effector {i}, world {}, held over the coming step"))
#: EH_Ctrl's inputs: the measured forces and, with oracle sensing, the object angle
CTRL_INPUTS = (*_per_robot("f", force, "N", "measured force on end effector {i} from the object, world {}"),
               Output.scalar("eh_phio", "rad", "object angle phi_o (used with sensing_mode = oracle only)"))

#: EH_Plant's outputs (plant.velocity_effector.VelocityEffectors)
PLANT_OUTPUTS = (*_per_robot("x", position, "m", "position of end effector {i}, world {}"),
                 *_per_robot("v", velocity, "m/s", "velocity of end effector {i}, world {} (no lag: the reference "
                                                   "velocity held over the coming step)"))

#: EH_Object's outputs (plant.planar_object.PlanarGraspedObject.outputs)
OBJECT_OUTPUTS = (*_per_robot("f", force, "N", "force on end effector {i} from the object, world {}, as sampled "
                                              "at the communication point (velocity of the step just ended)"),
                  Output.scalar("eh_phio", "rad", "object angle phi_o of the grasp axis (oracle; unwrapped)"),
                  Output.scalar("eh_dist", "m", "distance |x_2 - x_1| between the end effectors"),
                  Output.scalar("eh_fint", "N", "internal force c_o^T (f_2 - f_1) / 2 along the object axis "
                                                "(> 0 compressed)"))

#: EH_Ctrl's outputs (controller.adaptive_length.ControllerOutputs)
CTRL_OUTPUTS = (*_per_robot("vr", reference_velocity, "m/s", "reference velocity v_{i}^r of end effector {i}, "
                                                             "world {}"),
                *(Output.scalar(f"eh_phihat{i}", "rad", f"robot {i}'s estimate phi_hat_{i} of the object angle")
                  for i in ROBOTS),
                *(Output.scalar(f"eh_eps{i}", "rad", f"sensed angular error eps_{i} = wrap(phi_hat_{i} - phi_o)")
                  for i in ROBOTS),
                Output.scalar("eh_delta_hat", "1/m", "estimate delta_hat of delta = 1/d"),
                Output.scalar("eh_dhat", "m", "length estimate d_hat = 1/delta_hat"),
                Output.scalar("eh_psi", "m/s", "psi = n(c_o)^T (v_2^r - v_1^r), closed form of spec 7.3"),
                Output.scalar("eh_fint_model", "N", "internal force f of the rigid model, closed form of spec 7.3 "
                                                    "(> 0 compressed)"),
                Output.scalar("eh_rate_d", "rad/s", "desired rotation rate dphi_o^d/dt (excitation)"))
