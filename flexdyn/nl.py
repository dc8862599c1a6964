"""Stage 7b: the nonlinear reduced model ``nl`` in time (FORMULATION.md section 5).

On the enriched basis of :mod:`flexdyn.nlbasis` (V^T M V = I) each panel obeys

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

import time
from dataclasses import asdict, dataclass, replace

import numpy as np

from . import driver, loads, output
from .driver import RunOptions, RunResult, check_step_count, n_modes, output_every
from .errors import NumericalError
from .motion import MotionScalars, active_scalars, panel_motion
from .nlbasis import BasisOptions, NonlinearBasis, nonlinear_operators
from .reduced import RUNAWAY
from .scene import Panel, Scene
from .timestep.alpha import GeneralizedAlpha
from .timestep.control import default_atol
from .timestep.cubic import CFG, N_STATS, pack, prepare, run_panel
from .timestep.grid import step_count
from .timestep.table import interpolate_rows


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
class PanelTrajectory:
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
        prestress = -panel.damping.beta * b.prestress
        damping = (np.concatenate([rayleigh[None], prestress]) if np.any(prestress)
                   else rayleigh[None])
        self.ops = tuple(np.ascontiguousarray(x, dtype=float) for x in
                         (b.stiffness, b.gyroscopic, b.coupling, b.spin, b.load, damping))
        self.B, self.C = b.quadratic, b.cubic
        self.packed = pack(self.B, self.C)
        self.q_scale = float(panel.length / max(b.mode_peak.max(), 1e-300))

    def monitor_matrix(self) -> np.ndarray:
        """(3 * monitors, m): monitor displacement components (panel axes) from q."""
        if not self.panel.monitors:
            return np.zeros((0, self.basis.m))
        return np.concatenate([self.basis.monitor_modes[k] for k in self.panel.monitors])

    def _sample(self, t: np.ndarray) -> np.ndarray:
        with np.errstate(all="ignore"):
            mo = panel_motion(self.scene, self.panel, t)
        return mo.nl_vector()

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
                  control: StepControl = StepControl()) -> PanelTrajectory:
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

    def _trajectory(self, out_t, DVA, stats, indef, grid, gh, dt, control) -> PanelTrajectory:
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
        return PanelTrajectory(np.asarray(out_t[:rows], float), D, status == 0, t_last,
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
            return ("the prescribed motion is not finite (NaN or Inf) from "
                    f"t = {t_bad:.6g} s: check the frames' expressions")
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


def offline_nl(scene: Scene, opts: RunOptions, t_end: float,
               options: BasisOptions) -> tuple[dict, dict, float]:
    """The nl operators of every panel, with the static corrections its motion needs."""
    from .progress import Stage

    t0 = time.perf_counter()
    bases, cases = {}, {}
    with Stage("offline", len(scene.panels), enabled=not opts.quiet) as stage:
        for panel in scene.panels.values():
            stage.step(f"panel {panel.name}: mesh, modes, enrichment, tensors")
            with np.errstate(all="ignore"):     # a non-finite motion is reported online
                cases[panel.name] = active_scalars(scene, panel, t_end)
            bases[panel.name] = nonlinear_operators(panel, n_modes(panel, opts), cases[panel.name],
                                                    options, use_cache=opts.use_cache,
                                                    solver=opts.solver)
    prepare()
    return bases, cases, time.perf_counter() - t0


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


def basis_options(opts: RunOptions) -> BasisOptions:
    """The basis options of a run (``--modal-derivatives``; default ``BasisOptions``)."""
    if opts.modal_derivatives is None:
        return BasisOptions()
    return replace(BasisOptions(), modal_derivatives=opts.modal_derivatives)


def run_nl_options(scene: Scene, opts: RunOptions) -> RunResult:
    """:func:`run_nl` with the basis options taken from ``opts`` (``--modal-derivatives``)."""
    return run_nl(scene, opts, basis_options(opts))


def run_nl(scene: Scene, opts: RunOptions, basis_options: BasisOptions = BasisOptions(),
           control: StepControl = StepControl()) -> RunResult:
    """Offline and online stages of the nl model; writes the run directory like the other
    models (:mod:`flexdyn.driver`) and ``modal_PANEL.npz`` (``flexdyn render``). A failed
    panel (Newton, runaway, non-finite motion) gives ``stable: false``, its NumericalError
    text as the reason, and status 3; the rows every panel reached are kept. Adaptive
    steps unless a dt is given without ``--rtol``, at the tolerance of ``--rtol`` or the
    scene's ``rtol`` (else ``control``'s)."""
    setup = driver.begin(scene, replace(opts, model="nl"))
    if setup.rtol is not None:
        control = replace(control, tolerance=setup.rtol)
    t_end = setup.t_end
    dt = None if setup.rtol is not None else (opts.dt or scene.dt)
    bases, cases, t_offline = offline_nl(scene, opts, t_end, basis_options)
    times = output_times(t_end, dt, opts.output_dt or scene.output_dt)

    t1 = time.perf_counter()
    trajectories, blocks, clamp = {}, [], {}
    for panel in scene.panels.values():
        system = NonlinearPanel(bases[panel.name], scene, panel)
        traj = system.integrate(t_end, times, dt, setup.rho_inf, control)
        trajectories[panel.name] = traj
        blocks.append(traj.q @ system.monitor_matrix().T)
        clamp[panel.name] = panel_clamp_loads(scene, panel, bases[panel.name], traj)
    t_online = time.perf_counter() - t1

    data = history_rows(scene, times, blocks, clamp)
    columns = output.monitor_columns(scene.panels.values()) + loads.load_columns(scene)
    driver.write_history(setup.out, columns, data)
    summary = _summary(scene, opts, bases, cases, trajectories, blocks, data, columns,
                       setup.rho_inf, t_end, dt, (t_offline, t_online), basis_options)
    summary["warnings"] += _write_coordinates(scene, opts, setup.out, bases, trajectories,
                                              basis_options, float(data[-1, 0]))
    return driver.finish(scene, replace(opts, model="nl"), setup.out, summary, columns, data)


def panel_clamp_loads(scene: Scene, panel: Panel, basis, traj: PanelTrajectory) -> np.ndarray:
    """Clamp loads (rows, 6) of one panel at its output rows (FORMULATION.md section 7):
    the inertia of (W) is linear in u, so on the basis they are the section-4 load operators
    applied to q, q_dot, q_ddot (``loads.clamp_loads``)."""
    m = panel_motion(scene, panel, traj.t) if len(traj.t) else None
    if m is None:
        return np.zeros((0, 6))
    return loads.clamp_loads(basis, panel, m.omega, m.scalars(), traj.q, traj.v, traj.a)


def history_rows(scene: Scene, times: np.ndarray, blocks: list, clamp: dict) -> np.ndarray:
    """``history.csv``'s rows up to the last output time any panel reached; each panel has
    the leading rows it reached (:func:`loads.history_table`)."""
    t = times[:max(len(b) for b in blocks)]
    return loads.history_table(scene, t, [(np.arange(len(b)), b, clamp[p])
                                          for p, b in zip(scene.panels, blocks)])


def _write_coordinates(scene: Scene, opts: RunOptions, out, bases: dict, trajectories: dict,
                       options: BasisOptions, t_stop: float) -> list:
    """``modal_PANEL.npz`` (q and how to rebuild V: ``flexdyn render``) and, with
    ``--fields``, ``fields_PANEL.xdmf`` (u = V q); the fields' warnings."""
    from .fields import modal_path, panel_field, read_modal, write_modal

    warnings = []
    for name, tr in trajectories.items():
        b = bases[name]
        write_modal(out, b, tr.t, tr.q, eigenvalues=np.diag(b.stiffness).copy(),
                    basis={"n_modes": b.n_modes, "load_cases": list(b.load_cases),
                           "options": asdict(options)})
        if opts.fields:
            modal = read_modal(modal_path(out, name)) if output.is_root() else None
            from mpi4py import MPI
            modal = MPI.COMM_WORLD.bcast(modal, root=0)
            warnings.append(panel_field(scene, name, modal, out, t_stop))
    return [w for w in warnings if w]


RANGE = 0.3  # deflection / length beyond which the cubic model on its basis is stretched


def range_warning(panel: Panel, peak: float) -> list:
    """A warning when the monitored deflection exceeds ``RANGE`` of the panel's length: the
    basis (modes and derivatives of the undeformed panel) and a cubic force represent
    moderate rotations (0.19 L within 0.1 % of the full model, tests/test_nl.py), not
    arbitrarily large ones."""
    if peak <= RANGE * panel.length:
        return []
    return [f"panel {panel.name}: peak monitored displacement {peak:.3g} m is "
            f"{100 * peak / panel.length:.0f} % of its length; the nl basis, built about the "
            "undeformed panel, is stretched there (compare with --model full)"]


def _summary(scene, opts, bases, cases, trajectories, blocks, data, columns, rho_inf, t_end, dt,
             wall, basis_options) -> dict:
    """summary.json of an nl run: run_reduced's fields plus per-panel basis and stepping."""
    reasons = [str(tr.error) for tr in trajectories.values() if tr.error is not None]
    warnings = [w for tr in trajectories.values() for w in tr.warnings]
    for panel, block in zip(scene.panels.values(), blocks):
        if block.size and np.isfinite(block).all():
            warnings += range_warning(panel, float(np.abs(block).max()))
    steps = sum(tr.stats["steps"] for tr in trajectories.values())
    panels = {p: {"stable": tr.error is None, "reason": str(tr.error or ""),
                  "t_reached": tr.t_reached} for p, tr in trajectories.items()}
    summary = driver.summary_core(
        scene, "nl", panels, wall, warnings=warnings,
        n_modes={p: b.n_modes for p, b in bases.items()},
        dt=dt if dt else float(data[-1, 0]) * len(trajectories) / max(steps, 1),
        t_end=t_end, t_reached=float(data[-1, 0]), rho_inf=rho_inf,
        load_cases={p: list(c) for p, c in cases.items()})
    summary.update({
        "rtol": None if dt else control_tolerance(trajectories),
        "time_steps": {p: {"steps": tr.stats["steps"], "rejected_steps": tr.stats["rejected"],
                         "smallest_step": tr.stats["dt_min"], "largest_step": tr.stats["dt_max"]}
                     for p, tr in trajectories.items()},
        "frequencies_hz": {p: b.frequencies_hz.tolist() for p, b in bases.items()},
        "operators_from_cache": {p: b.from_cache for p, b in bases.items()},
        **loads.summary_peaks(scene, columns, data),  # peaks, load_peaks, peak_drive_torque
        "basis": {p: b.report for p, b in bases.items()},
        "basis_options": asdict(basis_options),
        "integration": {p: tr.stats for p, tr in trajectories.items()},
    })
    summary["reason"] = "; ".join(reasons)
    return summary


def control_tolerance(trajectories: dict) -> float | None:
    """The tolerance the adaptive steps ran at (the same for every panel)."""
    return next((tr.stats["tolerance"] for tr in trajectories.values()), None)
