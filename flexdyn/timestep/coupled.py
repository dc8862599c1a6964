"""Generalized-alpha with Newton for a small nonlinear system R(t, d, v, a) = 0: the carrier
that answers back (FORMULATION.md section 10), whose coordinates (a hinge angle, say) join
the panels' in one implicit system.

The balance holds at t_{k+1-alpha_f} with d, v weighted by alpha_f and a by alpha_m
(:mod:`flexdyn.timestep.alpha`); each step solves for a_{k+1} by Newton with the Jacobian
(1 - alpha_m) R_a + (1 - alpha_f) (gamma h R_v + beta h^2 R_d), refreshed when an iteration
contracts slowly. Error-controlled steps use the one error control of
:mod:`flexdyn.timestep.control`, applied to each block of coordinates (the panels' modal
coordinates, the carrier's angle) against its own peak, so that a large rigid rotation does
not loosen the control of the panels' vibration. Outputs between step ends are Hermite
interpolants (:mod:`flexdyn.timestep.hermite`); the model computes their consistent
accelerations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from flexdyn.timestep.alpha import GeneralizedAlpha
from flexdyn.timestep.control import (GROWTH, error_ratio, local_error, next_factor,
                                      retry_factor, tolerance)
from flexdyn.timestep.grid import step_count
from flexdyn.timestep.hermite import hermite_into


class ImplicitSystem(Protocol):
    """R(t, d, v, a) = 0 of N coordinates, with its partial Jacobians."""

    size: int
    scale: np.ndarray      # (N,) weights that make the coordinates comparable (Newton's norm)
    blocks: list           # index arrays measured alone by the error control

    def residual(self, t: float, d: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        ...

    def jacobians(self, t: float, d: np.ndarray, v: np.ndarray, a: np.ndarray) -> tuple:
        """(R_a, R_v, R_d), each (N, N)."""
        ...

    def mass_jacobian(self, t: float, d: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """R_a alone."""
        ...

    def accept(self, d: np.ndarray) -> None:
        """An accepted step ended at d."""
        ...

    def record(self, t: float, d: np.ndarray, v: np.ndarray, a: np.ndarray):
        """What the caller keeps of an output row besides d, v, a."""
        ...


class StepFailure(Exception):
    """Newton did not converge (or left the finite numbers) on a step: ``t``, ``cause``."""

    def __init__(self, t: float, cause: str):
        self.t, self.cause = t, cause
        super().__init__(cause)


NEWTON_RTOL = 1e-10
MAX_ITERATIONS = 30
REFRESH_RATE = 0.2      # an iteration contracting more slowly than this refreshes J


def consistent_acceleration(system: ImplicitSystem, t: float, d: np.ndarray, v: np.ndarray,
                            a: np.ndarray | None = None, Ra: np.ndarray | None = None) -> tuple:
    """(a, R_a) with R(t, d, v, a) = 0: Newton on R_a (``system.mass_jacobian``; R is affine
    in a), starting from ``a`` with ``Ra`` if given (refreshed when it stops contracting)."""
    a = np.zeros(system.size) if a is None else a.copy()
    previous = math.inf
    for _ in range(MAX_ITERATIONS):
        if Ra is None:
            Ra = system.mass_jacobian(t, d, v, a)
        da = np.linalg.solve(Ra, -system.residual(t, d, v, a))
        a += da
        if not np.isfinite(a).all():
            raise StepFailure(t, "the accelerations are not finite")
        size = np.linalg.norm(da)
        if size <= NEWTON_RTOL * max(np.linalg.norm(a), 1e-300):
            return a, Ra
        if size > REFRESH_RATE * previous:
            Ra = None
        previous = size
    raise StepFailure(t, "no consistent acceleration (Newton did not converge)")


@dataclass
class Stepper:
    """Generalized-alpha steps of an :class:`ImplicitSystem` (module docstring)."""

    system: ImplicitSystem
    coef: GeneralizedAlpha
    iterations: int = 0
    factorizations: int = 0
    _J: np.ndarray | None = field(default=None, repr=False)
    _h: float | None = field(default=None, repr=False)

    def step(self, t: float, h: float, d, v, a) -> tuple:
        """(d1, v1, a1) after the step t -> t + h."""
        c, sys = self.coef, self.system
        am, af, beta, gamma = c.alpha_m, c.alpha_f, c.beta, c.gamma
        dp = d + h * v + h * h * (0.5 - beta) * a
        vp = v + h * (1.0 - gamma) * a
        tm = t + (1.0 - af) * h
        a1 = a.copy()
        previous = math.inf
        for it in range(MAX_ITERATIONS):
            d1, v1 = dp + h * h * beta * a1, vp + h * gamma * a1
            args = (tm, (1 - af) * d1 + af * d, (1 - af) * v1 + af * v, (1 - am) * a1 + am * a)
            if self._J is None or self._h != h:
                Ra, Rv, Rd = sys.jacobians(*args)
                self._J = (1 - am) * Ra + (1 - af) * (gamma * h * Rv + beta * h * h * Rd)
                self._h = h
                self.factorizations += 1
            r = sys.residual(*args)
            da = np.linalg.solve(self._J, -r)
            a1 = a1 + da
            self.iterations += 1
            size = np.linalg.norm(da * sys.scale) * beta * h * h
            if not (np.isfinite(size) and np.isfinite(a1).all()):
                raise StepFailure(tm, "Newton's iterates are not finite")
            if size <= NEWTON_RTOL * (np.linalg.norm(d1 * sys.scale) + 1e-300):
                return dp + h * h * beta * a1, vp + h * gamma * a1, a1
            if size > REFRESH_RATE * previous:
                self._J = None
            previous = size
        raise StepFailure(tm, f"Newton did not converge in {MAX_ITERATIONS} iterations")


@dataclass
class CoupledTrajectory:
    """Outputs (on the output grid: d, v and the consistent accelerations a, the system's
    ``record`` of each) and statistics of :func:`integrate_coupled`."""

    t: np.ndarray
    d: np.ndarray
    v: np.ndarray
    a: np.ndarray
    records: list
    completed: bool
    failure: StepFailure | None
    stats: dict
    a_step: np.ndarray | None = None   # generalized-alpha's own a at the rows (interpolated)


def _step_ratio(system, coef, h, a, a1, d1, peaks, rtol, atol, span) -> float:
    """The largest ratio of local error to tolerance over the error control's blocks."""
    ratios = []
    for k, idx in enumerate(system.blocks):
        err = local_error(h, coef.beta, float(np.linalg.norm(a1[idx] - a[idx])))
        peaks[k] = max(peaks[k], float(np.linalg.norm(d1[idx])))
        ratios.append(error_ratio(err, tolerance(rtol, atol[k], peaks[k], h, span)))
    return max(ratios)


class _Outputs:
    """The output rows: Hermite interpolants of a step's ends, with the consistent
    accelerations and the system's record taken at once (the system's state, e.g. a free
    body's attitude reference, is that of the step)."""

    def __init__(self, system, times: np.ndarray):
        self.system, self.times, self.k = system, times, 0
        self.t, self.d, self.v, self.a, self.records = [], [], [], [], []
        self.a_step = []     # generalized-alpha's a (interpolated) at the rows
        self.Ra = None       # the last output's R_a, reused while it contracts

    @property
    def done(self) -> bool:
        return self.k >= len(self.times)

    def add(self, t: float, d, v, a_step) -> None:
        """An output row from the step's (interpolated) d, v and a; its consistent a."""
        a, self.Ra = consistent_acceleration(self.system, t, d, v, a_step, self.Ra)
        self.t.append(t), self.d.append(d), self.v.append(v), self.a.append(a)
        self.a_step.append(a if a_step is None else a_step)
        self.records.append(self.system.record(t, d, v, a))
        self.k += 1

    def within(self, t: float, h: float, ends: tuple) -> None:
        """Every output time in (t, t + h] from the step's ends (d, v, a, d1, v1, a1)."""
        d = ends[0]
        while not self.done and self.times[self.k] <= t + h * (1 + 1e-12):
            s = min((self.times[self.k] - t) / h, 1.0)
            od, ov, oa = np.empty_like(d), np.empty_like(d), np.empty_like(d)
            hermite_into(s, h, *ends, od, ov, oa)
            self.add(float(self.times[self.k]), od, ov, oa)

    def trajectory(self, failure, stats) -> CoupledTrajectory:
        n = self.system.size
        arr = (lambda x: np.array(x) if x else np.zeros((0, n)))
        return CoupledTrajectory(np.array(self.t), arr(self.d), arr(self.v), arr(self.a),
                                 self.records, failure is None, failure, stats,
                                 arr(self.a_step))


def integrate_coupled(system: ImplicitSystem, t_end: float, dt: float, d0, v0, *,
                      rho_inf: float, output_every: int, rtol: float | None = None,
                      atol: list | None = None) -> CoupledTrajectory:
    """Steps from t = 0 to t_end: fixed steps dt, or error-controlled ones (``rtol``; dt then
    sets the first step and the output grid, every ``output_every`` steps of dt). After each
    accepted step (and its outputs) ``system.accept(d)`` moves what the system carries from
    step to step."""
    coef = GeneralizedAlpha.from_rho_inf(rho_inf)
    stepper = Stepper(system, coef)
    n_steps = step_count(t_end, dt)
    h_grid = t_end / n_steps
    out = _Outputs(system, np.unique(np.append(np.arange(0, n_steps + 1, output_every),
                                               n_steps)) * h_grid)
    d, v = np.asarray(d0, float).copy(), np.asarray(v0, float).copy()
    stats = {"steps": 0, "rejected_steps": 0, "smallest_step": math.inf, "largest_step": 0.0}
    peaks = [0.0] * len(system.blocks)
    atol = atol or [0.0] * len(system.blocks)
    t, h, r_prev, failure = 0.0, h_grid, 1.0, None
    try:
        out.add(0.0, d, v, None)
        a = out.a[0].copy()
        while not out.done:
            h = h_grid if rtol is None else min(h, t_end - t)
            d1, v1, a1 = stepper.step(t, h, d, v, a)
            if rtol is not None:
                r = _step_ratio(system, coef, h, a, a1, d1, peaks, rtol, atol, t_end)
                if r > 1.0 and h > 1e-12 * t_end:
                    stats["rejected_steps"] += 1
                    h *= retry_factor(r)
                    continue
            out.within(t, h, (d, v, a, d1, v1, a1))
            system.accept(d1)
            stats["steps"] += 1
            stats["smallest_step"] = min(stats["smallest_step"], h)
            stats["largest_step"] = max(stats["largest_step"], h)
            t, d, v, a = (stats["steps"] * h_grid if rtol is None else t + h), d1, v1, a1
            if rtol is not None:
                h *= next_factor(max(r, 1e-10), r_prev, GROWTH)
                r_prev = max(r, 1e-10)
    except StepFailure as exc:
        failure = exc
    stats.update(newton_iterations=stepper.iterations, jacobians=stepper.factorizations)
    return out.trajectory(failure, stats)
