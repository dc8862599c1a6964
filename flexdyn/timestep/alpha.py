"""The generalized-alpha method (Chung & Hulbert 1993; FORMULATION.md section 4): its
coefficients, the Newmark updates, and the dense solve of a step's small system.

With the Newmark updates

    d_{k+1} = d_k + dt v_k + dt^2 ((1/2 - beta) a_k + beta a_{k+1})
    v_{k+1} = v_k + dt ((1 - gamma) a_k + gamma a_{k+1})

the balance of every model holds at t_{k+1-alpha_f} = t_k + (1 - alpha_f) dt, with the
accelerations weighted by alpha_m: M a_{k+1-alpha_m} + F(t_{k+1-alpha_f}, d_{k+1-alpha_f},
v_{k+1-alpha_f}) = 0, x_{k+1-alpha} = (1 - alpha) x_{k+1} + alpha x_k.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexdyn.timestep.jit import kernel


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


def newmark_matrix(coef: GeneralizedAlpha, dt: float) -> np.ndarray:
    """The Newmark updates as a (3, 4) matrix: [d1, v1, a1] = N @ [d, v, a, a1]."""
    b, g = coef.beta, coef.gamma
    return np.array([[1.0, dt, dt * dt * (0.5 - b), dt * dt * b],
                     [0.0, 1.0, dt * (1.0 - g), dt * g],
                     [0.0, 0.0, 0.0, 1.0]])


@kernel
def newmark_next(Z, k, newmark, n):  # pragma: no cover - compiled by numba
    """Row k+1's [d, v, a] = newmark @ row k's [d, v, a, a1] (both kernels end a step so)."""
    for r in range(3):
        for i in range(n):
            acc = 0.0
            for c in range(4):
                acc += newmark[r, c] * Z[k, 1 + c * n + i]
            Z[k + 1, 1 + r * n + i] = acc


@kernel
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
