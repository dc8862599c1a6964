"""The reduced models' (``linear``, ``kg``) offline stage and online loop per panel.

The run's set-up and files are :mod:`flexdyn.driver`'s, the same for every model.

A run directory holds ``history.csv`` (monitor displacements in panel axes),
``summary.json`` and ``plots/``; full-order runs add ``fields_PANEL.xdmf`` and a checkpoint;
reduced runs add ``modal_PANEL.npz`` (the modal coordinates q) and, with ``fields``,
``fields_PANEL.xdmf`` (u = Phi q, :mod:`flexdyn.fields`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from . import driver, loads, output
from .driver import RunOptions, RunResult, check_step_count, n_modes, output_every
from .errors import NumericalError
from .fields import write_modal
from .integrate import integrate
from .timestep.control import default_atol
from .timestep.linear import prepare as prepare_integrator
from .motion import active_scalars
from .reduce import reduced_operators
from .reduced import (ReducedSystem, default_dt, definiteness, monitor_matrix,
                      out_of_range, range_warning, response_bound)
from .scene import Scene


def offline_reduced(scene: Scene, opts: RunOptions, t_end: float) -> tuple[dict, dict, float]:
    """Reduced operators of every panel; K_G load cases only where the motion needs them."""
    from .progress import Stage

    t0 = time.perf_counter()
    reduced, cases = {}, {}
    with Stage("offline", len(scene.panels), enabled=not opts.quiet) as stage:
        for panel in scene.panels.values():
            stage.step(f"panel {panel.name}: mesh, modes, static solves, projections")
            active = active_scalars(scene, panel, t_end)
            cases[panel.name] = active if opts.model == "kg" else ()
            reduced[panel.name] = reduced_operators(panel, n_modes(panel, opts),
                                                    cases[panel.name], use_cache=opts.use_cache,
                                                    solver=opts.solver)
    return reduced, cases, time.perf_counter() - t0


@dataclass
class PanelRun:
    """One panel's online result on the run's output grid (the rows it reached)."""

    name: str
    steps: np.ndarray       # output step indices
    t: np.ndarray           # output times (s)
    q: np.ndarray           # (rows, n) modal coordinates
    monitors: np.ndarray    # (rows, 3 * monitors) monitor displacements, panel axes (m)
    clamp: np.ndarray       # (rows, 6) clamp force and moment on the frame (issue 12)
    stable: bool
    reason: str
    warnings: list
    dt: float
    stepping: dict | None = None   # accepted / rejected steps, smallest and largest step

    @property
    def t_reached(self) -> float:
        return float(self.t[-1]) if len(self.t) else 0.0

    def state(self) -> dict:
        """``summary.json``'s per-panel entry."""
        return {"stable": self.stable, "reason": self.reason, "t_reached": self.t_reached}


def _failure_reason(system: ReducedSystem, panel, traj, message: str) -> str:
    """Why a panel's integration stopped early (motion not finite, or growth)."""
    cause = traj.reason
    if traj.stop == "non-finite":
        t_bad = traj.t_failed
        with np.errstate(all="ignore"):
            motion_ok = all(np.isfinite(m).all() for m in system.motion_scalars(
                np.array([traj.final.t, t_bad])))
        if not motion_ok:
            cause = ("the prescribed motion is not finite (NaN or Inf) from "
                     f"t = {t_bad:.6g} s: check the frames' expressions")
        return str(NumericalError(panel.name, float(traj.final.t), cause))
    return message or (f"panel {panel.name}: response grows without bound ({cause}) "
                       "although the effective stiffness stays definite")


def stepping(traj) -> dict:
    """summary.json's per-panel step statistics (FORMULATION.md section 9)."""
    return {"steps": int(traj.accepted), "rejected_steps": int(traj.rejected),
            "smallest_step": float(traj.smallest_step), "largest_step": float(traj.largest_step)}


def integrate_panel(scene: Scene, panel, red, opts: RunOptions, t_end: float, dt: float,
                    rho_inf: float, every: int, rtol: float | None = None) -> PanelRun:
    """Online stage of one panel. It fails alone: with its stiffness indefinite and its
    response out of range (:func:`reduced.out_of_range`), or not finite, its rows end
    there (item: no meaningless result is called stable)."""
    system = ReducedSystem(red, scene, panel, with_kg=opts.model == "kg")
    check = definiteness(system, t_end)
    message = check.message(red.eigenvalues)
    warnings = [message] if message else []
    atol = default_atol(rtol, panel.length, red.mode_peak.max()) if rtol else None
    traj = integrate(system, t_end, dt, rho_inf=rho_inf, output_every=every,
                     bound=response_bound(red, panel), rtol=rtol, atol=atol)
    block = traj.d @ monitor_matrix(red, panel).T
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
        warning = range_warning(panel, float(np.abs(block).max()))
        warnings += [warning] if warning else []
    clamp = loads.reduced_clamp_loads(system, traj.t, traj.d, traj.v)
    bad = np.nonzero(~np.isfinite(clamp).all(axis=1))[0]
    if len(bad) and not traj.completed:     # the motion that stopped the run spoils the
        keep[bad[0]:] = False               # loads of its last rows: they end before it
    return PanelRun(panel.name, traj.step[keep], traj.t[keep], traj.d[keep], block[keep],
                    clamp[keep], stable, reason, warnings, traj.dt, stepping(traj))


def history_rows(scene: Scene, runs: list[PanelRun]) -> np.ndarray:
    """``history.csv``'s rows: every output step some panel reached, matched by step index
    (:func:`loads.history_table`)."""
    steps, index = np.unique(np.concatenate([r.steps for r in runs]), return_index=True)
    times = np.concatenate([r.t for r in runs])[index]
    return loads.history_table(scene, times, [(np.searchsorted(steps, r.steps), r.monitors,
                                               r.clamp) for r in runs])


def run_reduced(scene: Scene, opts: RunOptions) -> RunResult:
    """Offline and online stages of a reduced model; writes the run directory
    (:mod:`flexdyn.driver`) and ``modal_PANEL.npz`` (u = Phi q, ``flexdyn render``)."""
    setup = driver.begin(scene, opts)
    t_end, out = setup.t_end, setup.out
    reduced, cases, t_offline = offline_reduced(scene, opts, t_end)
    t0 = time.perf_counter()
    prepare_integrator()
    t_offline += time.perf_counter() - t0
    dt = opts.dt or scene.dt or default_dt(list(reduced.values()), t_end)
    check_step_count(scene, t_end, dt, "t_end")
    every = output_every(dt, t_end, opts.output_dt or scene.output_dt)

    t1 = time.perf_counter()
    runs = [integrate_panel(scene, p, reduced[p.name], opts, t_end, dt, setup.rho_inf, every,
                            setup.rtol) for p in scene.panels.values()]
    t_online = time.perf_counter() - t1

    data = history_rows(scene, runs)
    columns = output.monitor_columns(scene.panels.values()) + loads.load_columns(scene)
    driver.write_history(out, columns, data)
    warnings = [w for r in runs for w in r.warnings]
    for r in runs:      # modal_PANEL.npz: u = Phi q can be rebuilt later (flexdyn render)
        write_modal(out, reduced[r.name], r.t, r.q)
    if opts.fields:  # --fields: u = Phi q per panel (collective XDMF)
        from .fields import write_reduced_fields
        warnings += write_reduced_fields(scene, reduced, {r.name: (r.t, r.q) for r in runs},
                                         out, float(data[-1, 0]))
    summary = driver.summary_core(
        scene, opts.model, {r.name: r.state() for r in runs}, (t_offline, t_online),
        warnings=warnings, n_modes={p: r.n for p, r in reduced.items()}, dt=runs[0].dt,
        t_end=t_end, t_reached=float(data[-1, 0]) if len(data) else 0.0, rho_inf=setup.rho_inf,
        load_cases={p: list(c) for p, c in cases.items()})
    summary.update({
        "rtol": setup.rtol, "time_steps": {r.name: r.stepping for r in runs},
        "frequencies_hz": {p: r.frequencies_hz.tolist() for p, r in reduced.items()},
        "operators_from_cache": {p: r.from_cache for p, r in reduced.items()},
        **loads.summary_peaks(scene, columns, data),  # peaks, load_peaks, peak_drive_torque
    })
    return driver.finish(scene, opts, out, summary, columns, data)
