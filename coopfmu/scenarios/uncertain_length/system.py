"""The Erhart–Hirche scenario (seed 002, spec §7) as an SSP system: the EH_Plant, EH_Object and EH_Ctrl
FMUs with every parameter bound from the parameter file, run by the generic master
(:func:`coopfmu.cosim.run_cosim`).

System (spec §8.4): three components exchanging every ``simulation.sample_time_s`` = 9 ms (the object
sub-steps itself with RK4 at ``object.internal_step_s`` = 0.5 ms inside its FMU)::

    eh_plant.eh_x{i}_{x,y}, eh_v{i}_{x,y} -> eh_object        (end-effector positions, velocities)
    eh_object.eh_f{i}_{x,y}, eh_phio      -> eh_ctrl          (sensed forces, oracle angle)
    eh_ctrl.eh_vr{i}_{x,y}                -> eh_plant         (reference velocities)

Exchange order and master algorithm. The in-process reference (:mod:`coopfmu.scenarios.uncertain_length.reference`) found
the order that reproduces spec §7.6: per step, give the object the end-effector positions at t_k and
read the forces; run the controller; set the plant's reference; give the object the plant's
direct-feedthrough velocity (= the new reference when tau_v = 0); then step all three from t_k. The
FMUs declare exactly this as their direct feedthrough (EH_Object's forces depend on ``eh_x`` only --
they are the sampled left-limit forces, see :mod:`fmus.eh_object_fmu`; EH_Ctrl's ``eh_vr`` on the
forces; EH_Plant's ``eh_v`` on ``eh_vr``), so the graph is acyclic and the master's exchange at each
communication point resolves it in topological order: eh_plant.eh_x -> eh_object.eh_f -> eh_ctrl.eh_vr
-> eh_plant.eh_v -> eh_object.eh_v. The **jacobi** algorithm then steps every component from these
consistent values at t_k, which is that order exactly (the object extrapolates with the velocity held
over the coming step; the controller integrates eps and psi sampled at t_k). Gauss-Seidel would hand
components end-of-step values computed with stale inputs (e.g. the object the plant's x(t_{k+1}) to
extrapolate from t_k). Measured over 60 s with oracle sensing: Jacobi reproduces the in-process reference
bit for bit; Gauss-Seidel deviates from it by up to 2.1 mm (from 0.70 m) and 1.6 mm (from 0.20 m).

Had EH_Object's forces used the current ``eh_v`` (right limit), the declared feedthrough would close a
true algebraic loop eh_object.eh_f -> eh_ctrl.eh_vr -> eh_plant.eh_v -> eh_object.eh_f, which the master
solves by fixed-point iteration at every step (about 15 sweeps, loop gain k_p b_g = 0.2) to a non-causal
solution: force sensing then ends at 0.4759 m instead of 0.4779 m (measured in-process).

Usage::

    coopfmu run uncertain-length --initial-length 0.2 --sensing force --out runs/eh_force_02
"""
from __future__ import annotations

from pathlib import Path

from foundation.signals import uncertain_length as sig
from foundation.signals.uncertain_length import AXES, CTRL, OBJECT, PLANT, ROBOTS
from master import ComponentSpec, ConnectionSpec, SystemSpec, write_ssp

from ...bindings import parameter_values
from .parameters import UncertainLengthParameters
from .reference import step_count

PLANT_FMU, OBJECT_FMU, CTRL_FMU = "EH_Plant.fmu", "EH_Object.fmu", "EH_Ctrl.fmu"


def uncertain_length_system(params: UncertainLengthParameters, fmu_dir: Path,
                            stop_time_s: float | None = None) -> SystemSpec:
    """The three-FMU system with every parameter bound from ``params`` (not yet written)."""
    fmu_dir = Path(fmu_dir)
    run, h = params.run, params.run.sample_time_s
    components = [
        ComponentSpec(PLANT, str(fmu_dir / PLANT_FMU), parameters=parameter_values(params.effectors, params.source),
                      step_size=h),
        ComponentSpec(OBJECT, str(fmu_dir / OBJECT_FMU), parameters=parameter_values(params.object, params.source),
                      step_size=h),
        ComponentSpec(CTRL, str(fmu_dir / CTRL_FMU), parameters=parameter_values(params.controller, params.source),
                      step_size=h),
    ]
    connections: list[ConnectionSpec] = []
    for i in ROBOTS:
        for a in AXES:
            connections += [ConnectionSpec(PLANT, sig.position(i, a), OBJECT, sig.position(i, a)),
                            ConnectionSpec(PLANT, sig.velocity(i, a), OBJECT, sig.velocity(i, a)),
                            ConnectionSpec(OBJECT, sig.force(i, a), CTRL, sig.force(i, a)),
                            ConnectionSpec(CTRL, sig.reference_velocity(i, a), PLANT, sig.reference_velocity(i, a))]
    connections.append(ConnectionSpec(OBJECT, "eh_phio", CTRL, "eh_phio"))
    stop = float(stop_time_s if stop_time_s is not None else run.stop_time_s)
    return SystemSpec(name=f"uncertain_length_{params.controller.sensing_mode}", components=components,
                      connections=connections, start_time=run.start_time_s, stop_time=stop, step_size=h,
                      algorithm=run.algorithm, feedthrough=run.feedthrough)


def export_uncertain_length_ssp(params: UncertainLengthParameters, out_path: Path, fmu_dir: Path,
                                stop_time_s: float | None = None) -> Path:
    """Write the system with its FMUs and every parameter bound as an ``.ssp`` archive.

    The stop time is checked first (:func:`reference.step_count`), so an archive that cannot run is never written.
    """
    step_count(params, stop_time_s)
    return write_ssp(out_path, uncertain_length_system(params, fmu_dir, stop_time_s))
