"""Time stepping of one full-order panel: a generalized-alpha problem
(:mod:`flexdyn.fem.dynamic_problem`) solved at each step by modified Newton (:mod:`flexdyn.fem.newton`).

- :class:`PanelStepper`: fixed steps; a step whose Newton iteration fails is redone as two
  half steps (recursively), so a fixed time grid, and with it the output times, never
  change (FORMULATION.md section 3).
- :class:`AdaptivePanelStepper`: error-controlled steps (FORMULATION.md section 9), the
  one error control of every model (:mod:`flexdyn.timestep.control`): the Zienkiewicz-Xie
  estimate in the mass norm of the field's part in the panel's lowest modes,
  ||Phi^T M e||_2 (the norm of ``kg``'s coordinates), against (atol + rtol peak) dt / span,
  and its controller, rounded to the discrete steps below; a step above it is
  redone smaller. Since e = (1 - 1/(6 beta)) (u_{n+1} - u_pred), Newton's error in u_{n+1}
  enters e whatever dt: the tolerance is never taken below four times that error (the
  last Newton increment), so that the control does not chase Newton's noise. Steps are
  the output interval h times a power of two and start on a multiple of themselves, so
  they land exactly on the output times, and the Jacobian's factorization (which depends
  on dt) is reused while dt stays; outputs inside a step longer than h are cubic Hermite
  interpolants of u and v.
"""

from __future__ import annotations

import math
import sys
from contextlib import contextmanager
from dataclasses import dataclass, replace

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from flexdyn.fem import compat
from flexdyn.errors import NumericalError
from flexdyn.fem.dynamic_problem import GeneralizedAlphaProblem
from flexdyn.kinematics.motion import motion_at
from flexdyn.timestep.alpha import GeneralizedAlpha
from flexdyn.fem.modes import PanelModel
from flexdyn.fem.newton import ModifiedNewton, NewtonFailure, NewtonSettings, NewtonStats
from flexdyn.input.scene import Scene
from flexdyn.timestep.control import (GROWTH, default_atol, error_ratio, local_error, next_factor,
                                      newton_noise, retry_factor, tolerance)


class PanelStepper:
    """Generalized-alpha / modified-Newton steps of one panel's nonlinear weak form (W).

    ``problem`` holds the state (``u``, ``v``, ``a`` at t_n, the unknown ``um``) and the
    forms; ``newton`` the Jacobian's factorization and its reuse; ``stats`` the counts.
    """

    def __init__(self, model: PanelModel, coeffs: GeneralizedAlpha,
                 settings: NewtonSettings | None = None, quadrature_degree: int | None = None):
        self.model, self.panel, self.coeffs = model, model.panel, coeffs
        self.settings = settings or NewtonSettings()
        self.comm = model.comm
        self.problem = GeneralizedAlphaProblem(model, coeffs, quadrature_degree)
        self.u, self.v, self.a = self.problem.u, self.problem.v, self.problem.a
        atol = self.settings.atol_scale * self.panel.length * math.sqrt(
            max(compat.global_size(model.V), 1))
        ksp = compat.linear_solver(self.problem.J, model.V, model.solver, "newton")
        self.newton = ModifiedNewton(self.problem, self.settings, atol, ksp=ksp)
        self.stats: NewtonStats = self.newton.stats
        self.retry_messages: list[str] = []

    @property
    def jac_motion(self) -> np.ndarray | None:
        return self.newton.jac_motion

    @property
    def jac_dt(self) -> float | None:
        return self.newton.jac_dt

    def initial_acceleration(self, motion0: np.ndarray) -> None:
        """u = v = 0 and the consistent a0 at the motion (``MotionScalars.VECTOR``) of t = 0."""
        self.problem.initial_acceleration(motion0)

    # --- stepping -----------------------------------------------------------------------

    def try_step(self, motion: np.ndarray, dt: float):
        """Newton's solution of one step from the current state: the state (u, v, a) at
        t + dt as arrays, not yet made current; :class:`NewtonFailure` if Newton fails."""
        self.problem.predict(dt)
        self.newton.solve(motion, dt)
        return self.problem.trial(dt)

    def advance(self, t: float, dt: float, motion: np.ndarray | None, scene: Scene,
                depth: int = 0) -> None:
        """Advance the state from t to t + dt, halving the step on Newton failure."""
        if motion is None:
            motion = motion_at(scene, self.panel, t + (1 - self.coeffs.alpha_f) * dt)[0]
        try:
            self.problem.commit(self.try_step(motion, dt))
            self.stats.accepted(dt)
            return
        except NewtonFailure as exc:
            cause = str(exc)
        if depth >= self.settings.max_halvings:
            raise NumericalError(self.panel.name, t, f"Newton did not converge ({cause}) even "
                                 f"after {depth} step halvings (dt = {dt:.3g} s)")
        self.stats.step_cuts += 1
        self.warn(f"panel {self.panel.name}: Newton failed at t = {t:.6g} s ({cause}), "
                  f"retrying with dt = {dt / 2:.3g} s")
        self.advance(t, dt / 2, None, scene, depth + 1)
        self.advance(t + dt / 2, dt / 2, None, scene, depth + 1)

    def warn(self, message: str) -> None:
        """Keep a retry message for the summary and print it (rank 0)."""
        self.retry_messages.append(message)
        if self.comm.rank == 0:
            print("\n" + message if sys.stderr.isatty() else message, file=sys.stderr, flush=True)

    # --- checkpoint state -----------------------------------------------------------------

    def owned_state(self) -> dict:
        """The owned entries of u, v, a and of the Jacobian's defining unknown."""
        n = compat.owned_size(self.model.V)
        return {"u": self.u.x.array[:n].copy(), "v": self.v.x.array[:n].copy(),
                "a": self.a.x.array[:n].copy(), "jac_u": self.newton.jac_u.array.copy()}

    def load_owned_state(self, state: dict, jac_motion, jac_dt) -> None:
        """The inverse of :meth:`owned_state` (with the Jacobian's motion and dt): the
        Jacobian in use is re-assembled and factorized."""
        n = compat.owned_size(self.model.V)
        for name in ("u", "v", "a"):
            w = getattr(self, name)
            w.x.array[:n] = state[name]
            compat.scatter_forward(w)
        self.newton.restore(state["jac_u"], jac_motion, jac_dt)


# --- error-controlled steps -------------------------------------------------------------------


@dataclass(frozen=True)
class LevelControl:
    """Tolerances and the discrete steps of an error-controlled full run.

    Steps are h 2^level, level in [-sub_levels, max_level], with h the output interval and
    n_out intervals in the run; times are counted in ticks of h 2^-sub_levels (exact).
    ``atol`` (in the norm's units) defaults to ``timestep.control.default_atol``.
    """

    rtol: float
    h_out: float
    n_out: int
    max_level: int = 0
    sub_levels: int = 20
    atol: float | None = None

    @property
    def span(self) -> float:
        return self.h_out * self.n_out

    @property
    def unit(self) -> float:
        return self.h_out * 2.0 ** -self.sub_levels

    @property
    def end_tick(self) -> int:
        return self.n_out * self.ticks(0)

    def ticks(self, level: int) -> int:
        return 2 ** (level + self.sub_levels)

    def dt(self, level: int) -> float:
        return self.h_out * 2.0 ** level

    def level_for(self, dt: float) -> int:
        """The largest level whose step does not exceed dt (within the bounds)."""
        level = math.floor(math.log2(dt / self.h_out) + 1e-9)
        return max(-self.sub_levels, min(self.max_level, level))

    def aligned(self, tick: int, level: int) -> int:
        """``level`` lowered until a step from ``tick`` starts on a multiple of itself and
        ends by the end of the run."""
        while level > -self.sub_levels and (tick % self.ticks(level)
                                            or tick + self.ticks(level) > self.end_tick):
            level -= 1
        return level

    def after_trial(self, level: int, current: int, no_grow: bool, r: float,
                    r_prev: float) -> tuple:
        """The controller after a trial step at ``level`` (the controller's own level
        ``current``) of error ratio r: (accepted, next level, no_grow, r_prev). A step above
        the tolerance is redone at the level of ``retry_factor``; an accepted one doubles
        the next when the PI controller's factor reaches GROWTH (not after a rejection)."""
        if r > 1.0 and level > -self.sub_levels:
            drop = 1 if not math.isfinite(r) else max(1, math.ceil(-math.log2(retry_factor(r))))
            return False, max(-self.sub_levels, level - drop), True, r_prev
        grow = level == current and not no_grow
        if grow and next_factor(r, r_prev, GROWTH) >= GROWTH:   # the controller's step
            current = min(current + 1, self.max_level)           # doubles it
        return True, current, False, max(r, 1e-10)


class AdaptivePanelStepper(PanelStepper):
    """Error-controlled steps of one panel (module docstring). The controller's state is
    ``tick`` (the state's time), ``level`` (the next step's), ``no_grow``, ``d_max`` (the
    peak response so far) and ``r_prev`` (the last accepted step's error ratio), which a
    checkpoint records (:meth:`control_state`)."""

    def __init__(self, model: PanelModel, coeffs: GeneralizedAlpha, control: LevelControl,
                 dt0: float, settings: NewtonSettings | None = None,
                 quadrature_degree: int | None = None, modes=None):
        # Newton's error in u (~ its tolerance) enters e undamped: keep it well below
        settings = settings or NewtonSettings()
        settings = replace(settings, rtol=min(settings.rtol, 1e-2 * control.rtol / math.sqrt(
            max(compat.global_size(model.V), 1))))
        super().__init__(model, coeffs, settings, quadrature_degree)
        self.control = control
        self._norm = _ModalNorm(model, modes) if modes is not None else None
        peak = self._norm.mode_peak if self._norm is not None else 1.0   # inf-norm: metres
        self.atol = control.atol if control.atol is not None else default_atol(
            control.rtol, self.panel.length, peak)
        self.tick, self.level = 0, control.level_for(dt0)
        self.no_grow, self.d_max, self.r_prev = False, 0.0, 1.0
        self.previous = None   # (tick, u, v) before the last accepted step
        self._motions = (0, 0, np.empty((0, 9)))  # (first tick, level, rows) ahead

    def control_state(self) -> dict:
        return {"tick": self.tick, "level": self.level, "no_grow": self.no_grow,
                "d_max": self.d_max, "r_prev": self.r_prev}

    def load_control_state(self, state: dict) -> None:
        self.tick, self.level = int(state["tick"]), int(state["level"])
        self.no_grow, self.d_max = bool(state["no_grow"]), float(state["d_max"])
        self.r_prev = float(state.get("r_prev", 1.0))
        self.previous = None

    def advance_to(self, target: int, scene: Scene) -> None:
        """Steps until the state's tick reaches ``target`` (it may pass it: see
        :meth:`state_at`)."""
        while self.tick < target:
            self._step(scene)

    def _step(self, scene: Scene) -> None:
        """One trial step: accepted, or rejected with a smaller next step."""
        c = self.control
        level = c.aligned(self.tick, self.level)
        dt, t = c.dt(level), self.tick * c.unit
        motion = self._motion(scene, level)
        try:
            state = self.try_step(motion, dt)
        except NewtonFailure as exc:
            self._cut(t, dt, level, str(exc))
            return
        r, u_max = self._error_ratio(state, dt)
        accepted, next_level, no_grow, r_prev = c.after_trial(level, self.level, self.no_grow,
                                                               r, self.r_prev)
        if not accepted:
            self.stats.rejected_steps += 1
            self.level, self.no_grow = next_level, no_grow
            return
        if not math.isfinite(r):
            raise NumericalError(self.panel.name, t, f"non-finite state at dt = {dt:.3g} s")
        self._accept(state, dt, c.ticks(level), u_max)
        self.level, self.no_grow, self.r_prev = next_level, no_grow, r_prev

    def _motion(self, scene: Scene, level: int, block: int = 64) -> np.ndarray:
        """The motion at t + (1 - af) dt of the step from the current tick at ``level``;
        evaluated (vectorized) for ``block`` steps ahead at that level and kept."""
        c = self.control
        first, cached, rows = self._motions
        k, rem = divmod(self.tick - first, c.ticks(level))
        if cached != level or rem or not 0 <= k < len(rows):
            ticks = self.tick + c.ticks(level) * np.arange(block)
            t = ticks * c.unit + (1 - self.coeffs.alpha_f) * c.dt(level)
            self._motions = first, cached, rows = self.tick, level, motion_at(scene,
                                                                               self.panel, t)
            k = 0
        return rows[k]

    def _sizes(self, diff: np.ndarray, u1: np.ndarray) -> tuple[float, float]:
        """The norms of the acceleration change and of the trial's displacement: the modal
        mass norm (module docstring), or ||.||_inf without modes (all ranks agree)."""
        if self._norm is not None:
            return self._norm(diff), self._norm(u1)
        local = np.array([np.abs(diff).max(initial=0.0), np.abs(u1).max(initial=0.0)])
        if self.comm.size > 1:
            self.comm.Allreduce(MPI.IN_PLACE, local, op=MPI.MAX)
        return float(local[0]), float(local[1])

    def _error_ratio(self, state, dt: float) -> tuple[float, float]:
        """The error ratio of a trial step (``timestep.control``; module docstring) and the
        trial's response size."""
        u1, _, a1 = state
        da, u_size = self._sizes(a1 - self.a.x.array, u1)
        c = self.control
        err = local_error(dt, self.coeffs.beta, da)
        noise = newton_noise(self.coeffs.beta, self.newton.last_increment)
        tol = max(tolerance(c.rtol, self.atol, max(self.d_max, u_size), dt, c.span), noise)
        r = error_ratio(err, tol)
        return (r if math.isfinite(r) else math.inf), u_size

    def _accept(self, state, dt: float, ticks: int, u_max: float) -> None:
        self.previous = (self.tick, self.u.x.array.copy(), self.v.x.array.copy())
        self.problem.commit(state)
        self.tick += ticks
        self.d_max = max(self.d_max, u_max)
        self.stats.accepted(dt)

    def _cut(self, t: float, dt: float, level: int, cause: str) -> None:
        """Newton failed: the next trial is half as long (NumericalError at the bound)."""
        c = self.control
        if level <= -c.sub_levels:
            raise NumericalError(self.panel.name, t, f"Newton did not converge ({cause}) at "
                                 f"the smallest step (dt = {dt:.3g} s)")
        self.stats.step_cuts += 1
        self.warn(f"panel {self.panel.name}: Newton failed at t = {t:.6g} s ({cause}), "
                  f"retrying with dt = {dt / 2:.3g} s")
        self.level, self.no_grow = level - 1, True

    @contextmanager
    def state_at(self, tick: int):
        """While active, u and v are those at ``tick`` (between the last step's ends): the
        cubic Hermite interpolant of u in u and v at both ends, and its derivative."""
        if tick == self.tick or self.previous is None:
            yield
            return
        t0, u0, v0 = self.previous
        if not t0 <= tick <= self.tick:
            raise ValueError(f"tick {tick} outside the last step [{t0}, {self.tick}]")
        u1, v1 = self.u.x.array.copy(), self.v.x.array.copy()
        h, s = (self.tick - t0) * self.control.unit, (tick - t0) / (self.tick - t0)
        s2, s3 = s * s, s * s * s
        self.u.x.array[:] = ((2 * s3 - 3 * s2 + 1) * u0 + (s3 - 2 * s2 + s) * h * v0
                             + (3 * s2 - 2 * s3) * u1 + (s3 - s2) * h * v1)
        self.v.x.array[:] = ((6 * s2 - 6 * s) / h * (u0 - u1) + (3 * s2 - 4 * s + 1) * v0
                             + (3 * s2 - 2 * s) * v1)
        try:
            yield
        finally:
            self.u.x.array[:], self.v.x.array[:] = u1, v1


class _ModalNorm:
    """||Phi^T M e||_2: the mass norm of a field's part in the panel's lowest modes
    (mass-normalized phi_i), which carry the response, and the norm of ``kg``'s
    coordinates. The local error estimate of a mode the step does not resolve (omega dt >>
    1) grows like (omega dt)^2 times its amplitude, far beyond its real error, which the
    amplitude bounds; lightly damped high modes excited from rest would otherwise hold the
    step at their period."""

    def __init__(self, model: PanelModel, modes):
        self.comm = model.comm
        self.mode_peak = max(v.norm(PETSc.NormType.NORM_INFINITY) for v in modes.vectors)
        Mphi = model.M.createVecLeft()
        rows = []
        for v in modes.vectors:            # M phi_i once (M symmetric: phi_i^T M e = (M phi_i)^T e)
            model.M.mult(v, Mphi)
            rows.append(Mphi.array.copy())
        self.Mphi = np.array(rows).reshape(len(rows), -1)   # (n, owned dofs)
        self.owned = self.Mphi.shape[1]

    def coordinates(self, field: np.ndarray) -> np.ndarray:
        """Phi^T M field (every rank): the field's coordinates in the lowest modes."""
        proj = self.Mphi @ field[:self.owned]
        if self.comm.size > 1:
            self.comm.Allreduce(MPI.IN_PLACE, proj, op=MPI.SUM)
        return proj

    def __call__(self, field: np.ndarray) -> float:
        return float(np.linalg.norm(self.coordinates(field)))

