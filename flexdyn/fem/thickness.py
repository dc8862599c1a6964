"""Thickness coordinates: the conditioning of very thin panels (FORMULATION.md section 11).

In a thin panel's nodal unknowns the thickness-stretch stiffness int E33(u) S33 dV is
(L/t)^2 larger than the bending it sits beside; the mid-surface transverse displacement w
(the same at every node of a through-thickness column) has none of it in exact
arithmetic, but the assembled entries carry round-off eps * E A / t, which shifts a
bending eigenvalue by eps (L/t)^4 relative: O(1) at t/L = 1e-4 (bench/bench_thin.py).
No scaling, MUMPS option or shift removes it, nor does a change of variables of the
assembled K: the information is lost in the assembly.

What does: in every column of nodes x_i = (x, y, z_i) write the displacement as Legendre
coefficients in z, u(z_i) = sum_k P_k(zeta_i) c_k (``T``), split

    K_e = K_r + K_33,   K_r = int S(E_r(du)) : E_r(v) dV,   E_r = E without its 33 entry,

(``forms.stress_work``, the element's own quadrature) and use

    K' = T^T K_r T + Z (T^T K_33 T) Z,    M' = T^T M T,

Z zeroing the rows and columns of the columns' mean w (c_0 of u3): K_33 vanishes on them
identically (E33(c_0 e_3) = 0 and tr E(c_0 e_3) = 0 on the prismatic columns of the box
meshes), so only round-off is removed.

Like :mod:`flexdyn.fem.modes`, importing this module loads none of the finite-element stack. K' is K_e in the coefficients to round-off
eps (L/t)^2, and the modes and static solutions are solved in them and mapped back,
u = T c. Measured on a 1 m x 20 mm strip (nu = 0, 20 x 1 x 1 Q2, sri): omega_1..4 within
0.01 % of Euler-Bernoulli at t/L = 1e-4 (nodal: -44 %..+98 %), 0.13 % at 1e-5 (nodal:
MUMPS fails or x250).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class ThicknessBasis:
    """K_e and M in thickness coordinates c (u = T c) and the map T (module docstring)."""

    T: object     # PETSc.Mat, nodal values from coefficients
    K: object     # PETSc.Mat, K' (constrained dofs: T = I, diagonal 1)
    M: object     # PETSc.Mat, M'
    T_inv: object  # PETSc.Mat, coefficients from nodal values

    def to_nodal(self, c):
        """u = T c (a new PETSc Vec)."""
        u = self.T.createVecLeft()
        self.T.mult(c, u)
        return u

    def coefficients(self, u):
        """c = T^-1 u (a new PETSc Vec): a nodal vector in thickness coordinates."""
        c = self.T_inv.createVecLeft()
        self.T_inv.mult(u, c)
        return c

    def restrict(self, b):
        """T^T b: a load on the nodal dofs as a load on the coefficients (a new Vec)."""
        c = self.T.createVecRight()
        self.T.multTranspose(b, c)
        return c


def stretch_free_strain(e):
    """A 3x3 strain tensor without its thickness-stretch entry e33 (x3: the thickness)."""
    import ufl

    return e - e[2, 2] * ufl.as_matrix([[0, 0, 0], [0, 0, 0], [0, 0, 1]])


def stretch_free_stiffness(forms):
    """K_r: the elastic stiffness of ``forms.PanelForms`` with E33 taken out of both the
    strain and its variation (the stress, quadrature and element are the same)."""
    from flexdyn.fem.forms import stress_work

    def strain(w):
        return stretch_free_strain(forms.small_strain(w))

    return stress_work(strain(forms.du), strain(forms.v), forms.material, forms.quad)


def legendre_columns(V, M, length: float):
    """T and T^-1 for the through-thickness node columns of V, and the global rows of the
    columns' mean transverse displacement (c_0 of u3). Columns whose dofs are all constrained (zero
    mass diagonal) keep T = I. None when the nodes do not form columns of equal size."""
    from flexdyn.fem import compat

    comm = V.mesh.comm
    x, first = compat.owned_nodes(V)
    fixed = M.getDiagonal().array.reshape(-1, 3)[:, 0] == 0.0
    gathered = comm.allgather((x, first + np.arange(len(x)), fixed))
    xs = np.concatenate([g[0] for g in gathered])
    ids = np.concatenate([g[1] for g in gathered])
    fixed_all = np.concatenate([g[2] for g in gathered])
    key = np.round(xs[:, :2] / (1e-9 * length)).astype(np.int64)
    _, column = np.unique(key, axis=0, return_inverse=True)
    column = column.ravel()
    order = np.lexsort((xs[:, 2], column))        # by column, then by z
    counts = np.bincount(column)
    n = int(counts[0])
    if not np.all(counts == n) or n < 2:
        return None
    nodes = ids[order].reshape(-1, n)             # (columns, n) global node ids, z ascending
    z = xs[order, 2].reshape(-1, n)
    free = ~fixed_all[order].reshape(-1, n).all(axis=1)
    mine = (nodes >= first) & (nodes < first + len(x))
    zeta = (2 * z - z[:, :1] - z[:, -1:]) / (z[:, -1:] - z[:, :1])
    vander = np.polynomial.legendre.legvander(zeta, n - 1)      # (column, node a, coeff b)
    vander[~free] = np.eye(n)                                   # constrained: T = I
    k = np.arange(3)[None, None, :, None]
    shape = (len(nodes), n, 3, n)
    rows = np.broadcast_to(3 * nodes[:, :, None, None] + k, shape)
    cols = np.broadcast_to(3 * nodes[:, None, None, :] + k, shape)
    vals = np.broadcast_to(vander[:, :, None, :], shape)
    keep = np.broadcast_to(mine[:, :, None, None], shape) & (vals != 0.0)
    T = compat.matrix_from_rows(M, rows[keep], cols[keep], vals[keep])
    # T^-1: coefficient b (row at node b's index) from the column's nodal values
    inv = np.broadcast_to(np.linalg.inv(vander)[:, :, None, :], shape)
    keep = np.broadcast_to(mine[:, :, None, None], shape) & (inv != 0.0)
    T_inv = compat.matrix_from_rows(M, rows[keep], cols[keep], inv[keep])
    owner = free & mine[:, 0]                     # coefficient b lives at node b's index
    mean_w = 3 * nodes[owner, 0] + 2
    return T, T_inv, np.array(mean_w, dtype=np.int64)


def thickness_basis(forms, bcs, K, M, length: float) -> ThicknessBasis | None:
    """K_e (``K``, assembled with 1 on the constrained diagonal) and M in thickness
    coordinates; None when V's nodes do not form through-thickness columns."""
    from flexdyn.fem import compat

    columns = legendre_columns(forms.V, M, length)
    if columns is None:
        return None
    T, T_inv, mean_w = columns
    K_r = compat.assemble_matrix(compat.compile_form(stretch_free_stiffness(forms)), bcs,
                                 diagonal=1.0)
    K_33 = K.copy()
    compat.add_matrix(K_33, -1.0, K_r, same_pattern=True)     # one form's pattern
    stretch = compat.triple_product(K_33, T)
    compat.zero_rows_columns(stretch, mean_w)
    K_c = compat.triple_product(K_r, T)
    compat.add_matrix(K_c, 1.0, stretch, same_pattern=True)   # P^T A P of one pattern
    for A in (K_r, K_33, stretch):
        A.destroy()
    return ThicknessBasis(T=T, K=K_c, M=compat.triple_product(M, T), T_inv=T_inv)
