"""Time integration of the reduced equations (FORMULATION.md, section 4): the driver of the
time-stepping core (:mod:`flexdyn.timestep`) for linear time-varying systems

    M q'' + C(t) q' + K(t) q = Q(t),        M constant,

at fixed steps (chunks of steps, :mod:`flexdyn.timestep.linear`) or error-controlled ones
(:mod:`flexdyn.timestep.adaptive`, the one error control of :mod:`flexdyn.timestep.control`),
with the outputs on the run's output grid.

Chunk boundaries are multiples of the chunk size counted from step 0 of the time grid, so a
run resumed from a :class:`State` at a chunk boundary reproduces the uninterrupted run bit
for bit (elsewhere to rounding).

Error-controlled steps (``rtol``; FORMULATION.md section 9) need the system as fixed
matrices times scalar coefficients (:class:`Stacks`, :class:`StackedSystem`), since the
step times are not known in advance: the coefficients are sampled once, vectorized, on a
uniform table fine enough for cubic interpolation to be far below the tolerance
(:func:`flexdyn.timestep.table.coefficient_table`), and one compiled loop takes the steps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np

from flexdyn.timestep.adaptive import adaptive_kernel
from flexdyn.timestep.alpha import GeneralizedAlpha, newmark_matrix
from flexdyn.timestep.control import ErrorControl
from flexdyn.timestep.grid import State, TimeGrid, chunk_bounds, output_steps, step_count, time_grid
from flexdyn.timestep.linear import advance, chunk_operators, prepare
from flexdyn.timestep.table import coefficient_table


class LinearSystem(Protocol):
    """M q'' + C(t) q' + K(t) q = Q(t), with C, K, Q evaluated for many times at once."""

    n: int
    mass: np.ndarray  # (n, n), constant

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """C (nt, n, n), K (nt, n, n), Q (nt, n) at the times t (nt,)."""
        ...


@dataclass
class Trajectory:
    """Result of :func:`integrate`.

    Attributes
    ----------
    t, step
        Output times and their step indices (n_out,).
    d, v, a
        Displacements, velocities, accelerations at the output times (n_out, n).
    final
        Last state reached, to resume from.
    completed
        False if the run stopped early; ``reason`` then says why.
    dt
        Step size used (t_end - t_start is an integer multiple of it); with error control,
        the step of the output grid (the steps taken are in the statistics below).
    step
        Step index of each output row on that grid.
    accepted, rejected
        Steps taken, and steps rejected by the error control and redone (0 at fixed dt).
    smallest_step, largest_step
        Smallest and largest step taken (both dt at fixed dt).
    t_failed
        When the run stopped early: the time of the step that failed (else None).
    stop
        Why it stopped early: ``bound`` (the response exceeded the bound), ``non-finite``
        (a non-finite state) or ``newton`` (a nonlinear system's step failed); "" if not.
    """

    t: np.ndarray
    d: np.ndarray
    v: np.ndarray
    a: np.ndarray
    final: State
    completed: bool
    reason: str
    dt: float
    step: np.ndarray
    accepted: int = 0
    rejected: int = 0
    smallest_step: float = math.nan
    largest_step: float = math.nan
    t_failed: float | None = None
    stop: str = ""


def default_chunk(n: int) -> int:
    """Steps per chunk for n modes: a power of two keeping a chunk's operators near 64 MB."""
    per_step = 8 * (6 * n * n + 8 * n)  # bytes: C, K, S, S^-1, G (n x (3n+1)), state rows
    steps = max(16, min(8192, (64 << 20) // per_step))
    return 1 << int(math.log2(steps))


def _first_failure(Z: np.ndarray, n: int, bound: float | None) -> tuple[int, str] | None:
    """First row of Z[1:] whose state is not finite or exceeds the bound, and which."""
    X = Z[1:, 1:3 * n + 1]
    bad_nf = ~np.isfinite(X).all(axis=1)
    bad_b = np.abs(X[:, :n]).max(axis=1) > bound if bound is not None else np.zeros_like(bad_nf)
    bad = bad_nf | bad_b
    if not bad.any():
        return None
    j = int(np.argmax(bad))
    return j, ("non-finite" if bad_nf[j] else "bound")


class _Outputs:
    """The output rows of a run (times, step indices, states), handed to ``on_output`` as
    they are filled; ends as a :class:`Trajectory`."""

    def __init__(self, steps: np.ndarray, times: np.ndarray, n: int, on_output):
        self.steps, self.t, self.n = steps, times, n
        self.x = np.empty((len(steps), 3 * n))          # rows [d, v, a]
        self.rows = 0                                    # rows filled
        self.emitted = 0                                 # rows passed to on_output
        self.on_output = on_output

    def fill(self, X: np.ndarray) -> None:
        """Append the states X (rows, 3n) at the next output steps."""
        self.x[self.rows:self.rows + len(X)] = X
        self.rows += len(X)

    def add(self, step: int, t: float, x: np.ndarray) -> None:
        """Append a row off the planned output steps (the last step reached)."""
        self.steps[self.rows], self.t[self.rows] = step, t
        self.fill(x[None])

    def emit(self) -> None:
        if self.on_output is not None and self.rows > self.emitted:
            d = self.x[self.emitted:self.rows, :self.n]
            self.on_output(self.t[self.emitted:self.rows].copy(), d.copy())
        self.emitted = self.rows

    def trajectory(self, final_step: int, completed: bool, reason: str, dt: float,
                   grid: tuple[float | None, float | None], **stats) -> Trajectory:
        """The rows filled so far; ``final`` is the last of them, on the given grid (dt, t0)."""
        r, n = self.rows, self.n
        x = self.x[:r]
        d, v, a = x[:, :n].copy(), x[:, n:2 * n].copy(), x[:, 2 * n:].copy()
        final = State(float(self.t[r - 1]), int(final_step), d[-1].copy(), v[-1].copy(),
                      a[-1].copy(), dt=grid[0], t0=grid[1])
        return Trajectory(self.t[:r].copy(), d, v, a, final, completed, reason, dt,
                          self.steps[:r].copy(), **stats)


class _LinearStepper:
    """Chunks of a :class:`LinearSystem`: their operators and the compiled or numpy step
    loop (:mod:`flexdyn.timestep.linear`)."""

    def __init__(self, system: LinearSystem, mass: np.ndarray, coef: GeneralizedAlpha,
                 grid: TimeGrid, chunks: list):
        self.system, self.mass, self.coef, self.grid, self.chunks = system, mass, coef, grid, chunks
        self.newmark = newmark_matrix(coef, grid.h)
        self.reason = ""

    def advance(self, i: int, Z: np.ndarray) -> int:
        """Fill the rows of chunk i's array Z; all steps are done."""
        k_a, k_b = self.chunks[i]
        operators = chunk_operators(self.system, self.mass, self.coef, self.grid.origin,
                                    self.grid.h, k_a, k_b)
        advance(Z, operators, self.newmark, self.mass, self.coef, self.grid.h)
        return Z.shape[0] - 1


def _chunk_failure(Z: np.ndarray, done: int, n: int, bound: float | None,
                   stepper) -> tuple[int, int, str] | None:
    """(last step reached within the chunk, failing step, reason) or None if all went well.

    The last step reached is the offending one on the bound, the last finite one otherwise."""
    fail = _first_failure(Z[:done + 1], n, bound)
    if fail is not None:
        j, what = fail                      # Z row j + 1 failed
        return j + (1 if what == "bound" else 0), j + 1, what
    if done < Z.shape[0] - 1:
        return done, done + 1, stepper.reason
    return None


def _failure_reason(what: str, bound: float | None, t_fail: float) -> str:
    if what == "non-finite":
        return f"non-finite state at t = {t_fail:.6g} s"
    if what == "bound":
        return f"response exceeded bound {bound:g} at t = {t_fail:.6g} s"
    return what


def _run_fixed(stepper, grid: TimeGrid, out: _Outputs, z: np.ndarray, n: int,
               bound: float | None) -> Trajectory:
    """Step the chunks from the state row z = [1, d, v, a], filling the outputs."""
    stats = dict(accepted=0, rejected=0, smallest_step=grid.h, largest_step=grid.h)
    plan = out.steps.copy()
    for i, (k_a, k_b) in enumerate(stepper.chunks):
        Z = np.empty((k_b - k_a + 1, 4 * n + 1))
        Z[0, :3 * n + 1] = z
        Z[1:, 0] = 1.0
        done = stepper.advance(i, Z)
        failure = _chunk_failure(Z, done, n, bound, stepper)
        k_last = k_b if failure is None else k_a + failure[0]
        hi = out.rows + int(np.searchsorted(plan[out.rows:], k_last, side="right"))
        out.fill(Z[plan[out.rows:hi] - k_a, 1:3 * n + 1])
        stats["accepted"] = k_last - grid.first
        if failure is None:
            out.emit()
            z = Z[-1, :3 * n + 1].copy()
            continue
        if out.steps[out.rows - 1] != k_last:        # the last step reached is always output
            out.add(k_last, float(grid.time(k_last)), Z[k_last - k_a, 1:3 * n + 1])
        out.emit()
        t_fail = float(grid.time(k_a + failure[1]))
        stop = failure[2] if failure[2] in ("bound", "non-finite") else "newton"
        return out.trajectory(k_last, False, _failure_reason(failure[2], bound, t_fail),
                              grid.h, (grid.h, grid.origin), t_failed=t_fail, stop=stop,
                              **stats)
    return out.trajectory(grid.last, True, "", grid.h, (grid.h, grid.origin), **stats)


# --- error-controlled steps (FORMULATION.md section 9) ---------------------------------


@dataclass(frozen=True)
class Stacks:
    """The operators of M q'' + C(t) q' + K(t) q = Q(t) as fixed matrices and scalar
    coefficients (FORMULATION.md section 4: every reduced operator is a fixed matrix per
    motion scalar):

        K(t) = k0 + sum_c kc_c(t) k[c],   C(t) = sum_c cc_c(t) c[c],   Q(t) = sum_c qc_c(t) q[c].

    A constant part of C or Q (Rayleigh damping, a dead load) is an entry whose coefficient is 1.
    """

    k0: np.ndarray      # (n, n)
    k: np.ndarray       # (nk, n, n)
    c: np.ndarray       # (nc, n, n)
    q: np.ndarray       # (nq, n)


class StackedSystem(Protocol):
    """A linear system given as :class:`Stacks` and their coefficients, which the
    error-controlled (compiled) stepper needs, since its step times are not known ahead."""

    n: int
    mass: np.ndarray  # (n, n), constant

    def stacks(self) -> Stacks:
        ...

    def coefficients(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """kc (nt, nk), cc (nt, nc), qc (nt, nq) at the times t (nt,)."""
        ...


def evaluate_stacks(stacks: Stacks, kc: np.ndarray, cc: np.ndarray, qc: np.ndarray):
    """C (nt, n, n), K (nt, n, n), Q (nt, n) from the stacks and their coefficients: the
    ``evaluate`` of :class:`LinearSystem` for a :class:`StackedSystem`."""
    n = stacks.k0.shape[0]
    K = stacks.k0.ravel() + np.asarray(kc, float) @ np.reshape(stacks.k, (-1, n * n))
    C = np.asarray(cc, float) @ np.reshape(stacks.c, (-1, n * n))
    Q = np.asarray(qc, float) @ np.reshape(stacks.q, (-1, n))
    return C.reshape(-1, n, n), K.reshape(-1, n, n), Q


def _pruned_stacks(stacks: Stacks, values: np.ndarray, n: int):
    """k0, k, c, q and the table's columns, without the coefficients that stay zero."""
    k0 = np.ascontiguousarray(stacks.k0, float)
    k, c, q = (np.asarray(x, float) for x in (stacks.k, stacks.c, stacks.q))
    k, c, q = k.reshape(-1, n, n), c.reshape(-1, n, n), q.reshape(-1, n)
    if k0.shape != (n, n) or values.shape[1] != len(k) + len(c) + len(q):
        raise ValueError(f"stacks give k0 {k0.shape} and {len(k)} + {len(c)} + {len(q)} "
                         f"coefficients; coefficients(t) gives {values.shape[1]}")
    used = np.any(values != 0, axis=0)           # a NaN counts as used
    uk, uc, uq = np.split(used, [len(k), len(k) + len(c)])
    parts = (np.ascontiguousarray(x[u]) for x, u in ((k, uk), (c, uc), (q, uq)))
    return (k0, *parts, np.ascontiguousarray(values[:, used]))


def response_scale(mass: np.ndarray, k0: np.ndarray, Q: np.ndarray, d0: np.ndarray,
                   v0: np.ndarray, span: float) -> float:
    """A size of the response, for the default absolute tolerance: the largest of ||d0||,
    the quasi-static ||K0^-1 Q(t)|| over the sampled loads Q (nt, n), and the amplitude
    ||v0|| / omega_1 that v0 gives the lowest mode of (K0, M)."""
    finite = Q[np.isfinite(Q).all(axis=1)]
    static = np.linalg.lstsq(k0, finite.T, rcond=None)[0] if len(finite) else np.zeros((1, 1))
    w2 = np.linalg.eigvals(np.linalg.solve(mass, k0)).real
    w_low = math.sqrt(w2[w2 > 0].min()) if (w2 > 0).any() else 1.0 / span
    return float(max(np.linalg.norm(d0), np.linalg.norm(static, axis=0).max(initial=0.0),
                     np.linalg.norm(v0) / w_low))


def _window_ends(steps: np.ndarray, first: int, last: int, size: int) -> list[int]:
    """Output rows after which an error-controlled run reports (``on_output``): those of
    the fixed-step chunks of ``size`` steps on the output grid."""
    edges = [b for _, b in chunk_bounds(first, last, size)]
    return sorted({int(e) for e in np.searchsorted(steps, edges, side="right") if e > 1})


def _run_adaptive(system: StackedSystem, grid: TimeGrid, out: _Outputs, size: int,
                  coef: GeneralizedAlpha, mass: np.ndarray, x0: np.ndarray, dt: float,
                  bound: float | None, control: ErrorControl) -> Trajectory:
    """Error-controlled steps from the state x0 = [d, v, a], outputs interpolated at the
    output grid's times (:func:`flexdyn.timestep.adaptive.adaptive_kernel`)."""
    n, t_last = mass.shape[0], float(out.t[-1])
    span = t_last - grid.t_start
    table = coefficient_table(system, grid.t_start, t_last, max(1e-2 * control.rtol, 1e-13))
    k0, ks, cs, qs, values = _pruned_stacks(system.stacks(), table.values, n)
    atol = control.atol
    if atol is None:
        Q = values[::8, len(ks) + len(cs):] @ qs
        atol = control.rtol * response_scale(mass, k0, Q, x0[:n], x0[n:2 * n], span)
    h_max = control.dt_max or span / 50
    h_min = min(control.dt_min or 1e-10 * span, h_max)
    ctl = np.array([control.rtol, atol, span, h_min, h_max, bound or 0.0, coef.alpha_m,
                    coef.alpha_f, coef.beta, coef.gamma, t_last])
    x = np.concatenate([[grid.t_start, min(max(dt, h_min), h_max)], x0])
    stats = np.array([0.0, 0.0, math.inf, 0.0, np.linalg.norm(x0[:n]), math.nan, 1.0])
    prepare()
    status = 0
    for row_stop in _window_ends(out.steps, grid.first, grid.last, size):
        status, out.rows = adaptive_kernel(x, stats, ctl, np.ascontiguousarray(mass), k0, ks,
                                           cs, qs, values, table.t0, table.h, out.t, out.x,
                                           out.rows, row_stop)
        if status:
            break
        out.emit()
    return _adaptive_result(out, grid, x, stats, status, bound)


def _adaptive_result(out: _Outputs, grid: TimeGrid, x: np.ndarray, stats: np.ndarray,
                     status: int, bound: float | None) -> Trajectory:
    """The trajectory of :func:`_run_adaptive`; a stopped run ends on its last state."""
    counts = dict(accepted=int(stats[0]), rejected=int(stats[1]),
                  smallest_step=float(stats[2]) if stats[0] else math.nan,
                  largest_step=float(stats[3]) if stats[0] else math.nan)
    if status == 0:
        return out.trajectory(grid.last, True, "", grid.h, (grid.h, grid.origin), **counts)
    t = float(x[0])
    step = int(out.steps[out.rows - 1])
    if t > out.t[out.rows - 1]:                       # the last state reached is output
        step = max(step + 1, step_count(t - grid.origin, grid.h))
        out.add(step, t, x[2:])
    out.emit()
    t_fail = t if status == 1 else float(stats[5])
    stop = "bound" if status == 1 else "non-finite"
    return out.trajectory(step, False, _failure_reason(stop, bound, t_fail), grid.h, (None, None),
                          t_failed=t_fail, stop=stop, **counts)


def _initial_state(system, mass: np.ndarray, t: float, q0, v0, start: State | None):
    """d, v, a at the start: the state's, or q0, v0 (zero if None) and the consistent
    acceleration a_0 = M^-1 (Q - C v0 - K q0) at t."""
    n = mass.shape[0]
    if start is not None:
        return tuple(np.asarray(x, float).reshape(n) for x in (start.d, start.v, start.a))
    d0 = np.zeros(n) if q0 is None else np.asarray(q0, float).reshape(n)
    vel0 = np.zeros(n) if v0 is None else np.asarray(v0, float).reshape(n)
    if hasattr(system, "evaluate"):
        C, K, Q = system.evaluate(np.array([t]))
    else:
        C, K, Q = evaluate_stacks(system.stacks(), *system.coefficients(np.array([t])))
    force = C[0] @ vel0 + K[0] @ d0 - Q[0]
    return d0, vel0, np.linalg.solve(mass, -force)


def _check_control(control: ErrorControl, system) -> None:
    """One ValueError for bad tolerances, or a system that is not given as stacks."""
    control.check()
    if not (hasattr(system, "stacks") and hasattr(system, "coefficients")):
        raise ValueError("rtol needs a linear system given as stacks (StackedSystem: "
                         "stacks() and coefficients(t))")


def _checked_inputs(system, dt: float, output_every: int, chunk: int | None):
    """n, M and the chunk size, with one clear ValueError for a bad argument."""
    n = int(system.n)
    mass = np.asarray(system.mass, dtype=float)
    if mass.shape != (n, n):
        raise ValueError(f"mass has shape {mass.shape}, expected ({n}, {n})")
    if not dt > 0:
        raise ValueError(f"dt must be positive, got {dt}")
    if output_every < 1:
        raise ValueError(f"output_every must be >= 1, got {output_every}")
    size = int(chunk) if chunk is not None else default_chunk(n)
    if size < 1:
        raise ValueError(f"chunk must be >= 1, got {chunk}")
    return n, mass, size


def integrate(system: LinearSystem | StackedSystem, t_end: float, dt: float, *,
              rho_inf: float = 0.9, output_every: int = 1, q0: np.ndarray | None = None,
              v0: np.ndarray | None = None, start: State | None = None,
              bound: float | None = None,
              on_output: Callable[[np.ndarray, np.ndarray], None] | None = None,
              chunk: int | None = None, t0: float = 0.0,
              rtol: float | None = None, atol: float | None = None,
              dt_min: float | None = None, dt_max: float | None = None) -> Trajectory:
    """Integrate M q'' + C(t) q' + K(t) q = Q(t) from t0 (or
    ``start``) to t_end, at a fixed step or (``rtol``) an error-controlled one.

    Parameters
    ----------
    system
        The linear system (:class:`LinearSystem`); with ``rtol`` a :class:`StackedSystem`.
    t_end, dt
        End time and requested step. The step used is dt_eff = span / ceil(span/dt - 1e-9),
        so an integer number of steps ends on t_end (dt_eff <= dt; see ``Trajectory.dt``).
        When resuming with the step of ``start`` (within 1e-9 relative), that step and time
        grid are kept exactly (:func:`time_grid`). With ``rtol``, dt_eff sets the output
        grid (the times a fixed-step run would output) and dt the first trial step.
    rho_inf
        Spectral radius at infinite frequency of the generalized-alpha method, in [0, 1].
    output_every
        Output the steps whose index is a multiple of this. The initial state and the last
        step are always output.
    q0, v0
        Initial displacement and velocity at t0 (zero if None); the initial acceleration is
        the consistent one, a_0 = M^-1 (Q - C v0 - K q0) at t0. Ignored with ``start``.
    start
        Continue from this state (its d, v, a are used as they are). The first output row
        is that state again.
    bound
        Stop once max |d| exceeds it (response growing without bound).
    on_output
        Called after each chunk as ``on_output(t_rows, d_rows)`` with the rows output in
        that chunk (the first call includes the initial state).
    chunk
        Steps per chunk (default :func:`default_chunk`); chunks are aligned to multiples of
        it on the time grid.
    t0
        Start time when not resuming.
    rtol, atol
        Error-controlled steps (None: fixed steps of dt_eff), the one error control of
        :mod:`flexdyn.timestep.control` in the 2-norm of q: a global error of about rtol
        relative to the response. atol (units of q) defaults to rtol times
        :func:`response_scale`. Outputs are cubic Hermite interpolants of (d, v) between
        steps; the statistics are in the Trajectory.
    dt_min, dt_max
        Step bounds with ``rtol`` (default span * 1e-10 and span / 50); at dt_min a step is
        accepted whatever its error.

    Returns
    -------
    Trajectory
        Outputs up to the last step reached (the offending step included if the run
        stopped on the bound; the last finite step if the state became non-finite).
    """
    n, mass, size = _checked_inputs(system, dt, output_every, chunk)
    control = ErrorControl(float(rtol), atol, dt_min, dt_max) if rtol is not None else None
    if control is not None:
        _check_control(control, system)
    coef = GeneralizedAlpha.from_rho_inf(rho_inf)
    grid = time_grid(t_end, dt, t0=t0, start=start)
    d0, vel0, acc0 = _initial_state(system, mass, grid.t_start, q0, v0, start)
    out = _Outputs(*output_steps(grid, output_every), n, on_output)
    out.fill(np.concatenate([d0, vel0, acc0])[None])
    if not (np.isfinite(d0).all() and np.isfinite(vel0).all() and np.isfinite(acc0).all()):
        out.emit()
        return out.trajectory(grid.first, False, f"non-finite state at t = {grid.t_start:.6g} s",
                              grid.h, (grid.h, grid.origin), t_failed=grid.t_start,
                              stop="non-finite")
    if control is not None:
        return _run_adaptive(system, grid, out, size, coef, mass, out.x[0].copy(), dt, bound,
                             control)
    stepper = _LinearStepper(system, mass, coef, grid, chunk_bounds(grid.first, grid.last, size))
    return _run_fixed(stepper, grid, out, np.concatenate(([1.0], d0, vel0, acc0)), n, bound)
