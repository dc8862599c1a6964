"""Modified Newton for the full-order model's steps (FORMULATION.md section 3).

Kept apart from the problem, as DOLFINx keeps ``NewtonSolver`` apart from
``NonlinearProblem``: the problem (:class:`flexdyn.fem.dynamic_problem.GeneralizedAlphaProblem`)
assembles R and dR/du at its unknown; this solver iterates u <- u - J^-1 R. It is *modified*:
the Jacobian and its MUMPS factorization are kept across iterations and steps, and the
iterates on one Jacobian are Anderson-accelerated (Walker & Ni 2011: the last few
increments combined by least squares, which recovers most of what the Jacobian's age loses
at the cost of a few dot products). The Jacobian is refreshed when the step dt changes (the
Jacobian depends on dt), when the increments stop contracting, or when their observed
contraction predicts more than ``refactor_after`` iterations on it in the step (the rule of
:mod:`flexdyn.timestep.reuse`, shared with the coupled steps): at 2.5-20k
dofs a factorization and the Jacobian's assembly cost some 40 iterations
(bench/bench_full_plate2.py), so reuse pays while the iteration converges at all.
Convergence is on the increment, ||du|| <= rtol ||u|| + atol (the residual criterion never
converges at E ~ 1e11), with rtol = 1e-10: a looser test leaves an error in u that the
Newmark update divides by beta dt^2 into a, and the next steps' predictors carry it into the
stiff bending directions where a reused Jacobian is least accurate, so that rtol = 1e-8 cost
2.8 times as many factorizations on plate 2 as 1e-10 (and more time, though fewer
iterations).

The Jacobian in use is reproducible: it is defined by the unknown, motion and dt it was
assembled at (``jac_u``, ``jac_motion``, ``jac_dt``), which a checkpoint records.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from petsc4py import PETSc

from flexdyn.fem import compat
from flexdyn.timestep.reuse import refresh_due


@dataclass
class NewtonSettings:
    """Convergence on the increment: ||du|| <= rtol ||u|| + atol_scale L sqrt(n) (module
    docstring). The settings of the earlier solver (before issue 17): ``rtol=1e-8,
    refactor_ratio=0.5, refactor_after=6, anderson=0`` and no prediction of the iterations
    left."""

    rtol: float = 1e-10
    atol_scale: float = 1e-13
    max_iterations: int = 25
    refactor_ratio: float = 1.0   # refresh the Jacobian when ||du_k|| / ||du_k-1|| exceeds it
    refactor_after: int = 8       # ... or when a step would take more iterations on it
    max_halvings: int = 6
    full_newton: bool = False     # re-assemble and refactor at every iteration (baseline)
    anderson: int = 3             # increments combined by Anderson acceleration (0: none)


@dataclass
class NewtonStats:
    """Counts of one panel's run (restored from a checkpoint; summary.json's ``newton``).

    ``steps`` are the accepted steps, ``rejected_steps`` those redone smaller by the error
    control, ``step_cuts`` those halved after a Newton failure; ``smallest_step`` and
    ``largest_step`` the extreme accepted step sizes (0 before the first step);
    ``krylov_iterations`` the iterative linear solver's, over all Newton iterations (0 with
    the direct solver)."""

    iterations: int = 0
    jacobian_factorizations: int = 0
    step_cuts: int = 0
    steps: int = 0
    rejected_steps: int = 0
    smallest_step: float = 0.0
    largest_step: float = 0.0
    krylov_iterations: int = 0

    def accepted(self, dt: float) -> None:
        self.steps += 1
        self.smallest_step = dt if self.smallest_step == 0.0 else min(self.smallest_step, dt)
        self.largest_step = max(self.largest_step, dt)


class NewtonFailure(Exception):
    """A Newton iteration that did not converge (the stepper cuts the step)."""


class Problem(Protocol):
    """What :class:`ModifiedNewton` needs of a problem."""

    comm: object

    def set_step(self, motion: np.ndarray, dt: float) -> None: ...

    def residual(self) -> PETSc.Vec: ...

    def jacobian(self) -> PETSc.Mat: ...

    def unknown(self) -> PETSc.Vec: ...

    def update_ghosts(self) -> None: ...


class ModifiedNewton:
    """Modified Newton on a :class:`Problem`, solving with ``ksp`` on its Jacobian (default
    a MUMPS LU; ``compat.linear_solver`` gives the iterative one)."""

    def __init__(self, problem: Problem, settings: NewtonSettings, atol: float,
                 stats: NewtonStats | None = None, ksp: PETSc.KSP | None = None):
        self.problem, self.settings, self.atol = problem, settings, atol
        self.stats = stats or NewtonStats()
        self.J = problem.J
        self.ksp = ksp or compat.lu_solver(self.J, problem.comm)
        self.method = compat.solver_method(self.ksp)
        self.du = self.J.createVecRight()
        # Anderson's least squares assume exact increments: not with a Krylov solve's
        self.mixer = _Anderson(self.du, 0 if settings.full_newton or self.method == "iterative"
                               else settings.anderson)
        self.jac_u = problem.unknown().copy()
        self.jac_motion: np.ndarray | None = None
        self.jac_dt: float | None = None
        self.last_increment = 0.0  # ||du|| of the last iteration: about the error left in u

    def factorize(self, motion: np.ndarray, dt: float) -> None:
        """Assemble and factorize the Jacobian at the current unknown for (motion, dt)."""
        self.ksp.setOperators(self.problem.jacobian())
        compat.factorize(self.ksp)
        self.problem.unknown().copy(self.jac_u)
        self.jac_motion, self.jac_dt = np.array(motion, dtype=float), float(dt)
        self.stats.jacobian_factorizations += 1

    def linear_solve(self, b: PETSc.Vec, x: PETSc.Vec) -> None:
        """x = J^-1 b on the factorized Jacobian; a failed solve (singular Jacobian, a failed
        factorization, a Krylov method that did not converge) is a NewtonFailure, which cuts
        the step; Krylov iterations counted (also the bordered solves of a dynamic frame)."""
        try:
            self.ksp.solve(b, x)
        except PETSc.Error as exc:
            what = ("the iterative linear solve did not converge" if self.method == "iterative"
                    else "linear solve failed")
            raise NewtonFailure(f"{what} (PETSc error {exc.ierr})") from None
        if self.method == "iterative":
            self.stats.krylov_iterations += self.ksp.getIterationNumber()

    def _solve_linear(self, R: PETSc.Vec) -> None:
        """du = J^-1 R (:meth:`linear_solve`), counted as a Newton iteration."""
        self.linear_solve(R, self.du)
        self.stats.iterations += 1

    def solve(self, motion: np.ndarray, dt: float) -> None:
        """Iterate the problem's unknown (from its prediction) to convergence for the step
        (motion, dt); :class:`NewtonFailure` if it does not converge."""
        s, p = self.settings, self.problem
        p.set_step(motion, dt)
        refresh = self.jac_dt is None or self.jac_dt != dt or s.full_newton
        on_this_jacobian, previous = 0, 0.0      # previous: 0 after a refresh
        x = p.unknown()
        mixer = self.mixer
        mixer.reset()
        for _ in range(s.max_iterations):
            R = p.residual()
            if refresh:
                self.factorize(motion, dt)
                on_this_jacobian, previous, refresh = 0, 0.0, False
                mixer.reset()
            self._solve_linear(R)
            on_this_jacobian += 1
            mixer.update(x, self.du)
            p.update_ghosts()
            du_norm, u_norm = self.du.norm(), x.norm()
            if not (math.isfinite(du_norm) and math.isfinite(u_norm)):
                raise NewtonFailure("non-finite iterate")
            if du_norm <= s.rtol * u_norm + self.atol:
                self.last_increment = du_norm
                return
            refresh = s.full_newton or refresh_due(du_norm, previous, s.rtol * u_norm + self.atol,
                                                   on_this_jacobian, s.refactor_ratio,
                                                   s.refactor_after)
            previous = du_norm
        raise NewtonFailure(f"{s.max_iterations} iterations, last |du|/|u| = "
                            f"{du_norm / max(u_norm, 1e-300):.2e}")

    # --- checkpoint state -----------------------------------------------------------------

    def restore(self, jac_u: np.ndarray, jac_motion, jac_dt) -> None:
        """Re-assemble and factorize the Jacobian a checkpoint recorded (same u, motion, dt);
        the problem's unknown is left as it was."""
        self.jac_u.array[:] = jac_u
        self.jac_motion = None if jac_motion is None else np.asarray(jac_motion, dtype=float)
        self.jac_dt = None if jac_dt is None else float(jac_dt)
        if self.jac_motion is None:
            return
        p, x = self.problem, self.problem.unknown()
        saved = x.copy()
        self.jac_u.copy(x)
        p.update_ghosts()
        p.set_step(self.jac_motion, self.jac_dt)
        self.factorize(self.jac_motion, self.jac_dt)
        self.stats.jacobian_factorizations -= 1  # counted where it was first made
        saved.copy(x)
        p.update_ghosts()
        saved.destroy()


class _Anderson:
    """Anderson acceleration (type II, Walker & Ni 2011) of modified Newton's fixed-point
    iteration x <- g(x) = x - du(x), du = J0^-1 R(x): with the differences dX_i, dU_i of the
    last ``depth`` iterates and increments, gamma = argmin ||du - dU gamma|| and
    x <- x - du - (dX - dU) gamma. With depth 0 or no history yet it is the plain iteration."""

    def __init__(self, like: PETSc.Vec, depth: int):
        self.depth = depth
        self.dX: list[PETSc.Vec] = []
        self.dU: list[PETSc.Vec] = []
        self.x_prev, self.du_prev = like.duplicate(), like.duplicate()
        self.started = False

    def reset(self) -> None:
        """Forget the history (a new step, or a new Jacobian: the increments change meaning)."""
        self.dX.clear()
        self.dU.clear()
        self.started = False

    def update(self, x: PETSc.Vec, du: PETSc.Vec) -> None:
        """Move x to the next iterate from its increment du."""
        if self.started and self.depth:
            dx, dd = x.copy(), du.copy()
            dx.axpy(-1.0, self.x_prev)
            dd.axpy(-1.0, self.du_prev)
            self.dX.append(dx)
            self.dU.append(dd)
            if len(self.dX) > self.depth:
                self.dX.pop(0).destroy()
                self.dU.pop(0).destroy()
        x.copy(self.x_prev)
        du.copy(self.du_prev)
        self.started = True
        x.axpy(-1.0, du)
        if not self.dU:
            return
        G = np.array([[a.dot(b) for b in self.dU] for a in self.dU])
        scale = float(np.max(np.diag(G)))
        if not (math.isfinite(scale) and scale > 0.0):
            return
        rhs = np.array([a.dot(du) for a in self.dU])
        gamma = np.linalg.lstsq(G / scale, rhs / scale, rcond=1e-10)[0]
        for g, dx, dd in zip(gamma, self.dX, self.dU):
            x.axpy(-g, dx)
            x.axpy(g, dd)
