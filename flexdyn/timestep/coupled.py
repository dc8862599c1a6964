"""Generalized-alpha with Newton for a small nonlinear system R(t, d, v, a) = 0: the carrier
that answers back (FORMULATION.md section 10), whose coordinates (a hinge angle, say) join
the panels' in one implicit system.

The balance holds at t_{k+1-alpha_f} with d, v weighted by alpha_f and a by alpha_m
(:mod:`flexdyn.timestep.alpha`); each step solves for a_{k+1} by modified Newton with the
Jacobian (1 - alpha_m) R_a + (1 - alpha_f) (gamma h R_v + beta h^2 R_d), kept across
iterations and steps and refreshed by the full model's rule (:mod:`flexdyn.timestep.reuse`:
an iteration that contracts slowly, or predicts too many iterations on it), and at the start
of a step after one that took ``REFRESH_START`` iterations or more (a kept Jacobian that
old costs more iterations than a fresh one). Newton has converged when the increment of
every block (the panels', the carrier's) is below ``NEWTON_RTOL`` of that block's size, as
the full model's Newton measures each panel against itself (:func:`increment_ratio`): a
norm of the whole state, which the carrier's angle dominates, would leave the panels'
coordinates a tolerance hundreds of times theirs, an error each step leaves with the same
sign. Where the
iteration on a Jacobian of another iterate stops contracting (an increment larger than the
one before), does not converge or leaves the finite numbers, the step is redone from its
predictor by Newton with the Jacobian refreshed at every iterate, before it fails: within
one step the Jacobian of a strongly bent panel can change too much for the old one to
converge (``nl`` at dt = 2 ms in tests/test_carrier_momentum.py). Error-controlled steps
use the one error control of :mod:`flexdyn.timestep.control`, applied to each block of
coordinates (the panels' modal coordinates, the carrier's angle) against its own peak, so
that a large rigid rotation does not loosen the control of the panels' vibration. Outputs between step ends are Hermite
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
from flexdyn.timestep.jit import kernel
from flexdyn.timestep.reuse import refresh_due


class ImplicitSystem(Protocol):
    """R(t, d, v, a) = 0 of N coordinates, affine in a, with its partial Jacobians."""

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
NEWTON_FLOOR = 1e-4     # a block's size counts at least this fraction of the whole state's
MAX_ITERATIONS = 30
# the causes of a StepFailure, worded once (also the compiled loop's, ``models.hinge_loop``)
NOT_FINITE = "Newton's iterates are not finite"
NOT_CONVERGED = f"Newton did not converge in {MAX_ITERATIONS} iterations"
ACCELERATIONS_NOT_FINITE = "the accelerations are not finite"
# the shared refresh rule's numbers (``timestep.reuse``): a Jacobian costs a few residuals
REFRESH_RATIO = 0.2     # an iteration contracting more slowly than this refreshes J
REFRESH_AFTER = 8       # ... as does one predicting more iterations than this on it
REFRESH_START = 3       # a step that took this many iterations refreshes J at the next one


@kernel
def increment_ratio(da, d1, scale, split, factor):
    """Newton's increment in units of its tolerance: the largest over the two blocks, the
    panels' [0, split) and the carrier's [split, N), of |factor da_b scale_b| /
    (NEWTON_RTOL (|d1_b scale_b| + NEWTON_FLOOR |d1 scale|)), factor = beta h^2 (the
    displacement of an increment da of the accelerations); converged at 1 or below. The
    floor keeps a block at rest from asking for round-off."""
    size_p, step_p, size_c, step_c = 0.0, 0.0, 0.0, 0.0
    for i in range(d1.shape[0]):
        x, y = d1[i] * scale[i], da[i] * scale[i] * factor
        if i < split:
            size_p, step_p = size_p + x * x, step_p + y * y
        else:
            size_c, step_c = size_c + x * x, step_c + y * y
    floor = NEWTON_FLOOR * math.sqrt(size_p + size_c)
    return max(math.sqrt(step_p) / (NEWTON_RTOL * (math.sqrt(size_p) + floor) + 1e-300),
               math.sqrt(step_c) / (NEWTON_RTOL * (math.sqrt(size_c) + floor) + 1e-300))


def consistent_acceleration(system: ImplicitSystem, t: float, d: np.ndarray, v: np.ndarray,
                            a: np.ndarray | None = None) -> np.ndarray:
    """a with R(t, d, v, a) = 0. R is affine in a (the accelerations enter the panels'
    equations, the motion and the loads linearly), so one solve on R_a at the state
    (``system.mass_jacobian``, whose columns by differences are exact for an affine R)
    from ``a`` (default 0) gives it to round-off."""
    a = np.zeros(system.size) if a is None else a
    Ra = system.mass_jacobian(t, d, v, a)
    a = a - np.linalg.solve(Ra, system.residual(t, d, v, a))
    if not np.isfinite(a).all():
        raise StepFailure(t, ACCELERATIONS_NOT_FINITE)
    return a


class _Stalled(Exception):
    """Modified Newton on a Jacobian from another iterate stopped contracting, did not
    converge, or left the finite numbers: the step is redone by Newton proper."""


@dataclass
class Stepper:
    """Generalized-alpha steps of an :class:`ImplicitSystem` (module docstring)."""

    system: ImplicitSystem
    coef: GeneralizedAlpha
    iterations: int = 0
    factorizations: int = 0
    retries: int = 0        # steps redone with the Jacobian refreshed at every iterate
    _parts: tuple | None = field(default=None, repr=False)   # (R_a, R_v, R_d) in use
    _J_inv: np.ndarray | None = field(default=None, repr=False)  # their combination's
    # inverse for _h (a few coordinates: one product per iteration instead of a solve)
    _h: float | None = field(default=None, repr=False)
    _last: int = field(default=0, repr=False)    # the last step's iterations

    def step(self, t: float, h: float, d, v, a) -> tuple:
        """(d1, v1, a1) after the step t -> t + h: modified Newton on the Jacobian kept from
        earlier iterations (``reuse.refresh_due`` refreshes it; a new h combines its kept
        partials anew); when the iteration stops contracting or does not converge on a
        Jacobian of another iterate, the step again from its predictor with the Jacobian
        refreshed at every iterate, before a failure; the Jacobian refreshed first after a
        step of ``REFRESH_START`` iterations or more."""
        start = self.iterations
        if self._last >= REFRESH_START:
            self._parts = None
        try:
            out = self._newton(t, h, d, v, a, every=False)
        except _Stalled:
            self.retries += 1
            self._parts = None
            out = self._newton(t, h, d, v, a, every=True)
        self._last = self.iterations - start
        return out

    @property
    def _split(self) -> int:
        """Where the carrier's block starts (``system.blocks``: the panels', the carrier's)."""
        return int(self.system.blocks[1][0])

    def _matrix(self, h: float) -> np.ndarray:
        """(1 - alpha_m) R_a + (1 - alpha_f) (gamma h R_v + beta h^2 R_d) of the kept parts."""
        c, (Ra, Rv, Rd) = self.coef, self._parts
        self._h = h
        return ((1 - c.alpha_m) * Ra
                + (1 - c.alpha_f) * (c.gamma * h * Rv + c.beta * h * h * Rd))

    def _newton(self, t: float, h: float, d, v, a, every: bool) -> tuple:
        """One Newton from the predictor: the Jacobian refreshed at every iterate (``every``)
        or by the rule; a modified one that fails raises :class:`_Stalled`."""
        c, sys = self.coef, self.system
        am, af, beta, gamma = c.alpha_m, c.alpha_f, c.beta, c.gamma
        dp = d + h * v + h * h * (0.5 - beta) * a
        vp = v + h * (1.0 - gamma) * a
        tm = t + (1.0 - af) * h
        a1 = a.copy()
        previous, on_jacobian, reused = 0.0, 0, False   # previous: 0 after a refresh
        for _ in range(MAX_ITERATIONS):
            d1, v1 = dp + h * h * beta * a1, vp + h * gamma * a1
            args = (tm, (1 - af) * d1 + af * d, (1 - af) * v1 + af * v, (1 - am) * a1 + am * a)
            try:
                fresh = self._parts is None or every
                if fresh:
                    self._parts = sys.jacobians(*args)
                    self.factorizations += 1
                    previous, on_jacobian = 0.0, 0
                if fresh or self._h != h:
                    self._J_inv = np.linalg.inv(self._matrix(h))
                reused = reused or not fresh
                r = sys.residual(*args)
            except StepFailure:
                if reused and not every:
                    raise _Stalled from None
                raise
            da = -(self._J_inv @ r)
            a1 = a1 + da
            self.iterations += 1
            on_jacobian += 1
            size = increment_ratio(da, d1, sys.scale, self._split, beta * h * h)
            if not (np.isfinite(size) and np.isfinite(a1).all()):
                if reused and not every:
                    raise _Stalled
                raise StepFailure(tm, NOT_FINITE)
            if size <= 1.0:
                return dp + h * h * beta * a1, vp + h * gamma * a1, a1
            if not every and previous > 0.0 and size > previous:
                raise _Stalled               # it stopped contracting on a reused Jacobian
            if refresh_due(size, previous, 1.0, on_jacobian, REFRESH_RATIO, REFRESH_AFTER):
                self._parts = None
            previous = size
        if reused and not every:
            raise _Stalled
        raise StepFailure(tm, NOT_CONVERGED)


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


def step_ratio(blocks, coef, h, a, a1, d1, peaks, rtol, atol, span) -> float:
    """The largest ratio of local error to tolerance over the error control's blocks (index
    arrays of the coordinates; ``peaks`` updated), also the full model's under a frame."""
    ratios = []
    for k, idx in enumerate(blocks):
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

    @property
    def done(self) -> bool:
        return self.k >= len(self.times)

    def add(self, t: float, d, v, a_step) -> None:
        """An output row from the step's (interpolated) d, v and a; its consistent a."""
        a = consistent_acceleration(self.system, t, d, v, a_step)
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


def output_times(n_steps: int, output_every: int, h_grid: float) -> np.ndarray:
    """The output grid: every ``output_every`` steps of h_grid, and the last."""
    return np.unique(np.append(np.arange(0, n_steps + 1, output_every), n_steps)) * h_grid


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
    out = _Outputs(system, output_times(n_steps, output_every, h_grid))
    d, v = np.asarray(d0, float).copy(), np.asarray(v0, float).copy()
    stats = {"steps": 0, "rejected_steps": 0, "smallest_step": math.inf, "largest_step": 0.0,
             "tolerance": rtol}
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
                r = step_ratio(system.blocks, coef, h, a, a1, d1, peaks, rtol, atol, t_end)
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
    stats.update(newton_iterations=stepper.iterations, jacobians=stepper.factorizations,
                 newton_retries=stepper.retries)
    return out.trajectory(failure, stats)
