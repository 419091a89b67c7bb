"""The arm's right-hand side on floats (plant.arm.ArmDynamics, spec §1.3, §2.1) against the model's array path.

The float kernels write Pinocchio's inputs into preallocated buffers and read the tool-tip position through a
view of Pinocchio's Data; these tests evaluate a sequence of different states, so a stale buffer or view would
show, and compare with RobotModel's own calls (other Pinocchio algorithms, numpy matrix products).
"""
from __future__ import annotations

import numpy as np
import pytest

from conftest import load_circle
from foundation.signals import circle as sig
from plant.arm import OUTPUT_KEYS, ArmDynamics, ArmPlant

ROBOTS = ["A465", "A255"]
# Both sides evaluate the same model; only the order of the sums differs (round-off of ~1e-16 m on a ~1 m arm).
ROUND_OFF = 1e-14


def random_states(arm: ArmDynamics, count: int, seed: int) -> list[list[float]]:
    rng = np.random.default_rng(seed)
    p = arm.robot.params
    return [np.concatenate([rng.uniform(p.joint_min_rad, p.joint_max_rad), rng.normal(0.0, 0.5, 3),
                            rng.normal(0.0, 1.0, 3)]).tolist() for _ in range(count)]


@pytest.mark.parametrize("name", ROBOTS)
def test_tool_tip_state_matches_the_model_kinematics(name):
    arm = ArmDynamics.of(load_circle().robot(name).plant)
    for s in random_states(arm, 30, seed=3):
        q, v = np.array(s[0:3]), np.array(s[3:6])
        tip, J = arm.tip_floats(s)
        x_ref, v_ref, J_ref = arm.robot.tip_state(q, v)
        np.testing.assert_allclose(tip[0:3], x_ref, rtol=0, atol=ROUND_OFF)
        np.testing.assert_allclose(tip[3:6], v_ref, rtol=0, atol=ROUND_OFF)
        np.testing.assert_allclose(np.reshape(J, (3, 3)), J_ref, rtol=0, atol=ROUND_OFF)
        np.testing.assert_array_equal(arm.jacobian_floats(s[0:3]), J)


@pytest.mark.parametrize("mode", ["C", "V"])
@pytest.mark.parametrize("name", ROBOTS)
def test_derivative_solves_equation_1_1_with_the_drive_model(name, mode):
    """qddot solves (H + r^2 J_m) qddot + C qdot + g = eta r K_t i + J^T F_c - D qdot - f_c tanh(qdot / v_s)
    (checked with RNEA, an algorithm independent of the ABA the kernel calls), and di/dt is the drive's (§2.1)."""
    arm = ArmDynamics.of(load_circle({"simulation.amp_mode": mode}).robot(name).plant)
    rng = np.random.default_rng(11)
    for s in random_states(arm, 20, seed=4):
        q, v, i = (np.array(s[k:k + 3]) for k in (0, 3, 6))
        held, force = rng.normal(0.0, 2.0, 3).tolist(), rng.normal(0.0, 10.0, 3).tolist()
        J = arm.jacobian_floats(s[0:3])
        d = np.array(arm.derivative_floats(s, held, J, force))
        np.testing.assert_array_equal(d[0:3], v)
        tau = arm.motors.joint_torque(i) + np.reshape(J, (3, 3)).T @ force - arm.robot.friction_torque(v)
        np.testing.assert_allclose(arm.robot.rnea(q, v, d[3:6]), tau, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(d[6:9], arm.motors.current_derivative(i, np.array(held), v), rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("name", ROBOTS)
def test_derivative_computes_the_jacobian_itself_when_given_none(name):
    """The plant's stages pass no Jacobian: the kernel's own must give the same derivative to the bit (the same
    Pinocchio call at the same q), also after a call for another state left its buffers elsewhere."""
    arm = ArmDynamics.of(load_circle().robot(name).plant)
    rng = np.random.default_rng(5)
    states = random_states(arm, 20, seed=6)
    for s, other in zip(states, states[1:] + states[:1]):
        held, force = rng.normal(0.0, 2.0, 3).tolist(), rng.normal(0.0, 10.0, 3).tolist()
        given = arm.derivative_floats(s, held, arm.jacobian_floats(s[0:3]), force)
        arm.tip_floats(other)
        assert arm.derivative_floats(s, held, None, force) == given


@pytest.mark.parametrize("quantized", [False, True])
@pytest.mark.parametrize("name", ROBOTS)
def test_plant_outputs_are_the_state_the_encoder_and_the_tool_tip(name, quantized):
    """ArmPlant.output_row against RobotModel's kinematics, the encoder's array path and tau = eta r K_t i,
    for states a step apart; ``outputs()`` gives the same values keyed."""
    params = load_circle({"simulation.encoder_quantization": quantized}).robot(name).plant
    plant = ArmPlant(params)
    for command in ([0.5, -0.3, 0.2], [-1.0, 0.7, 0.1]):
        plant.command_V, plant.contact_force_N = command, [2.0, -1.0, 0.5]
        plant.step(0.009)
        x = plant.state.copy()
        tip_x, tip_v, _ = plant.dynamics.robot.tip_state(x[0:3], x[3:6])
        row = plant.output_row()
        assert all(type(v) is float for v in row) and len(row) == 3 * len(OUTPUT_KEYS)
        np.testing.assert_array_equal(row[0:3], plant.encoder.read(x[0:3]))
        np.testing.assert_array_equal(row[3:6], x[3:6])
        np.testing.assert_allclose(row[6:9], tip_x, rtol=0, atol=ROUND_OFF)
        np.testing.assert_allclose(row[9:12], tip_v, rtol=0, atol=ROUND_OFF)
        np.testing.assert_array_equal(row[12:15], x[6:9])
        np.testing.assert_array_equal(row[15:18], params.motor.torque_per_amp_N_m_per_A * x[6:9])
        keyed = plant.outputs()
        assert list(keyed) == list(OUTPUT_KEYS)
        assert np.concatenate(list(keyed.values())).tolist() == row
    # the plant FMU hands the row on as its outputs: the layout must be its output table's
    assert [(o.key, len(o.names)) for o in sig.PLANT_OUTPUTS] == [(key, 3) for key in OUTPUT_KEYS]
