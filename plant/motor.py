"""DC motor, amplifier and gear of one joint set (spec §2), vectorized over the three joints.

Mode C (current amplifier, default): i_ref = sat(K_amp u, ±i_max), tau_c di/dt = i_ref - i; back-EMF is
absorbed by the current loop. Mode V (voltage amplifier): v_a = sat(K_v u, ±V_bus),
L_a di/dt = v_a - R_a i - K_b r qdot. In both modes the joint torque is tau = eta r K_t i and the command
is first clipped to ±u_max (the board's analog range).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from foundation.typed import NON_NEGATIVE, POSITIVE, Range, Typed, param


#: amplifier modes: "C" current amplifier (default), "V" voltage amplifier
AMP_MODES = ("C", "V")


def amp_mode_param() -> str:
    """The one declaration of the amplifier mode, a field of every block that drives or inverts the motors."""
    return param("C", "amplifier mode: C current amplifier, V voltage amplifier", choices=AMP_MODES)


@dataclass(frozen=True)
class MotorParams(Typed):
    """Motor, amplifier and gear constants of one robot (identical for its three joints); defaults: the A465's."""

    gear_ratio: float = param(100.0, "gear ratio r", POSITIVE)
    torque_constant_N_m_per_A: float = param(0.0775, "motor torque constant K_t", POSITIVE)
    back_emf_V_s_per_rad: float = param(0.0775, "back-EMF constant K_b", NON_NEGATIVE)
    armature_resistance_ohm: float = param(1.2, "armature resistance R_a", POSITIVE)
    armature_inductance_H: float = param(0.0025, "armature inductance L_a", POSITIVE)
    rotor_inertia_kg_m2: float = param(3.3e-5, "rotor inertia J_m (adds r^2 J_m at the joint)", NON_NEGATIVE)
    gear_efficiency: float = param(1.0, "gear efficiency eta (joint torque eta r K_t i)", Range(0.0, 1.0, low_open=True))
    amp_gain_A_per_V: float = param(1.0, "current-amplifier gain K_amp (mode C)", POSITIVE)
    current_max_A: float = param(10.0, "amplifier current limit i_max", POSITIVE)
    current_loop_time_constant_s: float = param(0.001, "inner current-loop time constant tau_c (mode C)", POSITIVE)
    voltage_gain_V_per_V: float = param(2.4, "voltage-amplifier gain K_v (mode V)", POSITIVE)
    bus_voltage_V: float = param(24.0, "voltage-amplifier saturation V_bus (mode V)", POSITIVE)
    command_max_V: float = param(10.0, "analog command range u_max of the motion board", POSITIVE)

    @property
    def torque_per_amp_N_m_per_A(self) -> float:
        """Joint torque per motor ampere, eta r K_t."""
        return self.gear_efficiency * self.gear_ratio * self.torque_constant_N_m_per_A


def _saturated(values, limit: float) -> list:
    """``values`` (floats) clipped to [-limit, limit], as np.clip does it (NaN passes through)."""
    return [-limit if x < -limit else (limit if x > limit else x) for x in values]


class Motors:
    """The three joint drives of one robot. State: motor currents i [A] (3,)."""

    def __init__(self, params: MotorParams, mode: str = "C"):
        if mode not in AMP_MODES:
            raise ValueError(f"amplifier mode must be one of {AMP_MODES}, got {mode!r}")
        self.p = params
        self.mode = mode
        self._kt_joint = params.torque_per_amp_N_m_per_A

    def clip_command(self, u_V: np.ndarray) -> np.ndarray:
        """Hard saturation of the analog command to ±u_max [V], (3,)."""
        return np.array(self.clip_command_floats(np.asarray(u_V, float).tolist()))

    def current_reference(self, u_V: np.ndarray) -> np.ndarray:
        """Mode C: i_ref = sat(K_amp u) [A], (3,)."""
        return np.array(self.current_reference_floats(np.asarray(u_V, float).tolist()))

    def armature_voltage(self, u_V: np.ndarray) -> np.ndarray:
        """Mode V: v_a = sat(K_v u, ±V_bus) [V], (3,)."""
        return np.array(self.armature_voltage_floats(np.asarray(u_V, float).tolist()))

    # On Python floats: the plants call these once per step, where numpy's per-call overhead is the cost.
    def clip_command_floats(self, u_V: list) -> list:
        """:meth:`clip_command` on 3 floats."""
        return _saturated(u_V, self.p.command_max_V)

    def current_reference_floats(self, u_V: list) -> list:
        """:meth:`current_reference` on 3 floats."""
        gain = self.p.amp_gain_A_per_V
        return _saturated([gain * u for u in self.clip_command_floats(u_V)], self.p.current_max_A)

    def armature_voltage_floats(self, u_V: list) -> list:
        """:meth:`armature_voltage` on 3 floats."""
        gain = self.p.voltage_gain_V_per_V
        return _saturated([gain * u for u in self.clip_command_floats(u_V)], self.p.bus_voltage_V)

    def joint_torque(self, current_A: np.ndarray) -> np.ndarray:
        """tau = eta r K_t i [N m]."""
        return self._kt_joint * current_A

    def joint_torque_floats(self, current_A: list) -> list:
        """:meth:`joint_torque` on 3 floats."""
        kt = self._kt_joint
        return [kt * i for i in current_A]

    def current_derivative(self, current_A: np.ndarray, held: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """di/dt [A/s]; ``held`` is i_ref (mode C) or v_a (mode V) for the step."""
        p = self.p
        if self.mode == "C":
            return (held - current_A) / p.current_loop_time_constant_s
        return (held - p.armature_resistance_ohm * current_A
                - p.back_emf_V_s_per_rad * p.gear_ratio * qdot) / p.armature_inductance_H

    def held_input(self, u_V: np.ndarray) -> np.ndarray:
        """What the amplifier holds over a step for command ``u_V``: i_ref (mode C) or v_a (mode V)."""
        return np.array(self.held_input_floats(np.asarray(u_V, float).tolist()))

    def held_input_floats(self, u_V: list) -> list:
        """:meth:`held_input` on 3 floats."""
        return self.current_reference_floats(u_V) if self.mode == "C" else self.armature_voltage_floats(u_V)

    def current_after(self, current_A: np.ndarray, i_ref: np.ndarray, dt: float) -> np.ndarray:
        """Mode C exact solution of the current loop over ``dt`` with i_ref held (no stiffness left)."""
        if self.mode != "C":
            raise ValueError("current_after is the mode-C (current amplifier) solution; this drive is in mode V")
        decay = math.exp(-dt / self.p.current_loop_time_constant_s)
        return i_ref + (current_A - i_ref) * decay

    def equilibrium_current(self, joint_torque_N_m: np.ndarray) -> np.ndarray:
        """Current that produces ``joint_torque_N_m`` (used for the gravity-balanced start, spec §3.6)."""
        return np.asarray(joint_torque_N_m, float) / self._kt_joint

    def command_for_torque(self, tau_cmd_N_m: np.ndarray, qdot_estimate: np.ndarray | None = None) -> np.ndarray:
        """Controller-side inversion of the drive (spec §2.1), before saturation [V].

        Mode C: u = tau / (eta r K_t K_amp). Mode V: u = (R_a tau / (eta r K_t) + K_b r qdot_hat) / K_v.
        """
        p = self.p
        if self.mode == "C":
            return tau_cmd_N_m / (self._kt_joint * p.amp_gain_A_per_V)
        if qdot_estimate is None:
            raise ValueError("mode V needs the joint-velocity estimate to compensate the back-EMF")
        qd = qdot_estimate
        return (p.armature_resistance_ohm * tau_cmd_N_m / self._kt_joint
                + p.back_emf_V_s_per_rad * p.gear_ratio * qd) / p.voltage_gain_V_per_V
