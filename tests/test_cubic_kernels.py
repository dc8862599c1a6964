"""The compiled kernels of nl's equations (``timestep.cubic``) against numpy written here:
the cubic force and its tangent from the dense tensors, the blocked matrix-vector product,
and the linear forces from the operators' products against the operators themselves."""

from __future__ import annotations

import numpy as np
import pytest

from flexdyn.timestep import cubic

M = 11          # 66 pairs: eight-row blocks and a remainder


def symmetric(rng, shape):
    """A random tensor symmetric in all its indices."""
    import itertools

    T = rng.standard_normal(shape)
    perms = list(itertools.permutations(range(len(shape))))
    return sum(np.transpose(T, p) for p in perms) / len(perms)


@pytest.mark.parametrize("rows", [1, 7, 8, 9, 66])
def test_matvec_into_is_the_matrix_product(rows):
    rng = np.random.default_rng(rows)
    A, x, y = rng.standard_normal((rows, 29)), rng.standard_normal(29), np.empty(rows)
    cubic.matvec_into(A, x, y)
    assert np.allclose(y, A @ x, rtol=1e-14, atol=1e-13)


def test_internal_force_and_tangent_from_the_dense_tensors():
    rng = np.random.default_rng(0)
    B, C = symmetric(rng, (M,) * 3), symmetric(rng, (M,) * 4)
    d = rng.standard_normal(M)
    P = M * (M + 1) // 2
    f, Kt = np.empty(M), np.empty((M, M))
    Bp, Cp, pi, pj = cubic.pack(B, C)
    cubic.internal_force(Bp, Cp, pi, pj, d, np.empty(P), np.empty((M, M)), np.empty((M, M)),
                         f, Kt)
    f_ref = np.einsum("ijk,j,k->i", B, d, d) + np.einsum("ijkl,j,k,l->i", C, d, d, d)
    Kt_ref = 2 * np.einsum("ijk,k->ij", B, d) + 3 * np.einsum("ijkl,k,l->ij", C, d, d)
    assert np.allclose(f, f_ref, rtol=1e-13, atol=1e-12 * np.abs(f_ref).max())
    assert np.allclose(Kt, Kt_ref, rtol=1e-13, atol=1e-12 * np.abs(Kt_ref).max())
    step = 1e-6 * rng.standard_normal(M)       # Kt is the force's derivative
    f2 = np.empty(M)
    cubic.internal_force(Bp, Cp, pi, pj, d + step, np.empty(P), np.empty((M, M)),
                         np.empty((M, M)), f2, np.empty((M, M)))
    assert np.allclose(f2 - f, Kt @ step, rtol=1e-4, atol=1e-9)


@pytest.mark.parametrize("damping_terms", [1, 13])
def test_linear_forces_apply_the_linear_operators(damping_terms):
    rng = np.random.default_rng(damping_terms)
    L = 2
    K, G = rng.standard_normal((M, M)), rng.standard_normal((3, M, M))
    S, W = rng.standard_normal((3, M, M)), rng.standard_normal((6, M, M))
    Qc, D = rng.standard_normal((12 + L, M)), rng.standard_normal((damping_terms, M, M))
    mo = rng.standard_normal(9 + L)
    q, qd = rng.standard_normal(M), rng.standard_normal(M)
    Cg, Kl, Q = np.empty((M, M)), np.empty((M, M)), np.empty(M)
    cubic.linear_operators(mo, K, G, S, W, Qc, D, Cg, Kl, Q)
    s = np.empty(12 + L)
    cubic.motion_scalars(mo, s)
    Xq, Xv, out = np.empty((10, M)), np.empty((3 + damping_terms, M)), np.empty(M)
    cubic.linear_products(K, G, S, W, D, q, qd, Xq, Xv)
    cubic.linear_forces(s, mo[6:9], Qc, Xq, Xv, out)
    ref = Kl @ q + Cg @ qd - Q
    assert np.allclose(out, ref, rtol=1e-13, atol=1e-12 * np.abs(ref).max())
    # the scalars themselves: a_O, alpha, the omega pairs (PAIRS order), the loads' histories
    w = mo[6:9]
    pairs = [w[a] * w[b] for a, b in ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))]
    assert np.array_equal(s[:6], mo[:6]) and np.array_equal(s[12:], mo[9:])
    assert np.allclose(s[6:12], pairs, rtol=1e-15, atol=0)
