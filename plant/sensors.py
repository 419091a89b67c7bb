"""Joint encoders and the wrist force sensor (spec §2.3)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from foundation.typed import NON_NEGATIVE, POSITIVE, Typed, param


@dataclass(frozen=True)
class EncoderParams(Typed):
    """The joint encoders of one arm (on the motor shaft, behind the gear)."""

    counts_per_motor_rev: int = param(4000, "encoder counts per motor turn (1000 lines, quadrature)", POSITIVE)
    quantization: bool = param(False, "round the joint angles to whole counts (experiment-like runs, spec §2.3)")


@dataclass(frozen=True)
class ForceSensorParams(Typed):
    """One wrist force sensor: the normal force it reads, with optional Gaussian noise (one draw per step)."""

    noise_sigma_N: float = param(0.05, "standard deviation of the sensor noise", NON_NEGATIVE)
    noisy: bool = param(False, "add the Gaussian noise")
    seed: int = param(1, "seed of the noise generator", NON_NEGATIVE)


class Encoder:
    """Incremental encoder on the motor shaft: joint resolution 2 pi / (N_cpr r) [rad]."""

    def __init__(self, counts_per_motor_rev: float, gear_ratio: float, quantize: bool):
        self.resolution_rad = 2.0 * math.pi / (counts_per_motor_rev * gear_ratio)
        self.quantize = quantize

    @classmethod
    def of(cls, params: EncoderParams, gear_ratio: float) -> "Encoder":
        """The encoders of an arm with gear ratio ``gear_ratio``."""
        return cls(params.counts_per_motor_rev, gear_ratio, params.quantization)

    def read(self, q: np.ndarray) -> np.ndarray:
        """Measured joint angles [rad]: the true angle rounded to whole counts when quantization is on."""
        if not self.quantize:
            return np.array(q, float)
        return np.round(np.asarray(q) / self.resolution_rad) * self.resolution_rad

    def read_floats(self, q: list) -> list:
        """:meth:`read` on Python floats (a new list)."""
        return list(q) if not self.quantize else self.read(np.array(q, float)).tolist()


class ForceSensor:
    """Normal-force reading lambda_meas = n^T F_c + optional Gaussian noise, one draw per sample.

    The noise generator is seeded, and its state is part of the block state so that a saved and
    restored run reproduces the same draws.
    """

    @classmethod
    def of(cls, params: ForceSensorParams) -> "ForceSensor":
        return cls(params.noise_sigma_N, params.noisy, params.seed)

    def __init__(self, sigma_N: float, noisy: bool, seed: int):
        self.sigma_N = sigma_N
        self.noisy = noisy
        self.rng = np.random.default_rng(seed)
        self.noise_N = 0.0

    def draw(self) -> None:
        """New noise sample for the next sampling interval (held in between)."""
        self.noise_N = float(self.rng.normal(0.0, self.sigma_N)) if self.noisy else 0.0

    def read(self, normal_force_N: float) -> float:
        return normal_force_N + self.noise_N

    def get_state(self) -> dict:
        return {"rng": self.rng.bit_generator.state, "noise_N": self.noise_N}

    def set_state(self, state: dict) -> None:
        self.rng.bit_generator.state = state["rng"]
        self.noise_N = state["noise_N"]
