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
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from itertools import repeat
from typing import Callable, Protocol

import numpy as np

__all__ = ["GeneralizedAlpha", "LinearSystem", "State", "Trajectory", "integrate",
           "default_chunk"]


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
        Step size used (t_end - t_start is an integer multiple of it).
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


def default_chunk(n: int) -> int:
    """Steps per chunk for n modes: a power of two keeping a chunk's operators near 64 MB."""
    per_step = 8 * (6 * n * n + 8 * n)  # bytes: C, K, S, S^-1, G (n x (3n+1)), state rows
    steps = max(16, min(8192, (64 << 20) // per_step))
    return 1 << int(math.log2(steps))


def _step_count(span: float, dt: float) -> int:
    """Number of steps of size about dt covering span exactly (a step may shrink, never grow)."""
    return max(1, math.ceil(span / dt - 1e-9))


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



def _numba_jit():
    """numba's cached ``njit`` (numba ships with Debian's DOLFINx, through basix), or None.

    ``FLEXDYN_NO_NUMBA=1`` disables it."""
    if os.environ.get("FLEXDYN_NO_NUMBA"):
        return None
    try:
        import numba
    except ImportError:
        return None
    return numba.njit(cache=True, nogil=True)


_JIT = _numba_jit()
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
def _advance_varying_kernel(Z, C, K, Q, mass, newmark, am, h, dt, beta, gamma):  # pragma: no cover
    """Steps of a chunk whose C, K change every step, for numba: S_k and the right-hand
    side of :func:`_step_operators` formed in place and solved by Gaussian elimination
    with partial pivoting (no stacks of inverses)."""
    nt = Z.shape[0] - 1
    n = C.shape[1]
    S = np.empty((n, n))
    rhs = np.empty(n)
    wd = np.empty(n)
    wv = np.empty(n)
    cs, ks, ms = h * gamma, h * dt * beta, 1.0 - am
    kd, cv = h * dt * (0.5 - beta), h * (1.0 - gamma)
    for k in range(nt):
        for i in range(n):
            d_i = Z[k, 1 + i]
            v_i = Z[k, 1 + n + i]
            a_i = Z[k, 1 + 2 * n + i]
            wd[i] = d_i + h * v_i + kd * a_i
            wv[i] = v_i + cv * a_i
        for i in range(n):
            acc = Q[k, i]
            for j in range(n):
                acc -= K[k, i, j] * wd[j] + C[k, i, j] * wv[j] + am * mass[i, j] * Z[k, 1 + 2 * n + j]
                S[i, j] = ms * mass[i, j] + cs * C[k, i, j] + ks * K[k, i, j]
            rhs[i] = acc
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
        for i in range(n - 1, -1, -1):          # back substitution into a_{k+1}
            acc = rhs[i]
            for j in range(i + 1, n):
                acc -= S[i, j] * Z[k, 1 + 3 * n + j]
            Z[k, 1 + 3 * n + i] = acc / S[i, i]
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
        _COMPILED = True
    except Exception:  # a broken numba only costs speed
        _COMPILED = False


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


def integrate(system: LinearSystem, t_end: float, dt: float, *, rho_inf: float = 0.9,
              output_every: int = 1, q0: np.ndarray | None = None,
              v0: np.ndarray | None = None, start: State | None = None,
              bound: float | None = None,
              on_output: Callable[[np.ndarray, np.ndarray], None] | None = None,
              chunk: int | None = None, t0: float = 0.0,
              prefetch: bool = False) -> Trajectory:
    """Integrate M q'' + C(t) q' + K(t) q = Q(t) from t0 (or ``start``) to t_end.

    Parameters
    ----------
    system
        The linear system (:class:`LinearSystem`).
    t_end, dt
        End time and requested step. The step used is dt_eff = span / ceil(span/dt - 1e-9),
        so an integer number of steps ends on t_end (dt_eff <= dt; see ``Trajectory.dt``).
        When resuming with the step of ``start`` (within 1e-9 relative), that step and time
        grid are kept exactly.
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

    Returns
    -------
    Trajectory
        Outputs up to the last step reached (the offending step included if the run
        stopped on the bound; the last finite step if the state became non-finite).
    """
    n = int(system.n)
    mass = np.asarray(system.mass, dtype=float)
    if mass.shape != (n, n):
        raise ValueError(f"mass has shape {mass.shape}, expected ({n}, {n})")
    if not dt > 0:
        raise ValueError(f"dt must be positive, got {dt}")
    if output_every < 1:
        raise ValueError(f"output_every must be >= 1, got {output_every}")
    coef = GeneralizedAlpha.from_rho_inf(rho_inf)
    L = int(chunk) if chunk is not None else default_chunk(n)
    if L < 1:
        raise ValueError(f"chunk must be >= 1, got {chunk}")

    # Time grid t_k = grid_t0 + k h and the steps k_start..k_end.
    if start is None:
        t_start = float(t0)
        span = float(t_end) - t_start
        if not span > 0:
            raise ValueError(f"t_end = {t_end} must exceed the start time {t_start}")
        m = _step_count(span, dt)
        h, grid_t0, k_start = span / m, t_start, 0
        d0 = np.zeros(n) if q0 is None else np.asarray(q0, float).reshape(n)
        vel0 = np.zeros(n) if v0 is None else np.asarray(v0, float).reshape(n)
        C, K, Q = system.evaluate(np.array([t_start]))
        acc0 = np.linalg.solve(mass, Q[0] - C[0] @ vel0 - K[0] @ d0)
    else:
        t_start = float(start.t)
        span = float(t_end) - t_start
        if not span > 0:
            raise ValueError(f"t_end = {t_end} must exceed the start time {t_start}")
        m = _step_count(span, dt)
        h, k_start = span / m, int(start.step)
        grid_t0 = t_start - k_start * h
        if start.dt is not None and start.t0 is not None \
                and abs(span / m - start.dt) <= 1e-9 * start.dt:
            h, grid_t0 = float(start.dt), float(start.t0)
        d0, vel0, acc0 = (np.asarray(x, float).reshape(n) for x in (start.d, start.v, start.a))
    k_end = k_start + m

    # Output rows: the initial state, multiples of output_every, the last step.
    out_steps = np.arange((k_start // output_every + 1) * output_every, k_end, output_every)
    out_steps = np.concatenate(([k_start], out_steps, [k_end]))
    n_out = out_steps.size
    T = grid_t0 + out_steps * h
    T[0], T[-1] = t_start, (float(t_end) if h == span / m else grid_t0 + k_end * h)
    D, V, A = (np.empty((n_out, n)) for _ in range(3))
    D[0], V[0], A[0] = d0, vel0, acc0
    newmark = _newmark_matrix(coef, h)

    def finish(k: int, rows: int, completed: bool, reason: str) -> Trajectory:
        final = State(float(T[rows - 1]), int(k), D[rows - 1].copy(), V[rows - 1].copy(),
                      A[rows - 1].copy(), dt=h, t0=grid_t0)
        return Trajectory(T[:rows].copy(), D[:rows].copy(), V[:rows].copy(),
                          A[:rows].copy(), final, completed, reason, h,
                          out_steps[:rows].copy())

    emitted = 0                               # output rows passed to on_output

    def emit(hi: int) -> None:
        nonlocal emitted
        if on_output is not None and hi > emitted:
            on_output(T[emitted:hi].copy(), D[emitted:hi].copy())
        emitted = hi

    if not (np.isfinite(d0).all() and np.isfinite(vel0).all() and np.isfinite(acc0).all()):
        emit(1)
        return finish(k_start, 1, False, f"non-finite state at t = {t_start:.6g} s")

    edges = [k_start] + list(range((k_start // L + 1) * L, k_end, L)) + [k_end]
    chunks = list(zip(edges[:-1], edges[1:]))

    def build(i: int):
        k_a, k_b = chunks[i]
        return _chunk_operators(system, mass, coef, grid_t0, h, k_a, k_b)

    rows = 1                                  # output rows filled so far
    z = np.concatenate(([1.0], d0, vel0, acc0))
    pool = ThreadPoolExecutor(max_workers=1) if prefetch and len(chunks) > 1 else None
    try:
        pending = pool.submit(build, 0) if pool else None
        for i, (k_a, k_b) in enumerate(chunks):
            S_inv, G = pending.result() if pool else build(i)
            if pool and i + 1 < len(chunks):
                pending = pool.submit(build, i + 1)
            Z = np.empty((k_b - k_a + 1, 4 * n + 1))
            Z[0, :3 * n + 1] = z
            Z[1:, 0] = 1.0
            _advance(Z, (S_inv, G), newmark, mass, coef, h)
            fail = _first_failure(Z, n, bound)
            k_last = k_b
            if fail is not None:              # Z row j+1 (step k_a+j+1) failed
                j, what = fail
                k_last = k_a + j + (1 if what == "bound" else 0)
            lo = rows
            while rows < n_out and out_steps[rows] <= k_last:
                rows += 1
            X = Z[out_steps[lo:rows] - k_a, 1:3 * n + 1]
            D[lo:rows], V[lo:rows], A[lo:rows] = X[:, :n], X[:, n:2 * n], X[:, 2 * n:]
            if fail is None:
                emit(rows)
                z = Z[-1, :3 * n + 1].copy()
                continue
            if out_steps[rows - 1] != k_last:     # the last step reached is always output
                out_steps[rows], T[rows] = k_last, grid_t0 + k_last * h
                X = Z[k_last - k_a, 1:3 * n + 1]
                D[rows], V[rows], A[rows] = X[:n], X[n:2 * n], X[2 * n:]
                rows += 1
            emit(rows)
            t_fail = grid_t0 + (k_a + j + 1) * h
            reason = (f"non-finite state at t = {t_fail:.6g} s" if what == "non-finite"
                      else f"response exceeded bound {bound:g} at t = {t_fail:.6g} s")
            return finish(k_last, rows, False, reason)
        return finish(k_end, rows, True, "")
    finally:
        if pool:
            pool.shutdown(wait=True, cancel_futures=True)
