"""Circle task (spec §3.8, §4): quintic path angle, object path, grasp faces, tool-tip and joint references."""
from __future__ import annotations

import math
import re

import numpy as np
import pytest

from closed_form_arm import ClosedFormArm
from conftest import load_circle
from controller.trajectory import CircleTask, quintic_path_angle
from plant.robot import InverseKinematicsError

ROBOTS = ["A465", "A255"]
E_X = np.array([1.0, 0.0, 0.0])


def motion_times(task: CircleTask, count: int) -> np.ndarray:
    return np.linspace(task.start_time_s, task.end_time_s, count)


def test_quintic_boundary_values(task):
    t_i, t_f = task.start_time_s, task.end_time_s
    assert quintic_path_angle(t_i, t_i, t_f) == (0.0, 0.0, 0.0)
    w, wd, wdd = quintic_path_angle(t_f, t_i, t_f)
    assert w == pytest.approx(2 * math.pi, abs=1e-14) and wd == pytest.approx(0.0, abs=1e-14)
    assert wdd == pytest.approx(0.0, abs=1e-13)
    assert quintic_path_angle(t_i - 0.5, t_i, t_f) == (0.0, 0.0, 0.0)
    assert quintic_path_angle(t_f + 0.5, t_i, t_f) == (2 * math.pi, 0.0, 0.0)
    # Symmetric rest-to-rest profile: half the turn at mid-time, peak speed 2 pi * 15/8 / T there.
    w_mid, wd_mid, wdd_mid = quintic_path_angle(0.5 * (t_i + t_f), t_i, t_f)
    assert w_mid == pytest.approx(math.pi) and wdd_mid == pytest.approx(0.0, abs=1e-12)
    assert wd_mid == pytest.approx(2 * math.pi * 15.0 / 8.0 / (t_f - t_i))


def test_quintic_derivatives_match_finite_differences(task):
    t_i, t_f = task.start_time_s, task.end_time_s
    eps = 1e-6
    for t in np.linspace(t_i + 0.01, t_f - 0.01, 37):
        w_p, wd_p, _ = quintic_path_angle(t + eps, t_i, t_f)
        w_m, wd_m, _ = quintic_path_angle(t - eps, t_i, t_f)
        _, wd, wdd = quintic_path_angle(t, t_i, t_f)
        assert wd == pytest.approx((w_p - w_m) / (2 * eps), abs=1e-8)
        assert wdd == pytest.approx((wd_p - wd_m) / (2 * eps), abs=1e-8)


def test_quintic_rejects_empty_motion():
    with pytest.raises(ValueError, match="end after it starts"):
        quintic_path_angle(0.0, 2.0, 2.0)


def test_object_path_is_the_circle_in_the_yz_plane(task, params):
    x_o0 = np.array(params["object"]["centre_initial_m"])
    r_c = params["task"]["circle_radius_m"]
    centre = x_o0 - r_c * np.array([0.0, 1.0, 0.0])
    np.testing.assert_allclose(task.object_reference(0.0).x_o, x_o0, atol=1e-15)
    np.testing.assert_allclose(task.object_reference(task.end_time_s + 1.0).x_o, x_o0, atol=1e-15)
    eps = 1e-6
    for t in np.linspace(0.0, params.run.stop_time_s, 101):
        x, v, a = task.object_reference(t)
        assert x[0] == pytest.approx(x_o0[0], abs=1e-15)
        assert np.linalg.norm(x - centre) == pytest.approx(r_c, abs=1e-15)
        xp, vp, _ = task.object_reference(t + eps)
        xm, vm, _ = task.object_reference(t - eps)
        np.testing.assert_allclose(v, (xp - xm) / (2 * eps), atol=1e-9)
        np.testing.assert_allclose(a, (vp - vm) / (2 * eps), atol=1e-8)


def test_faces_and_constraint(task, params):
    # Spec §1.1/§3.8: A465 holds the -x face (plane x = 0.5000), A255 the +x face (plane x = 0.8110).
    assert task.face_sign("A465") == -1.0 and task.face_sign("A255") == 1.0
    for name, plane_x in (("A465", 0.5000), ("A255", 0.8110)):
        point, normal = task.face(name)
        assert point[0] == pytest.approx(plane_x, abs=1e-12)
        np.testing.assert_allclose(normal, task.face_sign(name) * E_X)
        # phi > 0 outside the object, i.e. on the robot's side of its face.
        assert task.constraint(name, point + 0.01 * normal) == pytest.approx(0.01)
        assert task.constraint(name, point - 0.01 * normal) == pytest.approx(-0.01)
    delta_d = params["task"]["squeeze_force_N"] / params["task"]["controller_stiffness_estimate_N_per_m"]
    assert task.constraint_desired_m == pytest.approx(-delta_d)
    with pytest.raises(KeyError, match="unknown robot"):
        task.face("A999")


def test_tool_tip_paths_stay_on_the_constraint_planes(task, params):
    L_g = params["object"]["grasp_length_m"]
    delta_d = task.penetration_desired_m
    for t in np.linspace(0.0, params.run.stop_time_s, 201):
        x1, v1, a1 = task.tool_tip_path("A465", t)
        x2, v2, a2 = task.tool_tip_path("A255", t)
        for name, x, v, a in (("A465", x1, v1, a1), ("A255", x2, v2, a2)):
            _, n = task.face(name)
            assert task.constraint(name, x) == pytest.approx(task.constraint_desired_m, abs=1e-15)
            assert abs(n @ v) < 1e-15 and abs(n @ a) < 1e-15   # motion tangent to the plane
        np.testing.assert_allclose(x2 - x1, (L_g - 2 * delta_d) * E_X, atol=1e-15)
        np.testing.assert_allclose(v1, v2)
        np.testing.assert_allclose(a1, a2)


@pytest.mark.parametrize("name", ROBOTS)
def test_joint_references_are_consistent_with_kinematics(task, params, name):
    arm = ClosedFormArm(params, name)   # independent of the model the task uses
    eps = 1e-5
    for t in np.concatenate([[0.0, 0.5], motion_times(task, 23), [12.0]]):
        ref = task.robot_reference(name, t)
        np.testing.assert_allclose(arm.fk(ref.q_d), ref.x_d, atol=1e-12)
        np.testing.assert_allclose(arm.jacobian(ref.q_d) @ ref.qd_dot, ref.xd_dot, atol=1e-12)
        xdd = arm.jacobian(ref.q_d) @ ref.qd_ddot + arm.jacobian_dot(ref.q_d, ref.qd_dot) @ ref.qd_dot
        np.testing.assert_allclose(xdd, ref.xd_ddot, atol=1e-12)
        plus, minus = task.robot_reference(name, t + eps), task.robot_reference(name, t - eps)
        np.testing.assert_allclose(ref.qd_dot, (plus.q_d - minus.q_d) / (2 * eps), atol=1e-8)
        np.testing.assert_allclose(ref.qd_ddot, (plus.qd_dot - minus.qd_dot) / (2 * eps), atol=1e-7)


@pytest.mark.parametrize("name, q_ranges_deg, cond_range", [
    ("A465", [(-11.30, 0.0), (75.15, 84.26), (-108.42, -105.09)], (3.153, 3.215)),
    ("A255", [(0.0, 14.02), (82.91, 89.63), (-106.12, -97.33)], (3.067, 3.285)),
])
def test_joint_ranges_along_the_circle_match_spec(task, params, name, q_ranges_deg, cond_range):
    # Spec §1.4 "along the task circle", quoted to 0.01 deg and 1e-3.
    arm = ClosedFormArm(params, name)
    refs = [task.robot_reference(name, t) for t in motion_times(task, 2001)]
    q = np.degrees([r.q_d for r in refs])
    for j, (lo, hi) in enumerate(q_ranges_deg):
        assert q[:, j].min() == pytest.approx(lo, abs=0.01)
        assert q[:, j].max() == pytest.approx(hi, abs=0.01)
    cond = [np.linalg.cond(arm.jacobian(r.q_d)) for r in refs]
    assert min(cond) == pytest.approx(cond_range[0], abs=1.5e-3)
    assert max(cond) == pytest.approx(cond_range[1], abs=1.5e-3)


def every_sample(params) -> np.ndarray:
    h = params.run.sample_time_s
    return np.arange(round(params.run.stop_time_s / h) + 1) * h


def test_default_task_is_reachable(task, params):
    task.check_reachable(every_sample(params))


def test_unreachable_circle_names_robot_and_time(params):
    big = load_circle({"task.circle_radius_m": 1.0})
    task = big.circle_task()
    with pytest.raises(InverseKinematicsError) as info:
        task.check_reachable(every_sample(big))
    message = str(info.value)
    match = re.search(r"robot (\w+): reference at t = ([0-9.]+) s", message)
    assert match, message
    name, t_fail = match.group(1), float(match.group(2))
    assert name in ROBOTS
    # The named time really is unreachable for the named robot, and the path is reachable at t = 0.
    with pytest.raises(InverseKinematicsError, match=rf"robot {name}: reference at t = "):
        task.robot_reference(name, t_fail)
    task.robot_reference(name, 0.0)
    assert t_fail > task.start_time_s


def test_singular_path_is_rejected(task):
    with pytest.raises(InverseKinematicsError, match="singularity"):
        task.check_reachable(times_s=[0.0], max_condition_number=2.0)
