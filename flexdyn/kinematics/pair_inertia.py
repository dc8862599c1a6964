"""The inertia terms of second order in q of a panel on a basis V (the ``nl`` model): its clamp
moment, angular momentum and inertia tensor (FORMULATION.md sections 7 and 10).

With u = sum_i V_i q_i and the mode-pair inertia tensor

    P_ij^{ab} = int rho V_i^a V_j^b dV        (m, m, 3, 3; P_ji^{ba} = P_ij^{ab}),

every integral of rho times a product of two displacement fields is a contraction of P:
N(p, r)^{ab} = int rho (V p)^a (V r)^b = p_i r_j P_ij^{ab}, whose axial vector
ax(N)_c = eps_cab N^ab is int rho (V p) x (V r). Write N = N(q, q) (symmetric) and
J2 = tr(N) I - N, the inertia of the displacement field (int rho (|u|^2 I - u u^T)).

Clamp moment. The panel's moment about its origin is M_O = -int rho (X + u) x a with
a = a_O + alpha x (X + u) + omega x (omega x (X + u)) + 2 omega x u' + u'' (+ alpha_R u',
the mass-proportional damping force, FORMULATION.md section 8). The load operators of
``modal_operators`` keep its part linear in q (X x a and u x a_rigid); the rest is
-int rho u x (alpha x u + omega x (omega x u) + 2 omega x u' + u'' + alpha_R u'), with
u x (alpha x u) = alpha |u|^2 - u (u . alpha), u x (omega x u') = omega (u . u') - u' (u . omega)
and u x (omega x (omega x u)) = (omega . u) (u x omega):

    M2 = -ax(N(q, q'' + alpha_R q')) - 2 [omega tr N(q, q') - N(q, q')^T omega]
         - J2 alpha - omega x (J2 omega)

(the last two: a rigid body of inertia J2). The force -int rho a is linear in u: exact already.

Angular momentum about the origin: int rho (X + u) x (v_O + omega x (X + u) + u'), whose
part of second order in q is

    H2 = J2 omega + ax(N(q, q'))         (u x (omega x u) = omega |u|^2 - u (u . omega)).

The kinetic energy's terms of second order, 1/2 omega . J2 omega + omega . ax(N(q, q')), are
those of section 4's spin softening and Coriolis operators (-1/2 q^T K_omega q and
-1/2 q^T G(omega) q'), which ``momentum.panel_energy`` already holds (tests/
test_pair_inertia.py checks these identities).
"""

from __future__ import annotations

import numpy as np

from flexdyn.kinematics.vectors import cross

_AX = ([1, 2, 0], [2, 0, 1])          # eps_cab N^ab = N[_AX] - N[_AX reversed]


def axial(N: np.ndarray) -> np.ndarray:
    """(..., 3) eps_cab N^ab of (..., 3, 3) N: int rho u x w for N = int rho u w^T."""
    return N[..., _AX[0], _AX[1]] - N[..., _AX[1], _AX[0]]


def products(P: np.ndarray, p: np.ndarray, *r: np.ndarray) -> list:
    """[(nt, 3, 3) N(p, r_k)] = p_i r_kj P_ij of rows p and each r_k (nt, m), with p's
    contraction computed once."""
    m = P.shape[0]
    X = (p @ P.reshape(m, 9 * m)).reshape(len(p), m, 9)        # p_i P_ij
    return [np.einsum("tjk,tj->tk", X, x).reshape(-1, 3, 3) for x in r]


def _trace(N: np.ndarray) -> np.ndarray:
    return N[..., 0, 0] + N[..., 1, 1] + N[..., 2, 2]


def field_inertia(N: np.ndarray) -> np.ndarray:
    """(..., 3, 3) J2 = tr(N) I - N of (..., 3, 3) N."""
    return _trace(N)[..., None, None] * np.eye(3) - N


def _mat_vec(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """A x over the last axes (broadcast)."""
    return (A @ x[..., None])[..., 0]


def _rigid_terms(J: np.ndarray, omega: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """-(J alpha + omega x J omega): a rigid body's d'Alembert moment."""
    return -(_mat_vec(J, alpha) + cross(omega, _mat_vec(J, omega)))


def _rate_terms(N: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """-2 [omega tr N - N^T omega] of N = N(q, q') (the Coriolis force's moment arm u)."""
    return -2.0 * (_trace(N)[..., None] * omega - _mat_vec(np.swapaxes(N, -1, -2), omega))


def clamp_moment(P: np.ndarray, omega: np.ndarray, alpha: np.ndarray, q: np.ndarray,
                 q_dot: np.ndarray, q_acc: np.ndarray) -> np.ndarray:
    """(nt, 3) M2 (module docstring) at rows of motion omega, alpha (nt, 3) and coordinates
    (nt, m); ``q_acc`` = q'' + alpha_R q'."""
    N_acc, N_rate, N = products(P, q, q_acc, q_dot, q)
    return (-axial(N_acc) + _rate_terms(N_rate, omega)
            + _rigid_terms(field_inertia(N), omega, alpha))


def acceleration_gradient(P: np.ndarray, q: np.ndarray,
                          Sq: np.ndarray | None = None) -> np.ndarray:
    """dM2/dq'' (3, m) = -ax N(q, e_j) at coordinates q (m,) (``Sq``: N(q, e_j) if known)."""
    Sq = np.tensordot(q, P, axes=(0, 0)) if Sq is None else Sq
    return -axial(Sq).T


def clamp_moment_gradients(P: np.ndarray, omega: np.ndarray, alpha: np.ndarray,
                           q: np.ndarray, q_dot: np.ndarray, q_acc: np.ndarray,
                           damping_alpha: float) -> tuple:
    """(dM2/dq, dM2/dq', dM2/dq''), each (3, m), at one row (omega, alpha (3,), the
    coordinates (m,); ``q_acc`` = q'' + alpha_R q', alpha_R = ``damping_alpha``)."""
    Sq = np.tensordot(q, P, axes=(0, 0))             # N(q, e_j), (m, 3, 3)
    d_acc = acceleration_gradient(P, q, Sq).T        # (m, 3)
    d_rate = _rate_terms(Sq, omega) + damping_alpha * d_acc
    R = np.tensordot(P, q, axes=(1, 0))              # N(e_i, q); N(q, e_i) = R_i^T
    d_q = (-axial(np.tensordot(P, q_acc, axes=(1, 0)))
           + _rate_terms(np.tensordot(P, q_dot, axes=(1, 0)), omega)
           + _rigid_terms(field_inertia(R + np.swapaxes(R, 1, 2)), omega, alpha))
    return d_q.T, d_rate.T, d_acc.T


def momentum(P: np.ndarray, omega: np.ndarray, q: np.ndarray, q_dot: np.ndarray) -> np.ndarray:
    """(nt, 3) H2 = J2 omega + ax(N(q, q')) (module docstring)."""
    N, N_rate = products(P, q, q, q_dot)
    return _mat_vec(field_inertia(N), omega) + axial(N_rate)
