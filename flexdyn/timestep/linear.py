"""The fixed-step loops of a linear time-varying system M q'' + C(t) q' + K(t) q = Q(t)
(FORMULATION.md section 4), by chunks of steps (:mod:`flexdyn.timestep.integrate` drives them).

Eliminating d_{k+1} and v_{k+1} from the generalized-alpha balance (:mod:`.alpha`) leaves,
per step,

    S_k a_{k+1} = Q_k - K_k d_k - (C_k + (1-alpha_f) dt K_k) v_k
                  - (alpha_m M + (1-alpha_f) dt (1-gamma) C_k
                     + (1-alpha_f) dt^2 (1/2-beta) K_k) a_k,
    S_k = (1-alpha_m) M + (1-alpha_f) gamma dt C_k + (1-alpha_f) beta dt^2 K_k,

with C, K, Q at t_k + (1 - alpha_f) dt. One step is thus an affine map of the state
[d, v, a]. The operators of a whole chunk of steps (G_k = [Q_k, -K_k, ...] and S_k^-1) are
built at once with batched numpy; the only sequential work left is three small
matrix-vector products per step. Chunks whose C and K do not change share a single S^-1;
chunks whose C, K change every step are solved step by step in a compiled loop.

The state table Z of a chunk has rows [1, d_k, v_k, a_k, a_{k+1}].
"""

from __future__ import annotations

from itertools import repeat

import numpy as np

from flexdyn.timestep.alpha import GeneralizedAlpha, newmark_next, solve_dense_inplace
from flexdyn.timestep.jit import JIT, kernel, python_fallback


def step_operators(mass: np.ndarray, C: np.ndarray, K: np.ndarray, Q: np.ndarray,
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


def chunk_operators(system, mass: np.ndarray, coef: GeneralizedAlpha,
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
        return step_operators(mass, C, K, Q, coef, dt)
    S_inv, G1 = step_operators(mass, C[:1], K[:1], Q[:1], coef, dt)
    if _is_constant(Q):
        return S_inv, G1
    G = np.repeat(G1, nt, axis=0)
    G[:, :, 0] = Q
    return S_inv, G


def advance_numpy(Z: np.ndarray, S_inv: np.ndarray, G: np.ndarray, newmark: np.ndarray) -> None:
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


@kernel
def advance_kernel(Z, S_inv, G, newmark):  # pragma: no cover - compiled by numba
    """The loop of :func:`advance_numpy` written out for numba (same arithmetic)."""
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
        newmark_next(Z, k, newmark, n)


@kernel
def solve_step(Z, k, C, K, Q, mass, S, rhs, wd, wv, am, h, dt, beta, gamma):  # pragma: no cover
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


@kernel
def advance_varying_kernel(Z, C, K, Q, mass, newmark, am, h, dt, beta, gamma):  # pragma: no cover
    """Steps of a chunk whose C, K change every step, for numba (:func:`solve_step`; no
    stacks of inverses)."""
    nt = Z.shape[0] - 1
    n = C.shape[1]
    S = np.empty((n, n))
    rhs = np.empty(n)
    wd = np.empty(n)
    wv = np.empty(n)
    for k in range(nt):
        solve_step(Z, k, C[k], K[k], Q[k], mass, S, rhs, wd, wv, am, h, dt, beta, gamma)
        newmark_next(Z, k, newmark, n)


def advance(Z: np.ndarray, operators: tuple, newmark: np.ndarray, mass: np.ndarray,
             coef: GeneralizedAlpha, dt: float) -> None:
    """Run the steps of one chunk in place, from :func:`chunk_operators`' output:
    (S^-1, G), or (None, (C, K, Q)) for a time-varying chunk solved step by step."""
    prepare()
    S_inv, G = operators
    if S_inv is None:
        C, K, Q = G
        advance_varying_kernel(Z, C, K, Q, np.ascontiguousarray(mass), newmark, coef.alpha_m,
                                (1.0 - coef.alpha_f) * dt, dt, coef.beta, coef.gamma)
    elif _COMPILED:
        advance_kernel(Z, np.ascontiguousarray(S_inv), np.ascontiguousarray(G),
                        np.ascontiguousarray(newmark))
    else:
        advance_numpy(Z, S_inv, G, newmark)


_COMPILED = False   # whether the compiled loops load and run here (set by prepare)
_TRIED = False


def compiled() -> bool:
    """Whether the compiled loops run here (after :func:`prepare`)."""
    return _COMPILED


def prepare() -> None:
    """Load (or compile, once per machine) the step loops of the core, outside any timed
    stage; with a broken numba every kernel falls back to Python (``jit.python_fallback``)."""
    global _COMPILED, _TRIED
    if _TRIED:
        return
    _TRIED = True
    if JIT is None:
        return
    from flexdyn.timestep import adaptive

    try:
        n = 1
        advance_kernel(np.zeros((2, 4 * n + 1)), np.zeros((1, n, n)),
                       np.zeros((1, n, 3 * n + 1)), np.zeros((3, 4)))
        advance_varying_kernel(np.zeros((2, 4 * n + 1)), np.zeros((1, n, n)),
                               np.ones((1, n, n)), np.zeros((1, n)), np.eye(n),
                               np.zeros((3, 4)), 0.0, 1.0, 1.0, 0.25, 0.5)
        adaptive.warm_up()
        _COMPILED = True
    except Exception:  # a broken numba only costs speed: the loops run as Python
        _COMPILED = False
        python_fallback()
