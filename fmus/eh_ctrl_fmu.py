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

Sample-at-start semantics: the outputs at t_k come from the state (phi_hat_1, phi_hat_2, delta_hat)
and the inputs at t_k and are held by the plant over the step; ``fmi2DoStep`` integrates the state
over the step with eps and psi held (forward Euler, the sampled controller's own update).

Ports (world frame W; robot i = 1, 2):

* inputs ``eh_f{i}_{x,y}`` [N] (force on end effector i from the object) and ``eh_phio`` [rad]
  (object angle; used in ``oracle`` sensing only);
* outputs ``eh_vr{i}_{x,y}`` [m/s] (reference velocity), ``eh_phihat{i}`` [rad], ``eh_eps{i}`` [rad]
  (sensed angular error), ``eh_delta_hat`` [1/m], ``eh_dhat`` [m] (= 1/delta_hat), ``eh_psi`` [m/s],
  ``eh_fint_model`` [N] (closed-form internal force f of §7.3), ``eh_rate_d`` [rad/s] (the
  excitation dphi_o^d/dt).

Direct feedthrough, as it really is: ``eh_vr{i}_*`` depends on ``eh_f{i}_*`` (its own force
feedback; phi_hat_i and d_hat are state); ``eh_eps{i}``, ``eh_psi`` and ``eh_fint_model`` depend on
the sensing inputs. Which ones those are depends on the String parameter ``sensing.mode`` (oracle:
``eh_phio``; force: the forces), and FMI 2.0 has no parameter-dependent ModelStructure, so the union
(``eh_phio`` and all four forces) is declared. ``eh_phihat{i}``, ``eh_delta_hat``, ``eh_dhat`` and
``eh_rate_d`` depend on no input.
"""
from __future__ import annotations

import math
from typing import Any

from controller.adaptive_length import AdaptiveLengthController, AdaptiveLengthError, AdaptiveLengthParameters
from foundation.params import active_squeeze_force_N
from foundation.signals.uncertain_length import AXES, ROBOTS, reference_velocity as vr, force as f
from plant.planar_object import squeeze_equilibrium_forces_N

from .adapter import Adapter, ExperimentKeys, PortSpec

FORCE_INPUTS = [f(i, a) for i in ROBOTS for a in AXES]
SENSING_INPUTS = ["eh_phio"] + FORCE_INPUTS
FEEDTHROUGH_OUTPUTS = tuple([vr(i, a) for i in ROBOTS for a in AXES] + ["eh_eps1", "eh_eps2", "eh_psi",
                                                                       "eh_fint_model"])


class _Outputs(dict):
    """Outputs of which the feedthrough part could not be computed from the current inputs: reading one of
    those re-raises the error (our binary answers that read with fmi2Error and the message); they show as NaN
    when the dict is iterated."""

    def __init__(self, values: dict[str, float], failed: tuple[str, ...], error: Exception):
        super().__init__(values)
        self.update({name: math.nan for name in failed})
        self._failed, self._error = frozenset(failed), error

    def __getitem__(self, name: str) -> float:
        if name in self._failed:
            raise self._error
        return super().__getitem__(name)


class EhCtrlAdapter(Adapter):
    description = ("EH_Ctrl: Erhart-Hirche force/velocity laws of both robots with the central adaptive "
                   "estimation of delta = 1/d (merged: psi needs both angular errors)")
    scenario = "uncertain_length"
    default_experiment_keys = ExperimentKeys("simulation.sample_time_s", "simulation.stop_time_s",
                                             "simulation.start_time_s")
    parameter_keys = ("controller.gains", "task", "sensing")

    def configure(self, defaults: dict[str, Any]) -> None:
        # input start values: the squeeze equilibrium at phi_o(0), so outputs before the first exchange are valid
        phi = float(defaults["object"]["angle_initial_rad"])
        forces = squeeze_equilibrium_forces_N(active_squeeze_force_N(defaults), phi)
        self._input_start = {"eh_phio": phi}
        self._input_start.update({f(i, a): forces[i - 1][k] for i in ROBOTS for k, a in enumerate(AXES)})

    def input_ports(self) -> list[PortSpec]:
        return ([PortSpec(f(i, a), "N", f"measured force on end effector {i} from the object, world {a}")
                 for i in ROBOTS for a in AXES]
                + [PortSpec("eh_phio", "rad", "object angle phi_o (used with sensing.mode = oracle only)")])

    def input_start(self, name: str) -> float:
        return float(self._input_start.get(name, 0.0))

    def output_ports(self) -> list[PortSpec]:
        out = [PortSpec(vr(i, a), "m/s", f"reference velocity v_{i}^r of end effector {i}, world {a}")
               for i in ROBOTS for a in AXES]
        out += [PortSpec(f"eh_phihat{i}", "rad", f"robot {i}'s estimate phi_hat_{i} of the object angle")
                for i in ROBOTS]
        out += [PortSpec(f"eh_eps{i}", "rad", f"sensed angular error eps_{i} = wrap(phi_hat_{i} - phi_o)")
                for i in ROBOTS]
        out += [PortSpec("eh_delta_hat", "1/m", "estimate delta_hat of delta = 1/d"),
                PortSpec("eh_dhat", "m", "length estimate d_hat = 1/delta_hat"),
                PortSpec("eh_psi", "m/s", "psi = n(c_o)^T (v_2^r - v_1^r), closed form of spec 7.3"),
                PortSpec("eh_fint_model", "N", "internal force f of the rigid model, closed form of spec 7.3 "
                         "(> 0 compressed)"),
                PortSpec("eh_rate_d", "rad/s", "desired rotation rate dphi_o^d/dt (excitation)")]
        return out

    def dependencies(self) -> dict[str, list[str]]:
        deps: dict[str, list[str]] = {vr(i, a): [f(i, b) for b in AXES] for i in ROBOTS for a in AXES}
        deps.update({f"eh_eps{i}": SENSING_INPUTS for i in ROBOTS})
        deps.update({"eh_psi": SENSING_INPUTS, "eh_fint_model": SENSING_INPUTS})
        deps.update({n: [] for n in ("eh_phihat1", "eh_phihat2", "eh_delta_hat", "eh_dhat", "eh_rate_d")})
        return deps

    def make_block(self, params: dict[str, Any]) -> AdaptiveLengthController:
        return AdaptiveLengthController(AdaptiveLengthParameters.from_scenario(params))

    def _set_inputs(self) -> None:
        inp = self.inputs
        self.block.set_inputs((inp[f(1, "x")], inp[f(1, "y")]), (inp[f(2, "x")], inp[f(2, "y")]), inp["eh_phio"])

    def compute_outputs(self) -> dict[str, float]:
        # The state-only outputs come from the state alone, so a master may read them before it has set the
        # inputs (it reads outputs level by level); the feedthrough outputs need valid inputs (force sensing
        # needs a non-zero force) and raise their error only when one of them is read.
        phi_hat1, phi_hat2, delta_hat = (float(v) for v in self.block.get_state())
        values: dict[str, float] = {"eh_phihat1": phi_hat1, "eh_phihat2": phi_hat2, "eh_delta_hat": delta_hat,
                                    "eh_dhat": 1.0 / delta_hat,
                                    "eh_rate_d": float(self.block.parameters.rotation_rate_rad_s(self.time_s))}
        self._set_inputs()
        try:
            c = self.block.outputs(self.time_s)
        except AdaptiveLengthError as exc:
            return _Outputs(values, FEEDTHROUGH_OUTPUTS, exc)
        values.update({vr(1, a): float(c.reference_velocity1_m_s[k]) for k, a in enumerate(AXES)})
        values.update({vr(2, a): float(c.reference_velocity2_m_s[k]) for k, a in enumerate(AXES)})
        for i in ROBOTS:
            values[f"eh_eps{i}"] = float(c.angle_errors_rad[i - 1])
        values.update({"eh_psi": float(c.psi_m_s), "eh_fint_model": float(c.interaction_force_N)})
        return values

    def step_block(self, t: float, h: float) -> None:
        self._set_inputs()
        self.block.step(t, h)
