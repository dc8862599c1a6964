"""Stage 8: the full-order, geometrically nonlinear model (FORMULATION.md section 3).

Each panel's weak form (W) -- total Lagrangian, Green-Lagrange strain, St Venant-Kirchhoff,
with the moving-frame inertia (rigid, Euler, centrifugal and Coriolis terms on u) -- is
integrated in time with the generalized-alpha method (Chung & Hulbert 1993), in four parts
kept apart as DOLFINx keeps ``NonlinearProblem`` apart from ``NewtonSolver``:

- :mod:`flexdyn.fem.dynamic_problem`: the discrete problem (residual and Jacobian forms of (W) at the
  intermediate time, the Newmark relations ``newmark_update``);
- :mod:`flexdyn.fem.newton`: modified Newton (Jacobian reuse, statistics, convergence on the
  increment);
- :mod:`flexdyn.models.full_steps`: one panel's steps (step halving on Newton failure);
- :mod:`flexdyn.models.checkpoint`: ``checkpoint.npz`` and Ctrl-C handling.

This module is the run: panels are uncoupled and advance in lockstep on one time grid
t_k = k dt (a halved step keeps the grid, and with it the output times), or, with ``rtol``
(error-controlled steps, FORMULATION.md section 9), each panel steps on its own between
output times (:class:`flexdyn.models.full_steps.AdaptivePanelStepper`). A panel that fails stops
alone (empty cells after its last row); the clamp loads come from
:class:`flexdyn.models.full_loads.FullLoads`. The panels a dynamic frame carries step
together with it (:mod:`flexdyn.models.full_carrier`), at fixed or error-controlled steps,
and resume like the others.
"""

from __future__ import annotations

import math
import time
from contextlib import ExitStack
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
from mpi4py import MPI

from flexdyn.fem import compat
from flexdyn.kinematics import loads
from flexdyn.models.full_loads import FullLoads
from flexdyn import output
from flexdyn.models.checkpoint import (CHECKPOINT, CHECKPOINT_SECONDS, CHECKPOINT_STEPS,
                                       InterruptFlag, load_checkpoint_state, resume_options,
                                       trim_xdmf, write_checkpoint)
from flexdyn.errors import NumericalError
from flexdyn.timestep.alpha import GeneralizedAlpha
from flexdyn.timestep.grid import default_dt, step_count
from flexdyn.fem.modes import MonitorProbe, PanelModel, build_panel_model, solve_modes
from flexdyn.fem.newton import NewtonStats
from flexdyn.models import driver
from flexdyn.models.driver import RunOptions, RunResult, check_step_count, output_every
from flexdyn.input.scene import Scene
from flexdyn.kinematics import momentum
from flexdyn.kinematics.carrier import carrier_groups, state_columns
from flexdyn.kinematics.motion import frame_motion, motion_at, panel_motion
from flexdyn.progress import TimeProgress
from flexdyn.models.full_steps import AdaptivePanelStepper, LevelControl, PanelStepper


def default_full_dt(models: list[PanelModel], t_end: float, mode: int = 6) -> float:
    """``timestep.grid.default_dt`` of the highest ``mode``-th mode frequency of the panels (a
    twentieth of its period, at most t_end / 200)."""
    w_max = max((float(np.sqrt(max(solve_modes(model, mode).eigenvalues[-1], 0.0)))
                 for model in models), default=0.0)
    return default_dt(w_max, t_end)


@dataclass
class FullRun:
    """A full-order run's set-up: options, time grid, panels and their steppers."""

    scene: Scene
    opts: RunOptions
    comm: MPI.Comm
    out: Path
    coeffs: GeneralizedAlpha
    t_end: float
    dt: float
    n_steps: int
    every: int
    models: dict
    steppers: dict
    probes: dict
    clamp: FullLoads
    columns: list
    t_offline: float
    meta: dict | None = None
    prior: dict = field(default_factory=dict)
    control: LevelControl | None = None   # error-controlled: dt is the output interval
    dt0: float = 0.0                      # the nominal (fixed) or first (rtol) step
    carriers: list = field(default_factory=list)   # full_carrier.CarrierStepper per group

    @property
    def coupled(self) -> set:
        """The panels a torque-driven hinge carries (they step with it)."""
        return {p for c in self.carriers for p in c.steppers}

    @property
    def checkpoint_path(self) -> Path:
        return self.out / CHECKPOINT


def _setup(scene: Scene, opts: RunOptions, meta: dict | None, comm: MPI.Comm) -> FullRun:
    """Options resolved, panel models and steppers built (the offline stage)."""
    setup = driver.begin(scene, replace(opts, model="full"))
    t_end, rtol, out, rho_inf = setup.t_end, setup.rtol, setup.out, setup.rho_inf
    coeffs = GeneralizedAlpha.from_rho_inf(rho_inf)
    t0 = time.perf_counter()
    models = {p.name: build_panel_model(p, comm, opts.solver) for p in scene.panels.values()}
    dt_nominal = opts.dt or scene.dt or default_full_dt(list(models.values()), t_end)
    check_step_count(scene, t_end, dt_nominal, "t_end")
    n_steps = step_count(t_end, dt_nominal)
    dt = t_end / n_steps
    every = output_every(dt, t_end, opts.output_dt or scene.output_dt)
    opts = RunOptions(**{**asdict(opts), "model": "full", "dt": dt_nominal, "t_end": t_end,
                         "rho_inf": rho_inf, "out": out, "rtol": rtol})
    grid = (dt, n_steps, every, None) if rtol is None else _adaptive_grid(rtol, t_end, dt,
                                                                          n_steps, every)
    steppers = _steppers(models, coeffs, grid[3], dt)
    _release_operators(models)
    probes = {name: MonitorProbe(m) for name, m in models.items()}
    clamp = FullLoads(scene, steppers, grid[2] * grid[0])  # clamp loads (issue 12)
    columns = output.monitor_columns(scene.panels.values()) + loads.load_columns(scene)
    carriers = _carriers(scene, steppers, coeffs, clamp, grid[3], dt)
    columns += state_columns(scene) + (list(momentum.COLUMNS) if carriers else [])
    return FullRun(scene, opts, comm, out, coeffs, t_end, grid[0], grid[1], grid[2], models,
                   steppers, probes, clamp, columns, time.perf_counter() - t0, meta,
                   control=grid[3], dt0=dt, carriers=carriers)



def _carriers(scene: Scene, steppers: dict, coeffs, clamp: FullLoads,
              control: LevelControl | None, dt0: float) -> list:
    """One bordered stepper per dynamic frame (``full_carrier``), error-controlled with
    ``control``."""
    if not scene.dynamic_frames:
        return []
    from flexdyn.models.full_carrier import AdaptiveCarrierStepper, CarrierStepper

    carriers = [CarrierStepper(scene, g, steppers, coeffs) if control is None else
                AdaptiveCarrierStepper(scene, g, steppers, coeffs, control, dt0)
                for g in carrier_groups(scene)]
    for c in carriers:
        c.attach_reactions(clamp.reactions)
    clamp.carriers = carriers
    return carriers


def _adaptive_grid(rtol: float, t_end: float, dt: float, n_steps: int, every: int):
    """(output interval, output count, 1, LevelControl) of an error-controlled run: the
    fixed run's output times, steps up to t_end / 50 (at least the output interval)."""
    n_out = max(1, int(round(n_steps / every)))
    h_out = t_end / n_out
    max_level = max(0, math.floor(math.log2(t_end / 50 / h_out) + 1e-9))
    return h_out, n_out, 1, LevelControl(rtol, h_out, n_out, max_level)


def _release_operators(models: dict) -> None:
    """Free K_e and M once the steppers are built (they assemble their own Jacobians; the
    error control keeps M phi_i): each of the two holds ~4.5 kB per dof."""
    for m in models.values():
        for name in ("K", "M"):
            getattr(m, name).destroy()
            setattr(m, name, None)


def _steppers(models: dict, coeffs: GeneralizedAlpha, control: LevelControl | None,
              dt: float) -> dict:
    if control is None:
        return {name: PanelStepper(m, coeffs) for name, m in models.items()}
    return {name: AdaptivePanelStepper(m, coeffs, control, dt,
                                       modes=solve_modes(m, m.panel.n_modes))
            for name, m in models.items()}


def _start(run: FullRun) -> int:
    """The first step: 0 from rest (consistent accelerations), or the checkpoint's (its
    state and statistics loaded, the history and fields cut back to its time)."""
    if run.meta is None:
        for name, st in run.steppers.items():
            if name not in run.coupled:
                st.initial_acceleration(motion_at(run.scene, st.panel, 0.0)[0])
        for c in run.carriers:
            c.initial_acceleration()
        return 0
    meta, comm = run.meta, run.comm
    load_checkpoint_state(run.checkpoint_path, comm, meta, run.steppers, run.carriers)
    run.prior = meta.get("stats", {})
    for name, st in run.steppers.items():
        for k, v in run.prior.get("newton", {}).get(name, {}).items():
            setattr(st.stats, k, v)
    output.truncate_history(run.out / "history.csv", float(meta["t"]))
    if comm.rank == 0:
        for name in run.steppers:
            trim_xdmf(run.out / f"fields_{name}.xdmf", float(meta["t"]))
    comm.Barrier()
    return int(meta["step"])


FIELD_FRAMES = 100   # field steps a full run writes at most, unless --fields asks for all


def field_stride(n_rows: int, every_row: bool) -> int:
    """Write the field at every k-th history row: 1 with ``--fields``, else enough for at
    most FIELD_FRAMES steps (an XDMF step costs ~10 ms on the paper's plate, its HDF5 write
    and XML rewrite: half of the online time with one per step, bench/bench_full_profile.py;
    a GIF of ``flexdyn render`` uses 40). The last row always has one."""
    return 1 if every_row else max(1, math.ceil(n_rows / FIELD_FRAMES))


class _Recorder:
    """The run's outputs at the output times: history rows (monitors, clamp loads, drive
    torques) and field steps; the panels that failed (name -> reason) and the time of each
    panel's last row."""

    def __init__(self, run: FullRun):
        self.run = run
        self.failed = dict(run.prior.get("failed", {}))
        self.last_row = dict(run.prior.get("last_row", {}))
        self.writer = output.HistoryWriter(run.out / "history.csv", run.columns,
                                           append=run.meta is not None)
        self.xdmf = {name: self._open_fields(name, m) for name, m in run.models.items()}
        self.n_rows = max(1, int(round(run.n_steps / run.every)))
        self.field_every = field_stride(self.n_rows, run.opts.fields)
        self.invariants = {}
        if run.carriers:
            from flexdyn.models.full_invariants import PanelInvariants
            self.invariants = {n: PanelInvariants(st) for n, st in run.steppers.items()}

    def _open_fields(self, name: str, model: PanelModel):
        # HDF5 files of a killed run are usually unreadable, so a resumed run writes its
        # fields to a new file named after the time it resumes from.
        meta = self.run.meta
        stem = f"fields_{name}" if meta is None else f"fields_{name}.from-{meta['t']:.6g}s"
        f = compat.xdmf_file(self.run.comm, str(self.run.out / f"{stem}.xdmf"), "w")
        f.write_mesh(model.pmesh.mesh)
        return f, compat.function(compat.linear_space_for_output(model.pmesh.mesh), name="u")

    def all_failed(self) -> bool:
        return len(self.failed) == len(self.run.steppers)

    def _load_row(self, t: float) -> np.ndarray:
        # a panel whose loads are not finite here (its motion is not) stops at this time
        while True:
            try:
                return self.run.clamp.row(t, stopped=self.failed)
            except NumericalError as exc:
                self.failed[exc.panel] = str(exc)

    def record(self, t: float) -> None:
        """One row at time t; a panel that has stopped gets empty cells (NaN) and no more
        field steps."""
        loads_row = self._load_row(t)
        if self.all_failed():
            return
        steppers, probes = self.run.steppers, self.run.probes
        row = np.concatenate([np.full(3 * len(st.panel.monitors), np.nan) if n in self.failed
                              else probes[n].values(st.u) for n, st in steppers.items()]
                             + [loads_row, self._carrier_row(), self._invariants_row(t)])
        self.writer.append(np.array([t]), row[None, :])
        for name in steppers.keys() - self.failed.keys():
            self.last_row[name] = t
        row_index = int(round(t / (self.run.dt * self.run.every)))
        if row_index % self.field_every == 0 or row_index == self.n_rows:
            self._write_fields(t)

    def _carrier_row(self) -> np.ndarray:
        """The dynamic frames' state columns at the row's time (the records
        ``FullLoads`` made for the row's loads)."""
        from flexdyn.kinematics.carrier import record_row

        records = self.run.clamp.carrier_records
        return np.concatenate([record_row(records[c.frame]) for c in self.run.carriers]
                              + [np.zeros(0)])

    def _invariants_row(self, t: float) -> np.ndarray:
        """``system.H1..3`` and ``system.energy`` at the row's time (a run with a dynamic
        frame; nothing otherwise): the panels' functionals and the frames' rigid bodies."""
        if not self.invariants:
            return np.zeros(0)
        scene, states = self.run.scene, self.run.clamp.carrier_states
        row = np.zeros(4)
        for name, inv in self.invariants.items():
            m = panel_motion(scene, scene.panels[name], np.array([t]), states)
            row += inv.values(m, scene.gravity)
        for name, frame in scene.frames.items():
            if frame.is_rigid_body:
                m = frame_motion(scene, name, np.array([t]), states)
                row[:3] += momentum.frame_momentum(frame, m)[0]
                row[3] += momentum.frame_energy(frame, m, scene.gravity)[0]
        return row

    def _write_fields(self, t: float) -> None:
        """A field step at t of every panel still running."""
        for name, (f, w) in self.xdmf.items():
            if name not in self.failed:
                compat.interpolate(w, self.run.steppers[name].u)
                compat.write_xdmf_function(f, w, t)

    def close(self) -> None:
        self.writer.close()
        for f, _ in self.xdmf.values():
            f.close()


class _Clock:
    """Online wall time (with a resumed run's earlier share) and checkpoint timing."""

    def __init__(self, run: FullRun, step0: int):
        self.prior = float(run.prior.get("online", 0.0))
        self.start = time.perf_counter()
        self.last_ckpt_time, self.last_ckpt_step = self.start, step0

    def online(self) -> float:
        return self.prior + (time.perf_counter() - self.start)

    def checkpoint_due(self, comm: MPI.Comm, step: int, final: bool) -> bool:
        now = comm.bcast(time.perf_counter(), root=0)
        due = (now - self.last_ckpt_time >= CHECKPOINT_SECONDS
               or step - self.last_ckpt_step >= CHECKPOINT_STEPS or final)
        if due:
            self.last_ckpt_time, self.last_ckpt_step = now, step
        return due


def _stats(run: FullRun, rec: _Recorder, clock: _Clock) -> dict:
    """The statistics a checkpoint keeps (restored by :func:`_start`)."""
    return {"newton": {n: asdict(st.stats) for n, st in run.steppers.items()},
            "online": clock.online(), "failed": rec.failed, "last_row": rec.last_row}


def _checkpoint(run: FullRun, rec: _Recorder, clock: _Clock, step: int, t: float) -> None:
    write_checkpoint(run.checkpoint_path, run.comm, run.scene, run.opts, step, t, run.dt,
                     run.steppers, _stats(run, rec, clock), run.carriers)


def _step_all(run: FullRun, rec: _Recorder, k: int, motions: dict, k0: int) -> None:
    """Step k of every panel still running; a panel whose step fails stops alone, the
    panels a torque-driven hinge carries all together."""
    for name, st in run.steppers.items():
        if name in rec.failed or name in run.coupled:
            continue
        try:
            st.advance(k * run.dt, run.dt, motions[name][k - k0], run.scene)
        except NumericalError as exc:
            rec.failed[name] = str(exc)
    for c in run.carriers:
        _carrier_step(rec, c, lambda: c.advance(k * run.dt, run.dt))


def _carrier_step(rec: _Recorder, carrier, advance) -> None:
    """``advance()`` a carrier group still running; its failure stops all its panels."""
    if carrier.group.panels[0] in rec.failed:
        return
    try:
        advance()
    except NumericalError as exc:
        rec.failed.update({p: str(exc) for p in carrier.group.panels})


def _march(run: FullRun, rec: _Recorder, clock: _Clock, step: int, flag: InterruptFlag,
           progress: "TimeProgress", chunk: int = 256) -> int:
    """Fixed steps from ``step`` to the end, with outputs and checkpoints; returns the last
    step completed. KeyboardInterrupt (after the step) when Ctrl-C was pressed."""
    dt, n_steps = run.dt, run.n_steps
    while step < n_steps and not rec.all_failed():
        k0, k1 = step, min(n_steps, step + chunk)
        t_mid = (np.arange(k0, k1) + (1 - run.coeffs.alpha_f)) * dt
        motions = {n: motion_at(run.scene, st.panel, t_mid) for n, st in run.steppers.items()
                   if n not in run.coupled}
        for k in range(step, k1):
            _step_all(run, rec, k, motions, k0)
            step = k + 1
            if rec.all_failed():
                break
            t = step * dt
            progress.update(t)
            if step % run.every == 0 or step == n_steps:
                rec.record(t)
                if clock.checkpoint_due(run.comm, step, step == n_steps):
                    _checkpoint(run, rec, clock, step, t)
            if flag.requested():         # after the step's row: a resumed run goes on from it
                raise _Interrupted(step)
    return step


def _march_adaptive(run: FullRun, rec: _Recorder, clock: _Clock, i: int, flag: InterruptFlag,
                    progress: "TimeProgress") -> int:
    """Error-controlled steps from output ``i`` to the end, each panel on its own between
    output times; outputs inside a longer step are interpolated. Checkpoints (and Ctrl-C)
    at the outputs that every running panel's steps end on."""
    c = run.control
    while i < c.n_out and not rec.all_failed():
        i += 1
        target = i * c.ticks(0)
        running = [(n, st) for n, st in run.steppers.items()
                   if n not in rec.failed and n not in run.coupled]
        for name, st in running:
            try:
                st.advance_to(target, run.scene)
            except NumericalError as exc:
                rec.failed[name] = str(exc)
        for cs in run.carriers:
            _carrier_step(rec, cs, lambda: cs.advance_to(target))
        if rec.all_failed():
            break
        t = i * run.dt
        progress.update(t)
        running = [st for n, st in running if n not in rec.failed] + [
            cs for cs in run.carriers if cs.group.panels[0] not in rec.failed]
        with ExitStack() as stack:
            for st in running:
                stack.enter_context(st.state_at(target))
            rec.record(t)
        if any(st.tick != target for st in running):
            continue
        if flag.requested():
            raise _Interrupted(i)
        if clock.checkpoint_due(run.comm, i, i == c.n_out):
            _checkpoint(run, rec, clock, i, t)
    return i


class _Interrupted(KeyboardInterrupt):
    """Ctrl-C between steps; ``step`` is the last completed step."""

    def __init__(self, step: int):
        super().__init__(step)
        self.step = step


def _online(run: FullRun, step0: int) -> tuple[_Recorder, float, str, bool]:
    """The online stage: the steps, outputs and checkpoints. Returns the recorder, the
    online wall time, the interruption's reason and whether Ctrl-C stopped the run."""
    rec = _Recorder(run)
    clock = _Clock(run, step0)
    if run.meta is None:
        rec.record(0.0)
    progress = TimeProgress(not run.opts.quiet, run.t_end)
    progress.begin(step0 * run.dt)
    reason, interrupted = "", False
    try:
        with InterruptFlag(run.comm) as flag:
            march = _march if run.control is None else _march_adaptive
            march(run, rec, clock, step0, flag, progress)
    except _Interrupted as exc:
        t = exc.step * run.dt
        interrupted, reason = True, f"interrupted at t = {t:.6g} s"
        try:
            _checkpoint(run, rec, clock, exc.step, t)
        except Exception:  # noqa: BLE001  (keep the last good checkpoint)
            pass
    finally:
        progress.end()
        rec.close()
    return rec, clock.online(), reason, interrupted


def _newton_summary(steppers: dict) -> dict:
    """summary.json's ``newton``: totals over the panels and per panel."""
    totals = NewtonStats()
    for st in steppers.values():
        for k in ("iterations", "jacobian_factorizations", "step_cuts", "steps"):
            setattr(totals, k, getattr(totals, k) + getattr(st.stats, k))
    return {"iterations": totals.iterations,
            "jacobian_factorizations": totals.jacobian_factorizations,
            "step_cuts": totals.step_cuts, "steps": totals.steps,
            "per_panel": {n: asdict(st.stats) for n, st in steppers.items()}}


def _panel_summary(name: str, rec: _Recorder) -> dict:
    """summary.json's ``panels`` entry: outcome and time reached."""
    return {"stable": name not in rec.failed, "reason": rec.failed.get(name, ""),
            "t_reached": rec.last_row.get(name, 0.0)}


def _step_summary(st: PanelStepper) -> dict:
    """summary.json's ``time_steps`` entry of a panel: accepted and rejected steps and the
    extreme step sizes."""
    s = st.stats
    return {"steps": s.steps, "rejected_steps": s.rejected_steps,
            "smallest_step": s.smallest_step, "largest_step": s.largest_step}


def _summary(run: FullRun, rec: _Recorder, t_online: float, reason: str,
             data: np.ndarray) -> dict:
    """summary.json of a full-order run (README, "What a run writes")."""
    steppers, failed = run.steppers, rec.failed
    summary = driver.summary_core(
        run.scene, "full", {n: _panel_summary(n, rec) for n in steppers},
        (run.t_offline, t_online),
        warnings=[m for st in steppers.values() for m in st.retry_messages], n_modes={},
        dt=run.dt if run.control is None else run.dt0, t_end=run.t_end,
        t_reached=float(data[-1, 0]) if len(data) else 0.0, rho_inf=run.opts.rho_inf,
        load_cases={})
    reason = "; ".join([failed[n] for n in steppers if n in failed] + [reason] * bool(reason))
    summary.update({
        "stable": not reason, "reason": reason, "rtol": run.opts.rtol,
        "time_steps": {n: _step_summary(st) for n, st in steppers.items()},
        "n_dofs": {n: m.n_dofs for n, m in run.models.items()},
        **loads.summary_peaks(run.scene, run.columns, data),  # peaks, load_peaks, torques
        "newton": _newton_summary(steppers),
        "linear_solver": {n: st.newton.method for n, st in steppers.items()},
        "mpi_processes": run.comm.size, "resumed": run.meta is not None,
        "field_every": rec.field_every,
    })
    if run.carriers and data is not None and len(data):
        summary.update(_invariant_drifts(run.scene, run.columns, data))
    return summary


def _invariant_drifts(scene: Scene, columns: list, data: np.ndarray) -> dict:
    """summary.json's ``angular_momentum`` and ``energy`` of a run with dynamic frames: their
    change over the rows nothing is applied to the frames (``kinematics.momentum.drift``)."""
    from flexdyn.kinematics.carrier import applied_loads, recorded_from_history

    free = momentum.free_rows(applied_loads(scene, recorded_from_history(scene, columns, data)))
    H = data[:, [1 + columns.index(c) for c in momentum.COLUMNS[:3]]]
    E = data[:, [1 + columns.index(momentum.COLUMNS[3])]]
    return {"angular_momentum": momentum.drift(H, free), "energy": momentum.drift(E, free, "E0")}


def run_full(scene: Scene, opts: RunOptions, resume: Path | None = None) -> RunResult:
    """Full-order nonlinear run of every panel; writes the run directory like ``driver.run_model``
    plus ``fields_PANEL.xdmf`` and ``checkpoint.npz`` (resume with ``resume=DIR``)."""
    comm = MPI.COMM_WORLD
    meta = None
    if resume is not None:
        opts, meta, _ = resume_options(scene, opts, resume, comm)
    run = _setup(scene, opts, meta, comm)
    step0 = _start(run)
    rec, t_online, reason, interrupted = _online(run, step0)
    data = output.read_history(run.out / "history.csv")[1] if comm.rank == 0 else None
    data = comm.bcast(data, root=0)
    result = driver.finish(scene, run.opts, run.out, _summary(run, rec, t_online, reason, data),
                           run.columns, data)
    if interrupted:
        raise KeyboardInterrupt
    return result
