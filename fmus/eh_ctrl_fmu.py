"""FMU adapter ``EH_Ctrl``: both robots' force/velocity laws and the central length adaptation of the
Erhart–Hirche scenario in one FMU (controller.adaptive_length.AdaptiveLengthController, spec §7.2–§7.5,
§8.4).

**Why one FMU for both robots and the adaptation.** The law is not decentralized: robot i's angle
update ``dphi_hat_i/dt = delta_hat psi - k_eps,i eps_i`` and the adaptation
``ddelta_hat/dt = -gamma (eps_1 + eps_2) psi`` both need psi, which depends on *both* angular errors
eps_1, eps_2 and on delta_hat (§7.5 "information structure"). Split into ``EH_Ctrl_r1``,
``EH_Ctrl_r2`` and ``EH_Adapt`` (the table of §8.4), the blocks form an ordering cycle (eps -> psi ->
v^r and dphi_hat); it can only be broken by feeding psi and delta_hat back one step late. Merged, the
controller evaluates eps_1, eps_2, psi, f and both v_i^r from the same inputs at t_k, as the
prototype and the in-process reference do (§8.4 "Default").

Sampled every ``sample_time_s`` whatever the master's step (fmus/sampled.py): the outputs at a sample
instant t_k come from the state (phi_hat_1, phi_hat_2, delta_hat) and the inputs at t_k and are held
until the next instant; the update at t_k integrates the state over the sample with eps and psi held
(forward Euler, the sampled controller's own update). The parameter projection keeps the estimate in
``[projection_min_length_m, projection_max_length_m]`` (declared as the outputs' min/max); EH_Ctrl logs a
warning each time it starts to act.

Ports (world frame W; robot i = 1, 2):

* inputs ``eh_f{i}_{x,y}`` [N] (force on end effector i from the object) and ``eh_phio`` [rad]
  (object angle; used in ``oracle`` sensing only);
* outputs ``eh_vr{i}_{x,y}`` [m/s] (reference velocity), ``eh_phihat{i}`` [rad], ``eh_eps{i}`` [rad]
  (sensed angular error), ``eh_delta_hat`` [1/m], ``eh_dhat`` [m] (= 1/delta_hat), ``eh_psi`` [m/s],
  ``eh_fint_model`` [N] (closed-form internal force f of §7.3), ``eh_rate_d`` [rad/s] (the
  excitation dphi_o^d/dt).

Direct feedthrough, as it really is: ``eh_vr{i}_*`` depends on ``eh_f{i}_*`` (its own force
feedback; phi_hat_i and d_hat are state); ``eh_eps{i}``, ``eh_psi`` and ``eh_fint_model`` depend on
the sensing inputs. Which ones those are depends on the choice parameter ``sensing_mode`` (oracle:
``eh_phio``; force: the forces), and FMI 2.0 has no parameter-dependent ModelStructure, so the union
(``eh_phio`` and all four forces) is declared. ``eh_phihat{i}``, ``eh_delta_hat``, ``eh_dhat`` and
``eh_rate_d`` depend on no input.
"""
from __future__ import annotations

import math
from typing import Any

from pythonfmu.enums import Fmi2Status

from controller.adaptive_length import AdaptiveLengthController, AdaptiveLengthError, AdaptiveLengthParameters
from foundation.signals import named, names, uncertain_length as sig
from foundation.signals.uncertain_length import AXES, ROBOTS, reference_velocity as vr, force as f
from plant.planar_object import squeeze_equilibrium_forces_N

from .adapter import Seed002Adapter, output_values
from .sampled import SampledAdapter

FORCE_INPUTS = [f(i, a) for i in ROBOTS for a in AXES]
SENSING_INPUTS = ["eh_phio"] + FORCE_INPUTS
FEEDTHROUGH_OUTPUTS = tuple([vr(i, a) for i in ROBOTS for a in AXES] + ["eh_eps1", "eh_eps2", "eh_psi",
                                                                       "eh_fint_model"])
_STATE_OUTPUTS = ("eh_phihat1", "eh_phihat2", "eh_delta_hat", "eh_dhat", "eh_rate_d")


_OUTPUT_NAMES = names(sig.CTRL_OUTPUTS)


class _Outputs(list):
    """Outputs (in the order of the FMU's output variables) of which the feedthrough part could not be computed
    from the current inputs: reading one of those re-raises the error (our binary answers that read with fmi2Error
    and the message); they show as NaN when the list is iterated."""

    def __init__(self, values: dict[str, float], failed: tuple[str, ...], error: Exception):
        super().__init__(math.nan if name in failed else values[name] for name in _OUTPUT_NAMES)
        self._failed = frozenset(k for k, name in enumerate(_OUTPUT_NAMES) if name in failed)
        self._error = error

    def __getitem__(self, index: Any) -> Any:
        if type(index) is int and index in self._failed:
            raise self._error
        return super().__getitem__(index)


class EhCtrlAdapter(SampledAdapter, Seed002Adapter):
    description = ("EH_Ctrl: Erhart-Hirche force/velocity laws of both robots with the central adaptive "
                   "estimation of delta = 1/d (merged: psi needs both angular errors)")
    parameters, inputs_table, outputs_table = AdaptiveLengthParameters(), sig.CTRL_INPUTS, sig.CTRL_OUTPUTS

    def input_starts(self) -> dict[str, float]:
        # the squeeze equilibrium at the robots' initial angle estimate, so outputs before the first exchange
        # are valid (force sensing needs a force)
        phi = self.parameters.initial_angle_estimates_rad[0]
        f1, f2 = squeeze_equilibrium_forces_N(self.parameters.squeeze_force_N, phi)
        return named(sig.CTRL_INPUTS, {"f1": f1, "f2": f2, "eh_phio": phi})

    @classmethod
    def dependencies(cls) -> dict[str, list[str]]:
        deps: dict[str, list[str]] = {vr(i, a): [f(i, b) for b in AXES] for i in ROBOTS for a in AXES}
        deps.update({f"eh_eps{i}": SENSING_INPUTS for i in ROBOTS})
        deps.update({"eh_psi": SENSING_INPUTS, "eh_fint_model": SENSING_INPUTS})
        deps.update({n: [] for n in _STATE_OUTPUTS})
        return deps

    @classmethod
    def output_bounds(cls, params: AdaptiveLengthParameters) -> dict[str, tuple[float | None, float | None]]:
        lo, hi = params.projection_min_length_m, params.projection_max_length_m  # the projection's interval
        return {"eh_dhat": (lo, hi), "eh_delta_hat": (1.0 / hi, 1.0 / lo)}

    def make_block(self, params: AdaptiveLengthParameters) -> AdaptiveLengthController:
        return AdaptiveLengthController(params)

    def _set_inputs(self) -> None:
        inp = self.inputs
        self.block.set_inputs((inp[f(1, "x")], inp[f(1, "y")]), (inp[f(2, "x")], inp[f(2, "y")]), inp["eh_phio"])

    def compute_outputs(self) -> list[float]:
        # The state-only outputs come from the state alone, so a master may read them before it has set the
        # inputs (it reads outputs level by level); the feedthrough outputs need valid inputs (force sensing
        # needs a non-zero force) and raise their error only when one of them is read.
        phi_hat1, phi_hat2, delta_hat = (float(v) for v in self.block.get_state())
        state = {"eh_phihat1": phi_hat1, "eh_phihat2": phi_hat2, "eh_delta_hat": delta_hat,
                 "eh_dhat": 1.0 / delta_hat, "eh_rate_d": float(self.block.parameters.rotation_rate_rad_s(self.time_s))}
        self._set_inputs()
        try:
            c = self.block.outputs(self.time_s)
        except AdaptiveLengthError as exc:
            return _Outputs(state, FEEDTHROUGH_OUTPUTS, exc)
        return output_values(sig.CTRL_OUTPUTS, {**c.signals(), **state})

    def step_block(self, t: float, h: float) -> None:
        self._set_inputs()
        was_projected = self.block.projected
        self.block.step(t, h)
        if self.block.projected and not was_projected:  # once per episode: the estimate reached a bound
            p = self.block.parameters
            self.slave.log(f"EH_Ctrl at t = {t + h:.6g} s: the length estimate was driven out of "
                           f"[{p.projection_min_length_m:g}, {p.projection_max_length_m:g}] m (parameters "
                           "projection_min_length_m, projection_max_length_m); projected onto the bound, d_hat = "
                           f"{1.0 / float(self.block.get_state()[2]):.6g} m, until the adaptation turns back",
                           Fmi2Status.warning)
