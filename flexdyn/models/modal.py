"""The modal model (``linear``, ``kg``: one model with or without the geometric stiffness
K_G): its offline stage and online loop per panel, behind the model protocol of
:mod:`flexdyn.models` (the driver, :mod:`flexdyn.models.driver`, owns the sequence and the files).

A reduced run directory adds ``modal_PANEL.npz`` (the modal coordinates q) and, with
``fields``, ``fields_PANEL.xdmf`` (u = Phi q, :mod:`flexdyn.models.fields`).
"""

from __future__ import annotations

import numpy as np

from flexdyn.kinematics import loads
from flexdyn.models.driver import (Offline, PanelTrajectory, RunOptions, Setup, check_step_count,
                                   n_modes, output_every)
from flexdyn.errors import NumericalError
from flexdyn.models.fields import write_modal
from flexdyn.timestep.integrate import integrate
from flexdyn.kinematics.motion import active_scalars, not_finite_cause
from flexdyn.models.modal_operators import reduced_operators
from flexdyn.models.modal_system import (ReducedSystem, default_dt, definiteness, monitor_matrix,
                                         out_of_range, range_warning, response_bound)
from flexdyn.input.scene import Scene
from flexdyn.kinematics.carrier import carrier_groups
from flexdyn.timestep.grid import step_count
from flexdyn.timestep.control import default_atol
from flexdyn.timestep.linear import prepare as prepare_integrator


def offline(scene: Scene, opts: RunOptions, setup: Setup, with_kg: bool) -> Offline:
    """Reduced operators of every panel; K_G load cases (``with_kg``) only where the motion
    needs them; the compiled loops loaded."""
    from flexdyn.progress import Stage

    reduced, cases = {}, {}
    with Stage("offline", len(scene.panels), enabled=not opts.quiet) as stage:
        for panel in scene.panels.values():
            stage.step(f"panel {panel.name}: mesh, modes, static solves, projections")
            cases[panel.name] = active_scalars(scene, panel, setup.t_end) if with_kg else ()
            reduced[panel.name] = reduced_operators(panel, n_modes(panel, opts),
                                                    cases[panel.name], use_cache=opts.use_cache,
                                                    solver=opts.solver)
    prepare_integrator()
    if scene.dynamic_frames:
        from flexdyn.models.hinge_loop import prepare as prepare_coupled

        prepare_coupled()
    return Offline(reduced, cases, {p: r.n for p, r in reduced.items()})


def online(scene: Scene, opts: RunOptions, setup: Setup, off: Offline,
           with_kg: bool) -> dict:
    """Every panel's trajectory: alone under prescribed motion (:func:`integrate_panel`),
    with the others its torque-driven hinge carries (:func:`integrate_group`)."""
    t_end = setup.t_end
    dt = opts.dt or scene.dt or default_dt(list(off.panels.values()), t_end)
    check_step_count(scene, t_end, dt, "t_end")
    every = output_every(dt, t_end, opts.output_dt or scene.output_dt)
    runs = {}
    for group in carrier_groups(scene):
        runs.update(integrate_group(scene, group, off, t_end, dt, setup.rho_inf, every,
                                    setup.rtol, with_kg))
    for p in scene.panels.values():
        if p.name not in runs:
            runs[p.name] = integrate_panel(scene, p, off.panels[p.name], t_end, dt,
                                           setup.rho_inf, every, setup.rtol, with_kg)
    return {p: runs[p] for p in scene.panels}


def integrate_group(scene: Scene, group, off: Offline, t_end: float, dt: float,
                    rho_inf: float, every: int, rtol: float | None, with_kg: bool) -> dict:
    """Online stage of the panels one torque-driven hinge carries, coupled to its angle
    (``models.coupled``); their rows read the recorded motion."""
    from flexdyn.models.coupled import run_group
    from flexdyn.models.hinge_loop import hinge_system

    reds = {p: off.panels[p] for p in group.panels}
    systems = {p: ReducedSystem(reds[p], scene, scene.panels[p], with_kg) for p in reds}
    atol = None
    if rtol:
        length = max(scene.panels[p].length for p in reds)
        atol = default_atol(rtol, length, max(r.mode_peak.max() for r in reds.values()))
    run = run_group(scene, group, systems, t_end, dt, rho_inf, every, rtol, atol,
                    make=hinge_system)
    steps = np.round(run.t / (t_end / step_count(t_end, dt))).astype(int)
    out = {}
    for p, (q, q_dot, _, _) in run.coordinates.items():
        system = ReducedSystem(reds[p], run.replay, run.replay.panels[p], with_kg)
        out[p] = panel_rows(system, reds[p], steps, run.t, q, q_dot, run.completed,
                            run.reason, dt, run.stats)
        out[p].carrier = run.recorded
    return out


def panel_rows(system: ReducedSystem, red, steps, t, q, q_dot, completed: bool, reason: str,
               dt: float, stats: dict) -> PanelTrajectory:
    """A panel's trajectory from its output rows: monitors, clamp loads, range warning."""
    panel = system.panel
    block = q @ monitor_matrix(red.monitor_modes, panel, red.n).T
    warnings = []
    if completed and block.size and np.isfinite(block).all():
        warnings += range_warning(panel, float(np.abs(block).max()))
    clamp = loads.reduced_clamp_loads(system, t, q, q_dot)
    return PanelTrajectory(panel.name, steps, t, q, block, clamp, completed, reason, warnings,
                           dt, {k: stats[k] for k in ("steps", "rejected_steps",
                                                      "smallest_step", "largest_step")},
                           q_dot=q_dot, strain_energy=system.strain_energy(t, q))


def write_coordinates(scene: Scene, opts: RunOptions, out, off: Offline, runs: dict,
                      t_stop: float) -> list:
    """``modal_PANEL.npz`` (u = Phi q can be rebuilt later: ``flexdyn render``) and, with
    ``--fields``, ``fields_PANEL.xdmf``; the fields' warnings."""
    for r in runs.values():
        write_modal(out, off.panels[r.name], r.t, r.q)
    if not opts.fields:
        return []
    from flexdyn.models.fields import write_reduced_fields
    return write_reduced_fields(scene, off.panels, {r.name: (r.t, r.q) for r in runs.values()},
                                out, t_stop)


def summary(scene: Scene, opts: RunOptions, setup: Setup, off: Offline, runs: dict) -> dict:
    """The modal model's own ``summary.json`` fields."""
    return {"frequencies_hz": {p: r.frequencies_hz.tolist() for p, r in off.panels.items()},
            "operators_from_cache": {p: r.from_cache for p, r in off.panels.items()}}


def _failure_reason(system: ReducedSystem, panel, traj, message: str) -> str:
    """Why a panel's integration stopped early (motion not finite, or growth)."""
    cause = traj.reason
    if traj.stop == "non-finite":
        t_bad = traj.t_failed
        with np.errstate(all="ignore"):
            motion_ok = all(np.isfinite(m).all() for m in system.motion_scalars(
                np.array([traj.final.t, t_bad])))
        if not motion_ok:
            cause = not_finite_cause(t_bad)
        return str(NumericalError(panel.name, float(traj.final.t), cause))
    return message or (f"panel {panel.name}: response grows without bound ({cause}) "
                       "although the effective stiffness stays definite")


def stepping(traj) -> dict:
    """summary.json's per-panel step statistics (FORMULATION.md section 9)."""
    return {"steps": int(traj.accepted), "rejected_steps": int(traj.rejected),
            "smallest_step": float(traj.smallest_step), "largest_step": float(traj.largest_step)}


def integrate_panel(scene: Scene, panel, red, t_end: float, dt: float, rho_inf: float,
                    every: int, rtol: float | None, with_kg: bool) -> PanelTrajectory:
    """Online stage of one panel. It fails alone: with its stiffness indefinite and its
    response out of range (:func:`modal_system.out_of_range`), or not finite, its rows end
    there (item: no meaningless result is called stable)."""
    system = ReducedSystem(red, scene, panel, with_kg=with_kg)
    check = definiteness(system, t_end)
    message = check.message(red.eigenvalues)
    warnings = [message] if message else []
    atol = default_atol(rtol, panel.length, red.mode_peak.max()) if rtol else None
    traj = integrate(system, t_end, dt, rho_inf=rho_inf, output_every=every,
                     bound=response_bound(red, panel), rtol=rtol, atol=atol)
    block = traj.d @ monitor_matrix(red.monitor_modes, panel, red.n).T
    keep = traj.step % every == 0                # rows on the output grid, the last step
    keep[-1] = traj.completed or (keep[-1] and traj.stop != "bound")  # when reached,
    #                                            never a step that ran away
    stable, reason = traj.completed, ""
    if not traj.completed:
        reason = _failure_reason(system, panel, traj, message)
    left = out_of_range(red, panel, traj.d, block) if not check.definite else None
    if left is not None:
        j, what = left
        keep[j:] = False
        stable = False
        when = "then leaves" if traj.t[j] >= check.first_negative else "had already left"
        reason = (f"{message}; the response {when} the range of a model linearized in "
                  f"q: {what}, more than the panel's length {panel.length:g} m, at "
                  f"t = {traj.t[j]:.4g} s")
    elif stable and block.size and np.isfinite(block).all():
        warnings += range_warning(panel, float(np.abs(block).max()))
    clamp = loads.reduced_clamp_loads(system, traj.t, traj.d, traj.v)
    bad = np.nonzero(~np.isfinite(clamp).all(axis=1))[0]
    if len(bad) and not traj.completed:     # the motion that stopped the run spoils the
        keep[bad[0]:] = False               # loads of its last rows: they end before it
    return PanelTrajectory(panel.name, traj.step[keep], traj.t[keep], traj.d[keep],
                           block[keep], clamp[keep], stable, reason, warnings, traj.dt,
                           stepping(traj))
