"""Generalized-alpha time integration of the reduced equations (FORMULATION.md, section 4).

The reduced model of a panel is the linear time-varying system

    M q'' + C(t) q' + K(t) q = Q(t),        M constant.

It is integrated with the generalized-alpha method of Chung & Hulbert (1993): with the
Newmark updates

    d_{k+1} = d_k + dt v_k + dt^2 ((1/2 - beta) a_k + beta a_{k+1})
    v_{k+1} = v_k + dt ((1 - gamma) a_k + gamma a_{k+1})

the balance holds at the intermediate time t_{k+1-alpha_f} = t_k + (1 - alpha_f) dt,

    M a_{k+1-alpha_m} + C v_{k+1-alpha_f} + K d_{k+1-alpha_f} = Q,
    x_{k+1-alpha} = (1 - alpha) x_{k+1} + alpha x_k,

with C, K, Q evaluated at that time (which keeps the scheme second-order accurate for
time-varying operators). Eliminating d_{k+1} and v_{k+1} leaves, per step,

    S_k a_{k+1} = Q_k - K_k d_k - (C_k + (1-alpha_f) dt K_k) v_k
                  - (alpha_m M + (1-alpha_f) dt (1-gamma) C_k
                     + (1-alpha_f) dt^2 (1/2-beta) K_k) a_k,
    S_k = (1-alpha_m) M + (1-alpha_f) gamma dt C_k + (1-alpha_f) beta dt^2 K_k.

For a linear system one step is thus an affine map of the state [d, v, a]. The operators of
a whole chunk of steps (the right-hand-side matrix G_k = [Q_k, -K_k, ...] and S_k^-1) are
built at once with batched numpy; the only sequential work left is three small matrix-vector
products per step. Chunks whose C and K do not change share a single S^-1.

Chunk boundaries are multiples of the chunk size counted from step 0 of the time grid, so a
run resumed from a :class:`State` at a chunk boundary reproduces the uninterrupted run bit
for bit (elsewhere to rounding).

A system with a state-dependent force, M q'' + F(t, q, q') = 0 (:class:`NonlinearSystem`,
e.g. a nonlinear reduced model), is stepped on the same grid, chunks and outputs by Newton's
method on the same balance (:func:`newton_step`), with the tangent (dF/dq, dF/dq') in place
of (K, C).

Error-controlled steps (``rtol``; FORMULATION.md section 9) need the system as fixed
matrices times scalar coefficients (:class:`Stacks`, :class:`StackedSystem`), since the
step times are not known in advance: the coefficients are sampled once, vectorized, on a
uniform table fine enough for cubic interpolation to be far below the tolerance
(:func:`coefficient_table`), and one compiled loop takes the steps, estimates each step's
local error by the predictor-corrector difference of Zienkiewicz & Xie (1991),
h^2 (beta - 1/6) (a_{k+1} - a_k), rejects and redoes the steps above tolerance, and
interpolates the outputs at the output times (cubic Hermite in d and v).
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from itertools import repeat
from typing import Callable, Protocol

import numpy as np

__all__ = ["CoefficientTable", "ErrorControl", "GeneralizedAlpha", "LinearSystem",
           "NonlinearSystem", "Stacks", "StackedSystem", "State", "TimeGrid", "Trajectory",
           "coefficient_table", "default_chunk", "evaluate_stacks", "integrate",
           "response_scale", "step_count", "default_dt", "solve_dense_inplace", "numba_jit",
           "time_grid"]


@dataclass(frozen=True)
class GeneralizedAlpha:
    """Coefficients of the generalized-alpha method (Chung & Hulbert 1993, eqs. 25, 17, 20).

    Attributes
    ----------
    rho_inf
        Spectral radius at infinite frequency, in [0, 1]; 1 is the trapezoidal rule (no
        numerical dissipation), 0 annihilates the highest frequencies in one step.
    alpha_m, alpha_f, beta, gamma
        Weights of the intermediate-time balance and the Newmark updates.
    """

    rho_inf: float
    alpha_m: float
    alpha_f: float
    beta: float
    gamma: float

    @classmethod
    def from_rho_inf(cls, rho_inf: float) -> "GeneralizedAlpha":
        """The second-order, unconditionally stable, optimally dissipative set for rho_inf."""
        rho = float(rho_inf)
        if not 0.0 <= rho <= 1.0:
            raise ValueError(f"rho_inf must lie in [0, 1], got {rho_inf}")
        alpha_m = (2.0 * rho - 1.0) / (rho + 1.0)
        alpha_f = rho / (rho + 1.0)
        gamma = 0.5 - alpha_m + alpha_f
        beta = 0.25 * (1.0 - alpha_m + alpha_f) ** 2
        return cls(rho, alpha_m, alpha_f, beta, gamma)


class LinearSystem(Protocol):
    """M q'' + C(t) q' + K(t) q = Q(t), with C, K, Q evaluated for many times at once."""

    n: int
    mass: np.ndarray  # (n, n), constant

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """C (nt, n, n), K (nt, n, n), Q (nt, n) at the times t (nt,)."""
        ...


class NonlinearSystem(Protocol):
    """M q'' + F(t, q, q') = 0 with a state-dependent force F, for Newton steps.

    For the linear system F = C(t) q' + K(t) q - Q(t) and the tangent is (K, C)."""

    n: int
    mass: np.ndarray  # (n, n), constant

    def residual(self, t: float, d: np.ndarray, v: np.ndarray) -> np.ndarray:
        """F(t, d, v), (n,)."""
        ...

    def tangent(self, t: float, d: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """dF/dd and dF/dv at (t, d, v), both (n, n)."""
        ...


@dataclass
class State:
    """Everything needed to continue a run exactly (checkpoint/resume).

    Attributes
    ----------
    t, step
        Time and index of the step on the time grid t_k = t0 + k dt.
    d, v, a
        Displacement, velocity and the generalized-alpha acceleration (n,). In
        generalized-alpha a_k is part of the state: it does not satisfy the balance at t_k.
    dt, t0
        The time grid the state was computed on (None for a state made by hand). Resuming
        with the same step size keeps this grid exactly.
    """

    t: float
    step: int
    d: np.ndarray
    v: np.ndarray
    a: np.ndarray
    dt: float | None = None
    t0: float | None = None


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


def _newmark_matrix(coef: GeneralizedAlpha, dt: float) -> np.ndarray:
    """The Newmark updates as a (3, 4) matrix: [d1, v1, a1] = N @ [d, v, a, a1]."""
    b, g = coef.beta, coef.gamma
    return np.array([[1.0, dt, dt * dt * (0.5 - b), dt * dt * b],
                     [0.0, 1.0, dt * (1.0 - g), dt * g],
                     [0.0, 0.0, 0.0, 1.0]])


def _step_operators(mass: np.ndarray, C: np.ndarray, K: np.ndarray, Q: np.ndarray,
                    coef: GeneralizedAlpha, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """S_k^-1 (nt, n, n) and G_k (nt, n, 3n+1) with S_k a_{k+1} = G_k @ [1, d_k, v_k, a_k].

    C, K (nt, n, n) and Q (nt, n) are the operators at the intermediate times
    t_k + (1 - alpha_f) dt (module docstring).
    """
    nt, n = Q.shape
    am, af, b, g = coef.alpha_m, coef.alpha_f, coef.beta, coef.gamma
    h = (1.0 - af) * dt
    work = np.empty_like(K)
    S = np.multiply(C, h * g)
    S += np.multiply(K, h * dt * b, out=work)
    S += (1.0 - am) * mass
    G = np.empty((nt, n, 3 * n + 1))
    G[:, :, 0] = Q
    np.negative(K, out=G[:, :, 1:n + 1])
    Gv = G[:, :, n + 1:2 * n + 1]
    np.multiply(K, -h, out=Gv)
    Gv -= C
    Ga = G[:, :, 2 * n + 1:]
    np.multiply(C, -h * (1.0 - g), out=Ga)
    Ga -= np.multiply(K, h * dt * (0.5 - b), out=work)
    Ga -= am * mass
    return np.linalg.inv(S), G


def _is_constant(X: np.ndarray) -> bool:
    """Whether all rows X[k] equal X[0] exactly (at once for broadcast views)."""
    if X.strides[0] == 0:
        return True
    return bool((X == X[:1]).all())


def _chunk_operators(system: LinearSystem, mass: np.ndarray, coef: GeneralizedAlpha,
                     t0: float, dt: float, k_a: int, k_b: int):
    """S^-1 and G of steps k_a..k_b-1 (:func:`_step_operators`).

    Either has leading dimension 1 when it does not change over the chunk: S^-1 when C and
    K are constant, G when Q is constant too.
    """
    t_mid = t0 + (np.arange(k_a, k_b) + (1.0 - coef.alpha_f)) * dt
    C, K, Q = system.evaluate(t_mid)
    C, K, Q = np.asarray(C, float), np.asarray(K, float), np.asarray(Q, float)
    nt, n = k_b - k_a, system.n
    if C.shape[0] == 1 and K.shape[0] == 1 and Q.shape[0] == 1 and nt > 1:
        # the system says it is constant over these times (leading dimension 1)
        C, K, Q = (np.broadcast_to(X, (nt,) + X.shape[1:]) for X in (C, K, Q))
    if C.shape != (nt, n, n) or K.shape != (nt, n, n) or Q.shape != (nt, n):
        raise ValueError(f"evaluate returned shapes {C.shape}, {K.shape}, {Q.shape} for "
                         f"{nt} times and n = {n}")
    if not (_is_constant(C) and _is_constant(K)):
        prepare()
        if _COMPILED:                         # solve each step in the compiled loop instead
            return None, tuple(np.ascontiguousarray(X) for X in (C, K, Q))
        return _step_operators(mass, C, K, Q, coef, dt)
    S_inv, G1 = _step_operators(mass, C[:1], K[:1], Q[:1], coef, dt)
    if _is_constant(Q):
        return S_inv, G1
    G = np.repeat(G1, nt, axis=0)
    G[:, :, 0] = Q
    return S_inv, G


def _advance_numpy(Z: np.ndarray, S_inv: np.ndarray, G: np.ndarray, newmark: np.ndarray) -> None:
    """Run the steps of one chunk in place.

    Z (nt+1, 4n+1) holds rows [1, d_k, v_k, a_k, a_{k+1}]; row 0 holds the chunk's initial
    state on entry, the other rows are filled. S_inv and G may have leading dimension 1
    (the same for every step).
    """
    nt = Z.shape[0] - 1
    n = G.shape[1]
    heads = Z[:-1, :3 * n + 1]                        # [1, d, v, a]
    quads = Z[:-1, 1:].reshape(nt, 4, n)              # [d, v, a, a1]
    a_next = Z[:-1, 3 * n + 1:]                       # a1, written by the solve
    nexts = Z[1:, 1:3 * n + 1].reshape(nt, 3, n)      # [d1, v1, a1] of the next row
    Gs = repeat(G[0], nt) if G.shape[0] == 1 else G
    Ss = repeat(S_inv[0], nt) if S_inv.shape[0] == 1 else S_inv
    rhs = np.empty(n)
    matmul = np.matmul
    for Gk, Sk, zh, an, z4, zn in zip(Gs, Ss, heads, a_next, quads, nexts):
        matmul(Gk, zh, out=rhs)
        matmul(Sk, rhs, out=an)
        matmul(newmark, z4, out=zn)


def numba_jit():
    """numba's cached ``njit`` (numba ships with Debian's DOLFINx, through basix), or None.

    ``FLEXDYN_NO_NUMBA=1`` disables it (one switch for every compiled loop of flexdyn).
    numba's coloured error messages are switched off: through colorama they write an ANSI
    reset to stdout at exit, after (or, from another MPI rank, into) ``--json`` output."""
    if os.environ.get("FLEXDYN_NO_NUMBA"):
        return None
    os.environ.setdefault("NUMBA_DISABLE_ERROR_MESSAGE_HIGHLIGHTING", "1")
    try:
        import numba
    except ImportError:
        return None
    return numba.njit(cache=True, nogil=True)


_JIT = numba_jit()
_kernel = _JIT if _JIT is not None else (lambda f: f)   # compiled loops, used only with numba


@_kernel
def _newmark_next(Z, k, newmark, n):  # pragma: no cover - compiled by numba
    """Row k+1's [d, v, a] = newmark @ row k's [d, v, a, a1] (both kernels end a step so)."""
    for r in range(3):
        for i in range(n):
            acc = 0.0
            for c in range(4):
                acc += newmark[r, c] * Z[k, 1 + c * n + i]
            Z[k + 1, 1 + r * n + i] = acc


@_kernel
def _advance_kernel(Z, S_inv, G, newmark):  # pragma: no cover - compiled by numba
    """The loop of :func:`_advance_numpy` written out for numba (same arithmetic)."""
    nt = Z.shape[0] - 1
    n = G.shape[1]
    m = 3 * n + 1
    const_s = S_inv.shape[0] == 1
    const_g = G.shape[0] == 1
    rhs = np.empty(n)
    for k in range(nt):
        gk = G[0] if const_g else G[k]
        sk = S_inv[0] if const_s else S_inv[k]
        for i in range(n):
            acc = 0.0
            for j in range(m):
                acc += gk[i, j] * Z[k, j]
            rhs[i] = acc
        for i in range(n):
            acc = 0.0
            for j in range(n):
                acc += sk[i, j] * rhs[j]
            Z[k, m + i] = acc
        _newmark_next(Z, k, newmark, n)


@_kernel
def solve_dense_inplace(S, rhs, out):  # pragma: no cover - compiled by numba
    """out = S^-1 rhs by Gaussian elimination with partial pivoting (S and rhs are
    overwritten; ``out`` may be a view, e.g. a row slice of the state table)."""
    n = rhs.shape[0]
    for c in range(n):                      # forward elimination, partial pivoting
        p = c
        big = abs(S[c, c])
        for r in range(c + 1, n):
            if abs(S[r, c]) > big:
                big, p = abs(S[r, c]), r
        if p != c:
            for j in range(c, n):
                S[c, j], S[p, j] = S[p, j], S[c, j]
            rhs[c], rhs[p] = rhs[p], rhs[c]
        for r in range(c + 1, n):
            f = S[r, c] / S[c, c]
            for j in range(c + 1, n):
                S[r, j] -= f * S[c, j]
            rhs[r] -= f * rhs[c]
    for i in range(n - 1, -1, -1):          # back substitution
        acc = rhs[i]
        for j in range(i + 1, n):
            acc -= S[i, j] * out[j]
        out[i] = acc / S[i, i]


@_kernel
def _solve_step(Z, k, C, K, Q, mass, S, rhs, wd, wv, am, h, dt, beta, gamma):  # pragma: no cover
    """Row k's a_{k+1} from its [d, v, a]: S_k and the right-hand side of
    :func:`_step_operators` formed in place for C, K (n, n), Q (n,), then solved by Gaussian
    elimination with partial pivoting (S and rhs are overwritten)."""
    n = C.shape[0]
    cs, ks, ms = h * gamma, h * dt * beta, 1.0 - am
    kd, cv = h * dt * (0.5 - beta), h * (1.0 - gamma)
    for i in range(n):
        d_i = Z[k, 1 + i]
        v_i = Z[k, 1 + n + i]
        a_i = Z[k, 1 + 2 * n + i]
        wd[i] = d_i + h * v_i + kd * a_i
        wv[i] = v_i + cv * a_i
    for i in range(n):
        acc = Q[i]
        for j in range(n):
            acc -= K[i, j] * wd[j] + C[i, j] * wv[j] + am * mass[i, j] * Z[k, 1 + 2 * n + j]
            S[i, j] = ms * mass[i, j] + cs * C[i, j] + ks * K[i, j]
        rhs[i] = acc
    solve_dense_inplace(S, rhs, Z[k, 1 + 3 * n:1 + 4 * n])


@_kernel
def _advance_varying_kernel(Z, C, K, Q, mass, newmark, am, h, dt, beta, gamma):  # pragma: no cover
    """Steps of a chunk whose C, K change every step, for numba (:func:`_solve_step`; no
    stacks of inverses)."""
    nt = Z.shape[0] - 1
    n = C.shape[1]
    S = np.empty((n, n))
    rhs = np.empty(n)
    wd = np.empty(n)
    wv = np.empty(n)
    for k in range(nt):
        _solve_step(Z, k, C[k], K[k], Q[k], mass, S, rhs, wd, wv, am, h, dt, beta, gamma)
        _newmark_next(Z, k, newmark, n)


_COMPILED = False   # whether the compiled loops load and run here (set by prepare)
_TRIED = False


def prepare() -> None:
    """Load (or compile, once per machine) the step loops, outside any timed stage."""
    global _COMPILED, _TRIED
    if _TRIED:
        return
    _TRIED = True
    if _JIT is None:
        return
    try:
        n = 1
        _advance_kernel(np.zeros((2, 4 * n + 1)), np.zeros((1, n, n)),
                        np.zeros((1, n, 3 * n + 1)), np.zeros((3, 4)))
        _advance_varying_kernel(np.zeros((2, 4 * n + 1)), np.zeros((1, n, n)), np.ones((1, n, n)),
                                np.zeros((1, n)), np.eye(n), np.zeros((3, 4)), 0.0, 1.0, 1.0,
                                0.25, 0.5)
        ctl = np.array([1.0, 1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.25, 0.5, 1.0] + list(CONTROLLER))
        _adaptive_kernel(np.array([0.0, 1.0, 0.0, 0.0, 0.0]), np.zeros(7), ctl, np.eye(n),
                         np.eye(n), np.zeros((1, n, n)), np.zeros((1, n, n)), np.zeros((1, n)),
                         np.zeros((5, 3)), 0.0, 1.0, np.array([0.0, 1.0]), np.zeros((2, 3 * n)),
                         1, 2)
        _COMPILED = True
    except Exception:  # a broken numba only costs speed: the loops run as Python
        _COMPILED = False
        for name in _LOOPS:
            globals()[name] = getattr(globals()[name], "py_func", globals()[name])


_LOOPS = ("_newmark_next", "solve_dense_inplace", "_advance_kernel", "_solve_step", "_advance_varying_kernel",
          "_cubic_weights_kernel", "interpolate_row_into", "_assemble", "_hermite_rows",
          "_trial_step", "_adaptive_kernel")


def _advance(Z: np.ndarray, operators: tuple, newmark: np.ndarray, mass: np.ndarray,
             coef: GeneralizedAlpha, dt: float) -> None:
    """Run the steps of one chunk in place, from :func:`_chunk_operators`' output:
    (S^-1, G), or (None, (C, K, Q)) for a time-varying chunk solved step by step."""
    prepare()
    S_inv, G = operators
    if S_inv is None:
        C, K, Q = G
        _advance_varying_kernel(Z, C, K, Q, np.ascontiguousarray(mass), newmark, coef.alpha_m,
                                (1.0 - coef.alpha_f) * dt, dt, coef.beta, coef.gamma)
    elif _COMPILED:
        _advance_kernel(Z, np.ascontiguousarray(S_inv), np.ascontiguousarray(G),
                        np.ascontiguousarray(newmark))
    else:
        _advance_numpy(Z, S_inv, G, newmark)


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


def step_count(span: float, dt: float) -> int:
    """Number of steps of size about dt covering span exactly (a step may shrink, never grow):
    the one step-count rule of every model (and of the output grid)."""
    return max(1, math.ceil(span / dt - 1e-9))


STEPS_PER_PERIOD = 20     # default dt: this many steps per period of the fastest mode kept
MIN_STEPS = 200           # ... and at least this many steps per run


def default_dt(omega_max: float, t_end: float) -> float:
    """The default step when neither ``--dt`` nor the scene's ``dt`` is given: a
    twentieth of the period 2 pi / omega_max of the fastest retained mode (rad/s), at most
    t_end / 200 (and t_end / 200 when omega_max <= 0). The one default-dt rule of every
    model."""
    dt = t_end / MIN_STEPS
    if omega_max > 0:
        dt = min(dt, 2 * math.pi / omega_max / STEPS_PER_PERIOD)
    return float(dt)


@dataclass(frozen=True)
class TimeGrid:
    """The fixed-step grid t_k = origin + k h of a run over the steps first..last.

    Attributes
    ----------
    t_start, t_end
        Where the run starts (t0 or the resumed state's time) and ends.
    h, origin
        Step and the time of step 0.
    first, last
        Step indices of t_start and of the last step.
    exact_end
        Whether h divides the span exactly, so the last output time is t_end itself
        (False only when a resumed run keeps its state's grid).
    """

    t_start: float
    t_end: float
    h: float
    origin: float
    first: int
    last: int
    exact_end: bool

    def time(self, k):
        """t_k = origin + k h (scalars or arrays of k)."""
        return self.origin + k * self.h


def time_grid(t_end: float, dt: float, *, t0: float = 0.0, start: State | None = None) -> TimeGrid:
    """The time grid of a fresh run from t0, or of a run resumed from ``start``.

    The step is span / step_count(span, dt), so an integer number of steps ends on t_end;
    a resumed run whose state carries a grid with that step (within 1e-9 relative) keeps
    that grid exactly, which makes the resumed run equal the uninterrupted one.
    """
    t_start = float(t0) if start is None else float(start.t)
    span = float(t_end) - t_start
    if not span > 0:
        raise ValueError(f"t_end = {t_end} must exceed the start time {t_start}")
    m = step_count(span, dt)
    h, first = span / m, 0 if start is None else int(start.step)
    origin = t_start - first * h
    if start is not None and start.dt is not None and start.t0 is not None \
            and abs(span / m - start.dt) <= 1e-9 * start.dt:
        h, origin = float(start.dt), float(start.t0)
    return TimeGrid(t_start, float(t_end), h, origin, first, first + m, h == span / m)


def output_steps(grid: TimeGrid, every: int) -> tuple[np.ndarray, np.ndarray]:
    """Output step indices and times: the first step, multiples of ``every``, the last."""
    inner = np.arange((grid.first // every + 1) * every, grid.last, every)
    steps = np.concatenate(([grid.first], inner, [grid.last]))
    times = grid.time(steps)
    times[0] = grid.t_start
    if grid.exact_end:
        times[-1] = grid.t_end
    return steps, times


def chunk_bounds(first: int, last: int, size: int) -> list[tuple[int, int]]:
    """Steps [k_a, k_b) of each chunk: boundaries at the multiples of size from step 0."""
    edges = [first] + list(range((first // size + 1) * size, last, size)) + [last]
    return list(zip(edges[:-1], edges[1:]))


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
    """Chunks of a :class:`LinearSystem`: their operators (optionally built one chunk ahead
    in a second thread) and the compiled or numpy step loop."""

    def __init__(self, system: LinearSystem, mass: np.ndarray, coef: GeneralizedAlpha,
                 grid: TimeGrid, chunks: list, prefetch: bool):
        self.system, self.mass, self.coef, self.grid, self.chunks = system, mass, coef, grid, chunks
        self.newmark = _newmark_matrix(coef, grid.h)
        self.pool = ThreadPoolExecutor(max_workers=1) if prefetch and len(chunks) > 1 else None
        self.pending = None
        self.reason = ""

    def _build(self, i: int):
        k_a, k_b = self.chunks[i]
        return _chunk_operators(self.system, self.mass, self.coef, self.grid.origin,
                                self.grid.h, k_a, k_b)

    def _operators(self, i: int):
        if self.pool is None:
            return self._build(i)
        if self.pending is None:
            self.pending = self.pool.submit(self._build, i)
        operators = self.pending.result()
        self.pending = self.pool.submit(self._build, i + 1) if i + 1 < len(self.chunks) else None
        return operators

    def advance(self, i: int, Z: np.ndarray) -> int:
        """Fill the rows of chunk i's array Z (:func:`_advance_numpy`); all steps are done."""
        _advance(Z, self._operators(i), self.newmark, self.mass, self.coef, self.grid.h)
        return Z.shape[0] - 1

    def close(self) -> None:
        if self.pool is not None:
            self.pool.shutdown(wait=True, cancel_futures=True)


NEWTON_TOL = 1e-12    # relative change of the state that ends the Newton iterations
NEWTON_MAX = 25       # iterations before a step is declared failed


def newton_step(system: NonlinearSystem, mass: np.ndarray, coef: GeneralizedAlpha, h: float,
                t: float, d: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray | None:
    """a_{k+1} of one generalized-alpha step of M q'' + F(t, q, q') = 0 by Newton's method,
    or None when it does not converge.

    The balance (1 - alpha_m) M a_{k+1} + alpha_m M a_k + F(t_{k+1-alpha_f}, d_{k+1-alpha_f},
    v_{k+1-alpha_f}) = 0 (module docstring) has the Jacobian S of the linear case with the
    tangent (dF/dd, dF/dv) in place of (K, C); a linear F converges in one iteration.
    """
    am, af, b, g = coef.alpha_m, coef.alpha_f, coef.beta, coef.gamma
    t_m = t + (1.0 - af) * h
    d_pred, v_pred = d + h * v + h * h * (0.5 - b) * a, v + h * (1.0 - g) * a
    a1 = a.copy()
    for _ in range(NEWTON_MAX):
        d1, v1 = d_pred + h * h * b * a1, v_pred + h * g * a1
        d_m, v_m = (1.0 - af) * d1 + af * d, (1.0 - af) * v1 + af * v
        r = mass @ ((1.0 - am) * a1 + am * a) + system.residual(t_m, d_m, v_m)
        K_t, C_t = system.tangent(t_m, d_m, v_m)
        J = (1.0 - am) * mass + (1.0 - af) * (b * h * h * np.asarray(K_t) + g * h * np.asarray(C_t))
        delta = np.linalg.solve(J, r)
        a1 = a1 - delta
        if not np.isfinite(a1).all():
            return None
        scale = np.linalg.norm(d1) + h * np.linalg.norm(v1) + h * h * np.linalg.norm(a1)
        if b * h * h * np.linalg.norm(delta) <= NEWTON_TOL * scale:
            return a1
    return None


class _NewtonStepper:
    """Chunks of a :class:`NonlinearSystem`, stepped one by one with :func:`newton_step`."""

    def __init__(self, system: NonlinearSystem, mass: np.ndarray, coef: GeneralizedAlpha,
                 grid: TimeGrid, chunks: list):
        self.system, self.mass, self.coef, self.grid, self.chunks = system, mass, coef, grid, chunks
        self.newmark = _newmark_matrix(coef, grid.h)
        self.reason = ""

    def advance(self, i: int, Z: np.ndarray) -> int:
        """Fill chunk i's rows of Z; the number of steps done (fewer if Newton failed)."""
        k_a, n = self.chunks[i][0], self.system.n
        for j in range(Z.shape[0] - 1):
            x = Z[j, 1:3 * n + 1]
            a1 = newton_step(self.system, self.mass, self.coef, self.grid.h,
                             float(self.grid.time(k_a + j)), x[:n], x[n:2 * n], x[2 * n:])
            if a1 is None:
                t_fail = float(self.grid.time(k_a + j + 1))
                self.reason = f"Newton iterations did not converge at t = {t_fail:.6g} s"
                return j
            Z[j, 3 * n + 1:] = a1
            Z[j + 1, 1:3 * n + 1] = (self.newmark @ Z[j, 1:].reshape(4, n)).ravel()
        return Z.shape[0] - 1

    def close(self) -> None:
        pass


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


def _cubic_weights(s):
    """Weights of the cubic through samples 0..3 at local coordinate s (scalar or array)."""
    return (-(s - 1.0) * (s - 2.0) * (s - 3.0) / 6.0, s * (s - 2.0) * (s - 3.0) / 2.0,
            -s * (s - 1.0) * (s - 3.0) / 2.0, s * (s - 1.0) * (s - 2.0) / 6.0)


_cubic_weights_kernel = _kernel(_cubic_weights)


def interpolate_rows(values: np.ndarray, t0: float, h: float, t: np.ndarray) -> np.ndarray:
    """Piecewise-cubic interpolation (4 nearest samples) of values (N+1, m) sampled at
    t0 + k h, at the times t; the numpy twin of :func:`interpolate_row_into`."""
    x = (t - t0) / h
    j = np.clip(np.floor(x).astype(np.int64) - 1, 0, len(values) - 4)
    w = _cubic_weights(x - j)
    return sum(w[i][:, None] * values[j + i] for i in range(4))


@_kernel
def interpolate_row_into(values, t0, h, t, out):  # pragma: no cover - compiled by numba
    """out (m,) = the cubic interpolation of :func:`interpolate_rows` at the time t."""
    x = (t - t0) / h
    j = min(max(int(math.floor(x)) - 1, 0), values.shape[0] - 4)
    w0, w1, w2, w3 = _cubic_weights_kernel(x - j)
    for c in range(values.shape[1]):
        out[c] = w0 * values[j, c] + w1 * values[j + 1, c] + w2 * values[j + 2, c] \
            + w3 * values[j + 3, c]


CONTROLLER = (2.0, 0.9, 0.35, 0.2)   # largest growth, safety, PI exponents (Gustafsson 1991)
TABLE_START = 512        # intervals of the first coefficient table
TABLE_MAX = 1 << 18      # and at most


@dataclass
class CoefficientTable:
    """The coefficients [kc, cc, qc] sampled at t0 + k h, k = 0..N (values (N+1, m)), so
    that the compiled stepper interpolates them (cubic) at any step's time."""

    t0: float
    h: float
    values: np.ndarray
    error: float             # largest relative interpolation error found at midpoints


def coefficient_table(system: StackedSystem, t_a: float, t_b: float,
                      tol: float) -> CoefficientTable:
    """Sample the system's coefficients on [t_a, t_b], doubling the samples until the cubic
    interpolation is within tol of the exact values at every midpoint (relative to each
    coefficient's largest value), or TABLE_MAX intervals; the midpoints join the table."""
    def sample(t):
        return np.concatenate([np.asarray(c, float).reshape(len(t), -1)
                               for c in system.coefficients(t)], axis=1)

    N = TABLE_START
    values = sample(np.linspace(t_a, t_b, N + 1))
    while True:
        h = (t_b - t_a) / N
        mids = t_a + (np.arange(N) + 0.5) * h
        exact = sample(mids)
        with np.errstate(invalid="ignore"):
            miss = np.abs(interpolate_rows(values, t_a, h, mids) - exact)
        merged = np.empty((2 * N + 1, values.shape[1]))
        merged[0::2], merged[1::2] = values, exact
        finite = np.where(np.isfinite(merged), np.abs(merged), 0.0)
        scale = np.maximum(finite.max(axis=0), 1e-300)
        error = float((np.where(np.isfinite(miss), miss, 0.0) / scale).max(initial=0.0))
        if error <= tol or 2 * N >= TABLE_MAX:
            return CoefficientTable(float(t_a), h / 2, merged, error)
        values, N = merged, 2 * N


@_kernel
def _assemble(w, k0, ks, cs, qs, K, C, Q):  # pragma: no cover - compiled by numba
    """K, C, Q at one time from the stacks and the interpolated coefficients w = [kc, cc, qc]."""
    n = k0.shape[0]
    nk, nc = ks.shape[0], cs.shape[0]
    for i in range(n):
        for j in range(n):
            acc = k0[i, j]
            for c in range(nk):
                acc += w[c] * ks[c, i, j]
            K[i, j] = acc
            acc = 0.0
            for c in range(nc):
                acc += w[nk + c] * cs[c, i, j]
            C[i, j] = acc
        acc = 0.0
        for c in range(qs.shape[0]):
            acc += w[nk + nc + c] * qs[c, i]
        Q[i] = acc


@_kernel
def _hermite_rows(Z, t, h, out_t, out_x, row, n):  # pragma: no cover - compiled by numba
    """Fill the output rows whose times lie in (t, t + h] from the step's end states (rows 0
    and 1 of Z): d by the cubic Hermite interpolant of (d, v) at both ends, v by its
    derivative, a linearly. Returns the next row to fill."""
    while row < out_t.shape[0] and out_t[row] <= t + h:
        s = (out_t[row] - t) / h
        s2, s3 = s * s, s * s * s
        h00, h10, h01, h11 = 2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, 3 * s2 - 2 * s3, s3 - s2
        g00, g10, g01, g11 = (6 * s2 - 6 * s) / h, 3 * s2 - 4 * s + 1, (6 * s - 6 * s2) / h, \
            3 * s2 - 2 * s
        for i in range(n):
            d0, v0, a0 = Z[0, 1 + i], Z[0, 1 + n + i], Z[0, 1 + 2 * n + i]
            d1, v1, a1 = Z[1, 1 + i], Z[1, 1 + n + i], Z[1, 1 + 2 * n + i]
            out_x[row, i] = h00 * d0 + h10 * h * v0 + h01 * d1 + h11 * h * v1
            out_x[row, n + i] = g00 * d0 + g10 * v0 + g01 * d1 + g11 * v1
            out_x[row, 2 * n + i] = (1.0 - s) * a0 + s * a1
        row += 1
    return row


@_kernel
def _trial_step(Z, t, h, w, table, tab_t0, tab_h, k0, ks, cs, qs, mass, mats, vecs, newmark,
                ctl):  # pragma: no cover - compiled by numba
    """One generalized-alpha step of size h from Z row 0 into row 1 (the operators at
    t + (1 - alpha_f) h from the table) and its local error estimate (Zienkiewicz & Xie
    1991): e = h^2 (beta - 1/6) (a_{k+1} - a_k), returned as ||e||_2 (inf if not finite).
    mats (3, n, n) and vecs (4, n) are work space."""
    n = mass.shape[0]
    am, af, beta, gamma = ctl[6], ctl[7], ctl[8], ctl[9]
    K, C, S = mats[0], mats[1], mats[2]
    Q, rhs, wd, wv = vecs[0], vecs[1], vecs[2], vecs[3]
    interpolate_row_into(table, tab_t0, tab_h, t + (1.0 - af) * h, w)
    _assemble(w, k0, ks, cs, qs, K, C, Q)
    _solve_step(Z, 0, C, K, Q, mass, S, rhs, wd, wv, am, (1.0 - af) * h, h, beta, gamma)
    newmark[0, 0], newmark[0, 1], newmark[0, 2], newmark[0, 3] = \
        1.0, h, h * h * (0.5 - beta), h * h * beta
    newmark[1, 0], newmark[1, 1], newmark[1, 2], newmark[1, 3] = \
        0.0, 1.0, h * (1.0 - gamma), h * gamma
    newmark[2, 0], newmark[2, 1], newmark[2, 2], newmark[2, 3] = 0.0, 0.0, 0.0, 1.0
    _newmark_next(Z, 0, newmark, n)
    err = 0.0
    for i in range(n):
        e = Z[0, 1 + 3 * n + i] - Z[0, 1 + 2 * n + i]
        err += e * e
        if not math.isfinite(Z[1, 1 + i]) or not math.isfinite(Z[1, 1 + n + i]):
            return math.inf
    err = h * h * abs(beta - 1.0 / 6.0) * math.sqrt(err)
    return err if math.isfinite(err) else math.inf


@_kernel
def _adaptive_kernel(x, stats, ctl, mass, k0, ks, cs, qs, table, tab_t0, tab_h, out_t,
                     out_x, row, row_stop):  # pragma: no cover - compiled by numba
    """Error-controlled steps from the state x = [t, h, d, v, a] (h: the next trial step)
    until the output row row_stop is filled, the end or a failure; x, stats and the output
    rows are updated in place. Returns (status, next row): 0 done, 1 bound exceeded (x is
    the offending state), 2 non-finite (x is the last finite state, stats[5] the time).

    A step is accepted if r = ||e|| / ((atol + rtol max_k ||d_k||) h / span) <= 1 (error
    per unit step: the local errors of the whole run add up to about the tolerance; r ~ h^2)
    and the next step is h 0.9 r_k^-0.35 r_{k-1}^0.2 (PI control, Gustafsson 1991), within
    [0.2 h, 2 h] and [dt_min, dt_max]; a rejected step is redone at h max(0.2, 0.9 r^-1/2),
    and the step after it does not grow.
    ctl = [rtol, atol, span, dt_min, dt_max, bound, alpha_m, alpha_f, beta, gamma, t_end,
    largest growth, safety, exponents of r_k and r_{k-1}] (``CONTROLLER``);
    stats = [accepted, rejected, smallest, largest, max ||d||, t_failed, r_{k-1}]."""
    n = mass.shape[0]
    rtol, atol, span, h_min, h_max, bound, t_end = ctl[0], ctl[1], ctl[2], ctl[3], ctl[4], \
        ctl[5], ctl[10]
    Z = np.zeros((2, 4 * n + 1))
    Z[0, 1:3 * n + 1] = x[2:]
    w = np.empty(table.shape[1])
    mats, vecs, newmark = np.zeros((3, n, n)), np.zeros((4, n)), np.zeros((3, 4))
    t, h, grow, status = x[0], x[1], ctl[11], 0
    while row < row_stop and t < t_end:
        last = t_end - t <= h
        if last:
            h = t_end - t
        elif t_end - t < 2.0 * h:              # two even steps rather than a sliver
            h = 0.5 * (t_end - t)
        err = _trial_step(Z, t, h, w, table, tab_t0, tab_h, k0, ks, cs, qs, mass, mats, vecs,
                          newmark, ctl)
        if err == math.inf:
            stats[5], status = t + h, 2
            break
        d_norm = 0.0
        for i in range(n):
            d_norm += Z[1, 1 + i] * Z[1, 1 + i]
        d_max = max(stats[4], math.sqrt(d_norm))
        tol = (atol + rtol * d_max) * h / span
        ratio = err / tol if tol > 0 else (0.0 if err == 0 else math.inf)
        if ratio > 1.0 and h > h_min * (1.0 + 1e-9):
            stats[1] += 1
            h, grow = max(h_min, h * max(0.2, ctl[12] / math.sqrt(ratio))), 1.0
            continue
        r = max(ratio, 1e-10)
        factor = ctl[12] * r ** (-ctl[13]) * max(stats[6], 1e-10) ** ctl[14]
        stats[6] = r
        row = _hermite_rows(Z, t, h, out_t, out_x, row, n)
        t = t_end if last else t + h
        stats[0] += 1
        stats[2], stats[3], stats[4] = min(stats[2], h), max(stats[3], h), d_max
        Z[0, 1:3 * n + 1] = Z[1, 1:3 * n + 1]
        h, grow = min(h_max, max(h_min, h * min(grow, max(0.2, factor)))), ctl[11]
        if bound > 0:
            for i in range(n):
                if abs(Z[0, 1 + i]) > bound:
                    status = 1
            if status == 1:
                break
    x[0], x[1] = t, h
    x[2:] = Z[0, 1:3 * n + 1]
    return status, row


@dataclass(frozen=True)
class ErrorControl:
    """Tolerances and step bounds of an error-controlled run (see :func:`integrate`)."""

    rtol: float
    atol: float | None = None
    dt_min: float | None = None
    dt_max: float | None = None

    def check(self, system) -> None:
        """One ValueError naming the bad argument."""
        if not (math.isfinite(self.rtol) and self.rtol > 0):
            raise ValueError(f"rtol must be positive and finite, got {self.rtol}")
        if self.atol is not None and not (math.isfinite(self.atol) and self.atol >= 0):
            raise ValueError(f"atol must be >= 0 and finite, got {self.atol}")
        for name in ("dt_min", "dt_max"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive and finite, got {value}")
        if self.dt_min is not None and self.dt_max is not None and self.dt_min > self.dt_max:
            raise ValueError(f"dt_min = {self.dt_min} exceeds dt_max = {self.dt_max}")
        if _is_nonlinear(system) or not (hasattr(system, "stacks")
                                         and hasattr(system, "coefficients")):
            raise ValueError("rtol needs a linear system given as stacks (StackedSystem: "
                             "stacks() and coefficients(t))")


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
    output grid's times (:func:`_adaptive_kernel`)."""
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
                    coef.alpha_f, coef.beta, coef.gamma, t_last] + list(CONTROLLER))
    x = np.concatenate([[grid.t_start, min(max(dt, h_min), h_max)], x0])
    stats = np.array([0.0, 0.0, math.inf, 0.0, np.linalg.norm(x0[:n]), math.nan, 1.0])
    prepare()
    status = 0
    for row_stop in _window_ends(out.steps, grid.first, grid.last, size):
        status, out.rows = _adaptive_kernel(x, stats, ctl, np.ascontiguousarray(mass), k0, ks,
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
    acceleration a_0 = M^-1 (Q - C v0 - K q0), resp. -M^-1 F(t, q0, v0), at t."""
    n = mass.shape[0]
    if start is not None:
        return tuple(np.asarray(x, float).reshape(n) for x in (start.d, start.v, start.a))
    d0 = np.zeros(n) if q0 is None else np.asarray(q0, float).reshape(n)
    vel0 = np.zeros(n) if v0 is None else np.asarray(v0, float).reshape(n)
    if _is_nonlinear(system):
        force = np.asarray(system.residual(t, d0, vel0), float)
    else:
        if hasattr(system, "evaluate"):
            C, K, Q = system.evaluate(np.array([t]))
        else:
            C, K, Q = evaluate_stacks(system.stacks(), *system.coefficients(np.array([t])))
        force = C[0] @ vel0 + K[0] @ d0 - Q[0]
    return d0, vel0, np.linalg.solve(mass, -force)


def _is_nonlinear(system) -> bool:
    return hasattr(system, "residual") and hasattr(system, "tangent")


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


def integrate(system: LinearSystem | NonlinearSystem, t_end: float, dt: float, *,
              rho_inf: float = 0.9, output_every: int = 1, q0: np.ndarray | None = None,
              v0: np.ndarray | None = None, start: State | None = None,
              bound: float | None = None,
              on_output: Callable[[np.ndarray, np.ndarray], None] | None = None,
              chunk: int | None = None, t0: float = 0.0, prefetch: bool = False,
              rtol: float | None = None, atol: float | None = None,
              dt_min: float | None = None, dt_max: float | None = None) -> Trajectory:
    """Integrate M q'' + C(t) q' + K(t) q = Q(t) (or M q'' + F(t, q, q') = 0) from t0 (or
    ``start``) to t_end, at a fixed step or (``rtol``) an error-controlled one.

    Parameters
    ----------
    system
        The linear system (:class:`LinearSystem`), or a :class:`NonlinearSystem` (one
        that has ``residual`` and ``tangent``), stepped by Newton's method; with ``rtol``
        a :class:`StackedSystem`.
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
    prefetch
        Build the next chunk's operators in a second thread while stepping this one (the
        results are identical; it pays only with a free core and an optimized BLAS).
    rtol, atol
        Error-controlled steps (None: fixed steps of dt_eff). The local error estimate of
        Zienkiewicz & Xie, ||h^2 (beta - 1/6) (a_{k+1} - a_k)||_2, is kept below
        (atol + rtol max_j ||d_j||) h / (t_end - t_start) per step, so that the global
        error is about rtol relative to the response (tolerance proportional, at second
        order in the steps). atol (units of q) defaults to rtol times
        :func:`response_scale`. Outputs are cubic Hermite interpolants of (d, v) between
        steps; the statistics are in the Trajectory.
    dt_min, dt_max
        Step bounds with ``rtol`` (default span * 1e-10 and span / 50); at dt_min a step is
        accepted whatever its error.

    Returns
    -------
    Trajectory
        Outputs up to the last step reached (the offending step included if the run
        stopped on the bound; the last finite step if the state became non-finite or
        Newton's method failed).
    """
    n, mass, size = _checked_inputs(system, dt, output_every, chunk)
    control = ErrorControl(float(rtol), atol, dt_min, dt_max) if rtol is not None else None
    if control is not None:
        control.check(system)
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
    chunks = chunk_bounds(grid.first, grid.last, size)
    if _is_nonlinear(system):
        stepper = _NewtonStepper(system, mass, coef, grid, chunks)
    else:
        stepper = _LinearStepper(system, mass, coef, grid, chunks, prefetch)
    try:
        return _run_fixed(stepper, grid, out, np.concatenate(([1.0], d0, vel0, acc0)), n, bound)
    finally:
        stepper.close()
