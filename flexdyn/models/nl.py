"""Stage 7b: the nonlinear reduced model ``nl`` in time (FORMULATION.md section 5).

On the enriched basis of :mod:`flexdyn.models.nl_basis` (V^T M V = I) each panel obeys

    q'' + G(t) q' + [K + K_alpha(t) + K_omega(t)] q + B(q, q) + C(q, q, q) = Q(t),

the inertia of (W) projected exactly (it is linear in u) and the St Venant-Kirchhoff
internal force exactly cubic, with no separate K_G: the centrifugal stiffening is
2 B(q_static, .) acting on the static-correction coordinates.

Method (why this one). The m^4 cost of C(q, q, q) is beaten by keeping m small rather than
by approximating the force: a Galerkin projection on a compact basis (n modes + the few
static corrections the motion needs + about ten modal derivatives, coupling the mode the
loads bend most with those correcting its shape; m = 19 for the spin-up beam, 31 for the
paper's plate) keeps the force exact, its small-amplitude limit kg's (same modes, loads
and stiffening), and needs no training runs. Implicit condensation (ICE/STEP) needs fitted
static load cases and drops the moving-frame inertia (Coriolis, spin softening) of the
condensed membrane coordinates; a quadratic manifold turns the cubic force into a quintic
one; ECSW needs training snapshots and element-level kernels written outside UFL.
Online (``timestep.cubic``): generalized-alpha (Chung & Hulbert 1993) with the balance at
t_{n+1-alpha_f} exactly as the full model (``stepper.PanelStepper``), full Newton on the
small dense system, all in one numba-compiled loop, C contracted over its packed pairs. The
step is controlled by the one error control of every model (``timestep.control``;
FORMULATION.md section 9), unless a fixed dt is given; outputs are cubic Hermite
interpolants at the output times. A step whose Newton iteration fails is cut (to a
quarter, or halved on a fixed grid). The motion is sampled once on a fine uniform grid
(exact values, ``motion.panel_motion``) and interpolated by 4-point Lagrange in the loop,
so no Python runs per step.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from flexdyn.kinematics import loads
from flexdyn import output
from flexdyn.models.driver import Offline, PanelTrajectory, RunOptions, Setup, n_modes, output_every
from flexdyn.errors import NumericalError
from flexdyn.kinematics.motion import MotionScalars, active_scalars, not_finite_cause, panel_motion
from flexdyn.models.nl_basis import BasisOptions, NonlinearBasis, nonlinear_operators
from flexdyn.models.modal_system import RUNAWAY, monitor_matrix, range_warning
from flexdyn.input.scene import Panel, Scene
from flexdyn.kinematics.carrier import carrier_groups
from flexdyn.timestep.alpha import GeneralizedAlpha
from flexdyn.timestep.control import default_atol
from flexdyn.timestep.cubic import CFG, N_STATS, pack, prepare, run_panel
from flexdyn.timestep.grid import step_count
from flexdyn.timestep.table import interpolate_rows


@dataclass(frozen=True)
class StepControl:
    """Time-step and Newton settings of the nl model.

    Attributes
    ----------
    tolerance
        rtol of adaptive steps: the one error control of ``timestep.control`` (a global
        error of about rtol relative to the response; atol its ``default_atol``).
    newton_rtol
        Newton converges when |dq| <= newton_rtol |q| (+ a tiny absolute floor).
    max_iterations
        Newton iterations per attempt before the step is cut.
    max_cuts
        Consecutive step cuts before the run is reported failed.
    dt_max_fraction
        Largest adaptive step as a fraction of t_end.
    stop_on_indefinite
        Stop (NumericalError) where the effective tangent stiffness loses definiteness:
        the panel buckles, and the basis, built about the undeformed panel, does not
        follow a post-buckled state. False only warns, as ``kg`` does.
    definiteness_window
        Buckling is judged on the effective tangent stiffness averaged over this time (s;
        an exponential moving average from the undeformed panel's K), default 1 / omega_1
        of the basis's lowest mode: a stiffness that is indefinite for less than that, or
        modulated much faster (the ringing centrifugal stretch of a spin started at full
        speed from rest), acts through its mean, and an unstable mode of it grows by less
        than a factor e. 0 judges every step's stiffness.
    """

    tolerance: float = 1e-3
    newton_rtol: float = 1e-9
    max_iterations: int = 25
    max_cuts: int = 12
    dt_max_fraction: float = 0.01
    stop_on_indefinite: bool = True
    definiteness_window: float | None = None


DEFINITENESS = 1e-9  # eigenvalues below -1e-9 lambda_1 count as a loss of definiteness


@dataclass
class LoopResult:
    """Output of one panel's nl run: q at the output times, and how the run went."""

    t: np.ndarray                # (rows,)
    q: np.ndarray                # (rows, m)
    completed: bool
    t_reached: float
    error: NumericalError | None
    warnings: list
    stats: dict
    v: np.ndarray | None = None  # (rows, m) velocities at the output times
    a: np.ndarray | None = None  # (rows, m) accelerations (generalized-alpha, interpolated)


class NonlinearPanel:
    """One panel's nl equations (module docstring) for a scene's motion."""

    def __init__(self, basis: NonlinearBasis, scene: Scene, panel: Panel):
        self.basis, self.scene, self.panel = basis, scene, panel
        b = basis
        rayleigh = panel.damping.alpha * np.eye(b.m) + panel.damping.beta * b.stiffness
        prestress = -panel.damping.beta * b.geometric
        damping = (np.concatenate([rayleigh[None], prestress]) if np.any(prestress)
                   else rayleigh[None])
        loads = (np.concatenate([b.load, b.applied_load]) if len(b.applied_names)
                 else b.load)                    # the 12 motion scalars', then the applied
        self.ops = tuple(np.ascontiguousarray(x, dtype=float) for x in
                         (b.stiffness, b.gyroscopic, b.coupling, b.spin, loads, damping))
        self.B, self.C = b.quadratic, b.cubic
        self.packed = pack(self.B, self.C)
        self.q_scale = float(panel.length / max(b.mode_peak.max(), 1e-300))

    kernel = "nl"        # its row kernel in ``models.coupled_hinge``

    def kernel_operators(self) -> tuple:
        """The arrays of :meth:`balance` for a compiled residual (``models.coupled_hinge``):
        the linear operators of ``cubic.linear_operators``, B and C packed
        (``cubic.pack``), the Kelvin-Voigt beta."""
        return (*self.ops, *self.packed, float(self.panel.damping.beta))

    def monitor_matrix(self) -> np.ndarray:
        """(3 * monitors, m): monitor displacement components (panel axes) from q."""
        return monitor_matrix(self.basis.monitor_modes, self.panel, self.basis.m)

    def _sample(self, t: np.ndarray) -> np.ndarray:
        """The compiled loop's table rows at t: the motion (``MotionScalars.VECTOR``), then
        the applied loads' histories f_l(t) (FORMULATION.md section 12)."""
        with np.errstate(all="ignore"):
            grid = panel_motion(self.scene, self.panel, t).vector()
            if len(self.basis.applied_names):
                from flexdyn.input.attached import unit_functions

                grid = np.hstack([grid, unit_functions(self.panel, self.basis.applied_names,
                                                       t)])
        return grid

    def motion_grid(self, t_end: float, h_min: float, tol: float = 1e-6,
                    coarse: int = 500) -> tuple[np.ndarray, float]:
        """(a_O, alpha, omega) of the panel at t = k gh (exact values, ``motion``), with gh
        halved from t_end / ``coarse`` until 4-point Lagrange interpolation reproduces the
        midpoints to ``tol`` relative, or gh reaches h_min (a non-smooth motion). Each
        halving evaluates only the new midpoints; a motion that stops being finite is
        refined up to there (the loop stops at it)."""
        count = coarse
        grid = self._sample(t_end / count * np.arange(count + 4))
        while True:
            gh = t_end / count
            ok = np.isfinite(grid).all(axis=1)
            finite = len(grid) if ok.all() else int(np.argmin(ok))
            if gh <= h_min or finite < 4:
                return np.ascontiguousarray(grid), gh
            mid = self._sample(gh * (np.arange(count + 3) + 0.5))
            rows = np.arange(min(count + 1, finite - 3)) + 0.5
            x = interpolate_rows(grid[:finite], 0.0, 1.0, rows)
            scale = np.abs(grid[:finite]).max(axis=0)
            if (np.abs(x - mid[:len(rows)]) <= tol * scale + 1e-300).all():
                return np.ascontiguousarray(grid), gh
            finer = np.empty((2 * count + 7, grid.shape[1]))
            finer[0::2], finer[1::2] = grid, mid
            grid, count = finer[:2 * count + 4], 2 * count

    def balance(self, omega: np.ndarray, s: np.ndarray, q: np.ndarray, q_dot: np.ndarray,
                q_ddot: np.ndarray) -> tuple:
        """(E, dE/dq_dot, dE/dq) of the equations (module docstring) at one row of motion
        (``coupled.PanelEquations``), as the compiled loop forms them: the Kelvin-Voigt
        damping beta K_t(q) q_dot with the tangent's q-derivative left out of dE/dq."""
        K, G, S, W, Qc, D = self.ops
        Kl = (K + np.tensordot(s[MotionScalars.ALPHA], S, axes=1)
              + np.tensordot(s[MotionScalars.PRODUCTS], W, axes=1))
        Cg = np.tensordot(omega, G, axes=1) + D[0]
        if len(D) > 1:
            Cg = Cg + np.tensordot(s[:len(D) - 1], D[1:], axes=1)
        Bq = self.B @ q
        Cqq = (self.C @ q) @ q
        Kt = 2.0 * Bq + 3.0 * Cqq
        damping = Cg + self.panel.damping.beta * Kt
        E = q_ddot + damping @ q_dot + Kl @ q + (Bq + Cqq) @ q - s @ Qc
        return E, damping, Kl + Kt

    def strain_energy(self, q: np.ndarray) -> np.ndarray:
        """(rows,) 1/2 q^T K q + 1/3 q . B(q, q) + 1/4 q . C(q, q, q): the exact St
        Venant-Kirchhoff strain energy on the basis (its gradient is the internal force)."""
        Kq = q @ self.basis.stiffness.T
        Bqq, Cqqq = np.empty_like(q), np.empty_like(q)
        for rows in np.array_split(np.arange(len(q)), max(1, len(q) // 64)):
            x = q[rows]                     # one contraction at a time, by BLAS
            Bqq[rows] = np.einsum("tij,tj->ti", np.tensordot(x, self.B, axes=(1, 2)), x)
            Cx = np.einsum("tijk,tk->tij", np.tensordot(x, self.C, axes=(1, 3)), x)
            Cqqq[rows] = np.einsum("tij,tj->ti", Cx, x)
        return (q * (0.5 * Kq + Bqq / 3 + Cqqq / 4)).sum(1)

    @property
    def n(self) -> int:
        return self.basis.m

    @property
    def red(self):
        return self.basis

    def effective_stiffness(self, t: float, q: np.ndarray) -> np.ndarray:
        """Symmetric part of K + K_alpha + K_omega + 2 B(q, .) + 3 C(q, q, .) at time t."""
        mo = panel_motion(self.scene, self.panel, np.array([t]))
        s = mo.scalars()[0]
        K, _, S, W, _, _ = self.ops
        Keff = (K + np.einsum("k,kij->ij", s[MotionScalars.ALPHA], S)
                + np.einsum("p,pij->ij", s[MotionScalars.PRODUCTS], W)
                + 2 * np.einsum("ijk,k->ij", self.B, q)
                + 3 * np.einsum("ijkl,k,l->ij", self.C, q, q))
        return 0.5 * (Keff + Keff.T)

    def integrate(self, t_end: float, out_t: np.ndarray, dt: float | None, rho_inf: float,
                  control: StepControl = StepControl()) -> LoopResult:
        """Run from rest at t = 0 to t_end: fixed steps ``dt``, or adaptive when None."""
        prepare()
        coef = GeneralizedAlpha.from_rho_inf(rho_inf)
        w_max = float(np.sqrt(max(self.basis.eigenvalues.max(), 0.0)))
        w_min = float(np.sqrt(max(self.basis.eigenvalues.min(), 1e-300)))
        grid, gh = self.motion_grid(t_end, 2 * np.pi / w_max / 20 if w_max > 0 else t_end)
        dt_max = control.dt_max_fraction * t_end
        step = dt if dt else min(dt_max, 2 * np.pi / w_min / 200)
        D, V, A = (np.full((len(out_t), self.basis.m), np.nan) for _ in range(3))
        stats, indef = np.zeros(N_STATS), np.zeros((2, self.basis.m))
        cfg = {"t_end": t_end, "dt": step, "adaptive": dt is None, "tolerance": control.tolerance,
               "floor": default_atol(control.tolerance, self.panel.length,
                                     float(self.basis.mode_peak.max())),
               "dt_min": dt * 2.0 ** -control.max_cuts * 0.99 if dt else 1e-10 * dt_max,
               "dt_max": dt_max, "rtol": control.newton_rtol, "atol": 1e-13 * self.q_scale,
               "max_iterations": control.max_iterations, "max_cuts": control.max_cuts,
               "bound": RUNAWAY * self.q_scale,
               "shift": DEFINITENESS * float(self.basis.eigenvalues.min()),
               "stop_indefinite": control.stop_on_indefinite,
               "kv": self.panel.damping.beta,
               "window": self._window(control), "norm_coordinates": self.basis.n_modes}
        run_panel(grid, gh, self.ops, self.packed,
             np.array([coef.alpha_m, coef.alpha_f, coef.beta, coef.gamma]),
             np.array([float(cfg[k]) for k in CFG]), np.asarray(out_t, float), D, V, A, stats,
             indef)
        return self._trajectory(out_t, (D, V, A), stats, indef, grid, gh, dt, control)

    def _trajectory(self, out_t, DVA, stats, indef, grid, gh, dt, control) -> LoopResult:
        status, t_last = int(stats[0]), float(stats[1])
        rows = int(stats[9])
        info = {"adaptive": dt is None, "tolerance": control.tolerance if dt is None else None,
                "steps": int(stats[2]), "rejected": int(stats[3]), "step_cuts": int(stats[4]),
                "newton_iterations": int(stats[5]),
                "dt_min": float(stats[7]) if stats[2] else None,
                "dt_max": float(stats[8]) if stats[2] else None,
                "dt_mean": t_last / stats[2] if stats[2] else None, "motion_grid_dt": gh}
        warnings, definiteness = [], ""
        info["time_indefinite"] = float(stats[11])
        if status == 4 or stats[14] >= 0:         # the averaged stiffness: buckling
            definiteness = self._definiteness(float(stats[12]), float(stats[13]), indef[1])
            if status != 4:
                warnings.append(f"panel {self.panel.name}: {definiteness}")
        elif stats[6] >= 0:
            warnings.append(self._transient_warning(stats, indef[0], control))
        error = None
        if status:
            error = NumericalError(self.panel.name, t_last,
                                   self._cause(status, t_last, grid, gh, control, definiteness))
        D, V, A = (X[:rows] for X in DVA)
        return LoopResult(np.asarray(out_t[:rows], float), D, status == 0, t_last,
                               error, warnings, info, V, A)

    def _definiteness(self, t: float, t_mid: float, q: np.ndarray,
                      buckling: bool = True) -> str:
        lam, vec = np.linalg.eigh(self.effective_stiffness(t_mid, q))
        coord = int(np.argmax(np.abs(vec[:, 0])))
        where = (f"from t = {t:.4g} s (lowest eigenvalue {lam[0]:.4g} (rad/s)^2, mostly "
                 f"{self.coordinate_name(coord)})")
        if buckling:
            return (f"the effective tangent stiffness loses definiteness {where}: the "
                    "motion-induced loads overcome the deformed panel's stiffness (buckling)")
        return f"the effective tangent stiffness was indefinite {where}"

    def _window(self, control: StepControl) -> float:
        """StepControl.definiteness_window, default 1 / omega_1."""
        if control.definiteness_window is not None:
            return control.definiteness_window
        return 1.0 / float(np.sqrt(max(self.basis.eigenvalues.min(), 1e-300)))

    def _transient_warning(self, stats: np.ndarray, q: np.ndarray,
                           control: StepControl) -> str:
        """The warning of a run whose stiffness was indefinite at times, but not on
        average over the definiteness window."""
        text = self._definiteness(float(stats[6]), float(stats[10]), q, buckling=False)
        return (f"panel {self.panel.name}: {text}, for {float(stats[11]):.3g} s in all, but "
                f"not on average over {self._window(control):.3g} s (1 / omega_1): a "
                "transient or a fast modulation (e.g. the ringing centrifugal stretch of a "
                "spin started abruptly), not counted as buckling")

    def coordinate_name(self, j: int) -> str:
        n = self.basis.n_modes
        return f"mode {j + 1}" if j < n else f"enrichment vector {j - n + 1}"

    def _cause(self, status, t_last, grid, gh, control, definiteness) -> str:
        """Why the run stopped (status of the compiled loop)."""
        if status == 2:
            bad = np.nonzero(~np.isfinite(grid).all(axis=1))[0]
            t_bad = gh * bad[0] if len(bad) else t_last
            return not_finite_cause(t_bad)
        if status == 4:
            return (definiteness + "; the nl basis, built about the undeformed panel, does "
                    "not follow a post-buckled state")
        if status == 3:
            cause = (f"response grows without bound (a modal amplitude exceeds {RUNAWAY:g} "
                     "panel lengths)")
        else:
            cause = (f"Newton did not converge (at most {control.max_iterations} iterations "
                     f"per attempt) even after {control.max_cuts} consecutive step cuts")
        return cause + (f"; {definiteness}" if definiteness else "")


# --- a run of the scene ----------------------------------------------------------------------


def offline(scene: Scene, opts: RunOptions, setup: Setup) -> Offline:
    """The nl operators of every panel, with the static corrections its motion needs."""
    from flexdyn.progress import Stage

    options = BasisOptions.of_run(opts)
    bases, cases = {}, {}
    with Stage("offline", len(scene.panels), enabled=not opts.quiet) as stage:
        for panel in scene.panels.values():
            stage.step(f"panel {panel.name}: mesh, modes, enrichment, tensors")
            with np.errstate(all="ignore"):     # a non-finite motion is reported online
                cases[panel.name] = active_scalars(scene, panel, setup.t_end)
            bases[panel.name] = nonlinear_operators(panel, n_modes(panel, opts), cases[panel.name],
                                                    options, use_cache=opts.use_cache,
                                                    solver=opts.solver)
    prepare()
    if scene.dynamic_frames:
        from flexdyn.models.hinge_loop import prepare as prepare_coupled

        prepare_coupled()
    return Offline(bases, cases, {p: b.n_modes for p, b in bases.items()})


def output_times(t_end: float, dt: float | None, output_dt: float | None) -> np.ndarray:
    """Output times: on the step grid with a fixed dt (``run.output_every``), else every
    ``output_dt`` (default t_end / 2000); t = 0 and t_end always."""
    if dt:
        steps = step_count(t_end, dt)
        h = t_end / steps
        every = output_every(h, t_end, output_dt)
        t = h * np.arange(0, steps, every)
    else:
        interval = output_dt or t_end / 2000
        t = np.arange(0.0, t_end * (1 - 1e-12), interval)
    return np.append(t, t_end)


def _fixed_dt(scene: Scene, opts: RunOptions, setup: Setup) -> float | None:
    """The fixed step, or None for adaptive steps: adaptive unless a dt is given without
    ``--rtol`` (or the scene's ``rtol``)."""
    return None if setup.rtol is not None else (opts.dt or scene.dt)


def online(scene: Scene, opts: RunOptions, setup: Setup, off: Offline) -> dict:
    """Every panel's trajectory, at fixed steps or at the tolerance of ``--rtol`` or the
    scene's ``rtol`` (else ``StepControl``'s); a failed panel (Newton, runaway, non-finite
    motion) keeps the rows it reached, its NumericalError text the reason."""
    control = StepControl() if setup.rtol is None else StepControl(tolerance=setup.rtol)
    dt = _fixed_dt(scene, opts, setup)
    times = output_times(setup.t_end, dt, opts.output_dt or scene.output_dt)
    runs = {}
    for group in carrier_groups(scene):
        runs.update(_group_run(scene, group, off, setup, opts, dt, control))
    for panel in scene.panels.values():
        if panel.name not in runs:
            runs[panel.name] = _panel_run(scene, panel, off.panels[panel.name], setup, times,
                                          dt, control)
    return {p: runs[p] for p in scene.panels}


def _group_run(scene, group, off: Offline, setup: Setup, opts: RunOptions, dt, control) -> dict:
    """The panels one torque-driven hinge carries, coupled to its angle (``models.coupled``);
    fixed steps (dt, or the default of the basis's fastest mode) unless adaptive."""
    from flexdyn.models.coupled import run_group
    from flexdyn.models.hinge_loop import hinge_system
    from flexdyn.timestep.grid import default_dt

    bases = {p: off.panels[p] for p in group.panels}
    systems = {p: NonlinearPanel(b, scene, scene.panels[p]) for p, b in bases.items()}
    w_max = max(float(np.sqrt(max(b.eigenvalues.max(), 0.0))) for b in bases.values())
    step = dt or opts.dt or scene.dt or default_dt(w_max, setup.t_end)
    every = output_every(step, setup.t_end, opts.output_dt or scene.output_dt)
    rtol = None if dt else control.tolerance
    atol = (default_atol(rtol, max(scene.panels[p].length for p in bases),
                         max(float(b.mode_peak.max()) for b in bases.values()))
            if rtol else None)
    run = run_group(scene, group, systems, setup.t_end, step, setup.rho_inf, every, rtol, atol,
                    make=hinge_system)
    out = {}
    for p, (q, q_dot, q_ddot, a_step) in run.coordinates.items():
        panel = run.replay.panels[p]
        block = q @ systems[p].monitor_matrix().T
        warnings = []
        if block.size and np.isfinite(block).all():
            warnings += range_warning(panel, float(np.abs(block).max()), CUBIC_RANGE, CUBIC_WHY)
        rows = LoopResult(run.t, q, run.completed, float(run.t[-1]), None, [], {}, q_dot,
                          clamp_acceleration(bases[p], q_ddot, a_step))
        stepping = {k: run.stats[k] for k in ("steps", "rejected_steps", "smallest_step",
                                              "largest_step")}
        out[p] = PanelTrajectory(p, np.arange(len(run.t)), run.t, q, block,
                                 panel_clamp_loads(run.replay, panel, bases[p], rows),
                                 run.completed, run.reason, warnings, step, stepping,
                                 details=run.stats, carrier=run.recorded, q_dot=q_dot,
                                 strain_energy=systems[p].strain_energy(q))
    return out


def _panel_run(scene, panel, basis, setup: Setup, times, dt, control) -> PanelTrajectory:
    system = NonlinearPanel(basis, scene, panel)
    tr = system.integrate(setup.t_end, times, dt, setup.rho_inf, control)
    block = tr.q @ system.monitor_matrix().T
    warnings = list(tr.warnings)
    if block.size and np.isfinite(block).all():
        warnings += range_warning(panel, float(np.abs(block).max()), CUBIC_RANGE, CUBIC_WHY)
    s = tr.stats
    mean = tr.t_reached / s["steps"] if s["steps"] else setup.t_end
    stepping = {"steps": s["steps"], "rejected_steps": s["rejected"],
                "smallest_step": s["dt_min"], "largest_step": s["dt_max"]}
    return PanelTrajectory(panel.name, np.arange(len(tr.t)), tr.t, tr.q, block,
                           panel_clamp_loads(scene, panel, basis, tr), tr.error is None,
                           str(tr.error or ""), warnings, dt or mean, stepping, details=s,
                           stopped_at=tr.t_reached)


def write_coordinates(scene: Scene, opts: RunOptions, out, off: Offline, runs: dict,
                      t_stop: float) -> list:
    """``modal_PANEL.npz`` (q and how to rebuild V: ``flexdyn render``) and, with
    ``--fields``, ``fields_PANEL.xdmf`` (u = V q); the fields' warnings."""
    from flexdyn.models.fields import modal_path, panel_field, read_modal, write_modal

    warnings, options = [], BasisOptions.of_run(opts)
    for name, tr in runs.items():
        b = off.panels[name]
        write_modal(out, b, tr.t, tr.q, eigenvalues=np.diag(b.stiffness).copy(),
                    basis={"n_modes": b.n_modes, "load_cases": list(b.load_cases),
                           "options": asdict(options)})
        if opts.fields:
            modal = read_modal(modal_path(out, name)) if output.is_root() else None
            from mpi4py import MPI
            modal = MPI.COMM_WORLD.bcast(modal, root=0)
            warnings.append(panel_field(scene, name, modal, out, t_stop))
    return [w for w in warnings if w]


def summary(scene: Scene, opts: RunOptions, setup: Setup, off: Offline, runs: dict) -> dict:
    """nl's own ``summary.json`` fields: its basis per panel and the loop's statistics."""
    integration = {p: r.details for p, r in runs.items()}
    dt = _fixed_dt(scene, opts, setup)
    return {
        "rtol": None if dt else next((s["tolerance"] for s in integration.values()), None),
        "frequencies_hz": {p: b.frequencies_hz.tolist() for p, b in off.panels.items()},
        "operators_from_cache": {p: b.from_cache for p, b in off.panels.items()},
        "basis": {p: b.report for p, b in off.panels.items()},
        "basis_options": asdict(BasisOptions.of_run(opts)),
        "integration": integration,
    }


def clamp_acceleration(basis, consistent: np.ndarray, stepped: np.ndarray) -> np.ndarray:
    """The q_ddot of a coupled run's clamp loads: the modes' consistent with the equations
    (generalized-alpha's own overshoots where the carrier's load jumps), the enrichment's
    (stiff membrane directions the step does not resolve) generalized-alpha's, numerically
    damped (their consistent one carries the noise of their stiffness, 10 N in a wing's
    axial force where full has 5e-4 N)."""
    a = np.array(consistent, float)
    a[:, basis.n_modes:] = stepped[:, basis.n_modes:]
    return a


def panel_clamp_loads(scene: Scene, panel: Panel, basis, traj: LoopResult) -> np.ndarray:
    """Clamp loads (rows, 6) of one panel at its output rows (FORMULATION.md section 7):
    the section-4 load operators on the basis applied to q, q_dot, q_ddot, and the moment's
    terms of second order in q from the basis's mode-pair inertia (``loads.clamp_loads``):
    the inertial load of (W) on the basis, exactly."""
    m = panel_motion(scene, panel, traj.t) if len(traj.t) else None
    if m is None:
        return np.zeros((0, 6))
    s = m.scalars()
    if len(basis.applied_names):                 # the applied loads' f_l(t) after the 12
        from flexdyn.input.attached import unit_functions
        s = np.hstack([s, unit_functions(panel, basis.applied_names, traj.t)])
    return loads.clamp_loads(basis, panel, m.omega, s, traj.q, traj.v, traj.a)


CUBIC_RANGE = 0.3  # deflection / length beyond which the cubic model on its basis is stretched:
# the basis (modes and derivatives of the undeformed panel) and a cubic force represent
# moderate rotations (0.19 L within 0.1 % of the full model, tests/test_nl.py), not
# arbitrarily large ones
CUBIC_WHY = "the nl basis, built about the undeformed panel, is stretched there"
