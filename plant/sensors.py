"""Joint encoders and the wrist force sensor (spec §2.3)."""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np


class Encoder:
    """Incremental encoder on the motor shaft: joint resolution 2 pi / (N_cpr r) [rad]."""

    def __init__(self, counts_per_motor_rev: float, gear_ratio: float, quantize: bool):
        self.resolution_rad = 2.0 * math.pi / (counts_per_motor_rev * gear_ratio)
        self.quantize = quantize

    @classmethod
    def from_params(cls, params: Mapping[str, Any], name: str) -> "Encoder":
        r = params["robots"][name]
        return cls(r["sensors"]["encoder_counts_per_motor_rev"], r["motor"]["gear_ratio"],
                   bool(params["simulation"]["encoder_quantization"]))

    def read(self, q: np.ndarray) -> np.ndarray:
        """Measured joint angles [rad]: the true angle rounded to whole counts when quantization is on."""
        if not self.quantize:
            return np.array(q, float)
        return np.round(np.asarray(q) / self.resolution_rad) * self.resolution_rad


class ForceSensor:
    """Normal-force reading lambda_meas = n^T F_c + optional Gaussian noise, one draw per sample.

    The noise generator is seeded, and its state is part of the block state so that a saved and
    restored run reproduces the same draws.
    """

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


def force_sensors(params: Mapping[str, Any]) -> list[ForceSensor]:
    """One force sensor per robot, ordered by robot index; seeds ``force_noise_seed + index - 1``."""
    sim = params["simulation"]
    robots = sorted(params["robots"].values(), key=lambda r: r["index"])
    return [ForceSensor(r["sensors"]["force_noise_sigma_N"], bool(sim["force_noise"]),
                        int(sim["force_noise_seed"]) + int(r["index"]) - 1) for r in robots]
