"""Stage 5b: the enriched basis and the exactly cubic reduced internal force of the
nonlinear reduced model ``nl`` (FORMULATION.md section 5).

Basis V = [Phi, E]: the panel's n mass-normalized vibration modes Phi (the very modes of
``kg``, kept first, so the small-amplitude limit is kg's; only a cluster of equal
eigenvalues is rotated within its eigenspace to align with the loads,
``align_degenerate``), enriched with

- the static corrections u_c, K_e u_c = f_c, of the unit inertial load cases c the scene
  needs (section 4; they carry the centrifugal stretch, so the motion-induced stiffening
  comes out of B acting on their coordinates, with no separate K_G);
- ``modal_derivatives`` modal derivatives theta_ij = -K_e^-1 d2f[phi_i, phi_j] (Idelsohn &
  Cardona 1985), which carry the shortening and membrane coupling of bending. The pairs are
  ranked by s_i s_j, s_i the share of mode i in the static response to the scene's load
  cases, Q_ci^2 / (lambda_i f_c . u_c): a scene driven in one plane enriches the mode it
  bends, coupled with the modes that correct that mode's shape (without theta_1j the
  membrane strain of q_1 q_j cannot relax and the panel is too stiff), not the lowest
  modes in another plane.

E is M-orthogonalized against Phi and itself (modified Gram-Schmidt, twice); a vector whose
M-norm drops below ``drop_tolerance`` of its own is near-dependent and dropped (named in the
report). E is then rotated to diagonalize V^T K_e V within it (Ritz vectors), so V^T M V = I
and V^T K_e V is diagonal.

The internal force of St Venant-Kirchhoff is exactly cubic in u, so on V

    V^T f_int(V q) = K q + B(q, q) + C(q, q, q),
    B_ijk = 1/2 V_i . d2f[V_j, V_k],   C_ijkl = 1/6 V_i . d3f[V_j, V_k, V_l],

with d2f, d3f the UFL derivatives of ``forms.internal_work`` at u = 0. They are computed
from the same strain energy, 1/2 A(E, E) with A the SVK stress work of ``forms.stress_work``
(its quadrature rules included), by quadrature of the basis' strains: with G_i = grad V_i at
the quadrature points, E(V q) = sum_i q_i L_i + 1/2 sum_jk q_j q_k H_jk, L_i = sym G_i,
H_jk = sym(G_j^T G_k), so B and C are sums of A(L_i, H_jk) and A(H_ij, H_kl)
(``internal_force_tensors``): one dense matrix product over the pairs j <= k instead of one
finite-element assembly per pair and triple (tests/test_nl_tensors.py checks them against
those assemblies). B and C are fully symmetric (they are derivatives of the strain energy);
the computed values are symmetrized to enforce it to round-off.

``geometric`` (12, m, m) is kg's K_G^c on V (``reduce``: the geometric stiffness of the
static solution of each unit load case c). nl needs no K_G for its stiffness, but its
Kelvin-Voigt damping does: beta K_t(q) q_dot counts the geometric stiffness of the stress
with the material part, and sum_c s_c(t) K_G^c is that of the quasi-static stress of the
motion, the centrifugal tension (``timestep.cubic.linear_operators`` subtracts it). The inertia of (W) is exactly
linear in u: its operators are section 4's, projected onto V by ``reduce.reduce_panel``;
its clamp moment's and momentum's terms of second order in q (the arm u times u's own
acceleration) come from ``pair_inertia``, int rho V_i^a V_j^b dV (``kinematics.pair_inertia``).

Everything is cached as ``.npz`` next to the ``kg`` operators (``PANEL-nl-KEY.npz``), keyed
by ``reduce.operator_key`` plus the load cases and the basis options. The finite-element
stack is imported only for finite-element work: a cache hit loads none of it.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from flexdyn.fem.modes import (Modes, PanelModel, build_panel_model, fix_sign, project,
                               project_stiffness, solve_modes)
from flexdyn.models.modal_operators import (SCALARS, ProjectedPanel, StaticSolver, _bodies,
                                            applied_operators, cache_directory,
                                            geometric_stiffness_of, load_operators, operator_key,
                                            read_cache, reduce_panel, save_operators, unit_loads,
                                            write_cache)
from flexdyn.input.scene import Panel

BASIS_VERSION = 5


@dataclass(frozen=True)
class BasisOptions:
    """How the vibration modes are enriched (module docstring).

    Attributes
    ----------
    modal_derivatives
        Number of modal derivatives theta_ij in the basis (``derivative_pairs``). 10
        brought the paper's plate 2 on 10 x 6 quadratic elements within 0.5 % of the full
        model (6: 1.2 %, the membrane of the 2 mm plate cannot relax); on the paper demo's
        8 x 4 cubic ``sri`` mesh, which locks far less, 10 leave it 1.0 % stiff and 20 bring
        it to 0.2 % (the demo takes 20); the spin-up beam needs 6 (bench/bench_nl.py).
    drop_tolerance
        Relative M-norm left after orthogonalization below which a vector is dropped.
    """

    modal_derivatives: int = 10
    drop_tolerance: float = 1e-6

    @classmethod
    def of_run(cls, opts) -> BasisOptions:
        """The basis options of a run's ``RunOptions`` (``--modal-derivatives``; else the
        defaults)."""
        k = opts.option("modal_derivatives")
        return cls() if k is None else cls(modal_derivatives=k)


@dataclass(kw_only=True)
class NonlinearBasis(ProjectedPanel):
    """The nl model's reduced operators of one panel (``modal_operators.ProjectedPanel``
    on V, ``geometric`` the K_G^c of the load cases loaded).

    Coordinates: the n vibration modes first, then the Ritz vectors of the enrichment.
    ``stiffness`` is V^T K_e V (diagonal up to round-off), ``quadratic`` B (m, m, m) and
    ``cubic`` C (m, m, m, m) of the internal force, ``pair_inertia`` int rho V_i^a V_j^b
    (its clamp loads' second-order terms, ``kinematics.pair_inertia``).
    """

    n_modes: int
    stiffness: np.ndarray        # (m, m)
    quadratic: np.ndarray        # (m, m, m)
    cubic: np.ndarray            # (m, m, m, m)
    report: dict

    @property
    def m(self) -> int:
        return self.size


# --- enrichment vectors -------------------------------------------------------------------


class _Directions:
    """Functions a, b and the vector form d2f[a, b] of the internal work of (W) at u = 0
    (``forms.internal_work`` and ``ufl.derivative``, nothing else)."""

    def __init__(self, model: PanelModel):
        import ufl

        from flexdyn.fem import compat, forms

        f = model.forms
        self.model = model
        self.dirs = [compat.function(model.V) for _ in range(2)]
        work = forms.internal_work(f.material, f.u0, f.v, f.quad)
        second = ufl.derivative(ufl.derivative(work, f.u0, self.dirs[0]), f.u0, self.dirs[1])
        self.second = compat.compile_form(second)
        self.b = compat.create_vector(self.second)

    def set(self, slot: int, values: np.ndarray) -> None:
        """Direction ``slot`` to the (ghosted) dof values ``values``."""
        self.dirs[slot].x.array[:] = values

    def assemble(self) -> np.ndarray:
        """Owned entries of d2f[a, b]."""
        from flexdyn.fem import compat

        compat.assemble_vector(self.second, self.model.bcs, b=self.b)
        return self.b.array


def _ghosted(model: PanelModel, vec: PETSc.Vec) -> np.ndarray:
    """Dof values of a PETSc vector including ghosts (as a Function's x.array)."""
    from flexdyn.fem import compat

    u = compat.function(model.V)
    vec.copy(compat.petsc_vec(u))
    compat.scatter_forward(u)
    return u.x.array.copy()


def _participation(modes: Modes, loads: dict, statics: dict) -> np.ndarray:
    """(n, cases): Q_ci / sqrt(lambda_i f_c . u_c), whose square is mode i's share of the
    static response of case c (they sum to at most 1 over i)."""
    cols = []
    for name, f in loads.items():
        energy = f.dot(statics[name])
        if energy > 0:
            q = np.array([f.dot(v) for v in modes.vectors])
            cols.append(q / np.sqrt(modes.eigenvalues * energy))
    return np.column_stack(cols) if cols else np.zeros((len(modes.vectors), 0))


def align_degenerate(modes: Modes, loads: dict, statics: dict, gap: float = 1e-5) -> Modes:
    """Rotate each cluster of (nearly) equal eigenvalues (relative gap < ``gap``) so that its
    first modes take all the participation of the loads (SVD), e.g. the in-plane and
    out-of-plane bending pair of a square beam: the eigensolver returns any mixture of them.
    Any orthonormal basis of an eigenspace is equally its modes."""
    lam, vecs = modes.eigenvalues, list(modes.vectors)
    P = _participation(modes, loads, statics)
    start = 0
    for i in range(1, len(lam) + 1):
        if i < len(lam) and lam[i] - lam[i - 1] <= gap * abs(lam[i]):
            continue
        if i - start > 1 and P.shape[1]:
            U = np.linalg.svd(P[start:i], full_matrices=True)[0]
            local = np.column_stack([v.array for v in vecs[start:i]]) @ U
            for j in range(i - start):
                vecs[start + j] = vecs[start + j].duplicate()
                vecs[start + j].array[:] = local[:, j]
                fix_sign(vecs[start + j])
        start = i
    return Modes(modes.panel, lam.copy(), vecs, modes.residuals, modes.n_dofs,
                 modes.wall_time_s)


def derivative_pairs(modes: Modes, loads: dict, statics: dict, count: int) -> list:
    """The ``count`` mode pairs (i <= j, 0-based) whose modal derivatives enter the basis:
    the largest products s_i s_j of the modes' shares s_i = max_c P_ci^2 of the static
    response (``_participation``), so the derivatives couple the mode the loads bend most
    with the modes that correct its shape. Without loads: the pairs of the lowest modes."""
    n = len(modes.eigenvalues)
    P = _participation(modes, loads, statics)
    share = (P ** 2).max(axis=1) if P.shape[1] else np.zeros(n)
    if not share.any():
        share = 0.5 ** np.arange(n)             # no load: the lowest modes first
    pairs = [(i, j) for i in range(n) for j in range(i, n)
             if share[i] * share[j] > 1e-12 * share.max() ** 2]
    pairs.sort(key=lambda ij: (-share[ij[0]] * share[ij[1]], ij))
    return pairs[:count]


def enrichment_vectors(model: PanelModel, modes: Modes, load_cases: tuple,
                       options: BasisOptions) -> tuple[Modes, list, dict]:
    """The modes (degenerate clusters aligned with the loads), the candidates (name, Vec):
    static corrections then modal derivatives, and the static solves' residuals."""
    solver = StaticSolver(model)
    try:
        loads = unit_loads(model, load_cases)
        att = model.attachments
        for u in (att.loads if att else []):   # applied loads: their static corrections too
            loads[f"applied {u.name}"] = u.vector
        statics = {name: solver.solve(f.copy(), f"load case {name}") for name, f in loads.items()}
        modes = align_degenerate(modes, loads, statics)
        pairs = derivative_pairs(modes, loads, statics, options.modal_derivatives)
        dirs = _Directions(model)
        values = {i: _ghosted(model, modes.vectors[i]) for i in {k for ij in pairs for k in ij}}
        candidates = [(f"static_{name}", u) for name, u in statics.items()]
        for i, j in pairs:
            dirs.set(0, values[i])
            dirs.set(1, values[j])
            rhs = model.K.createVecRight()
            rhs.array[:] = -dirs.assemble()
            name = f"theta_{i + 1}_{j + 1}"
            candidates.append((name, solver.solve(rhs, name)))
    finally:
        solver.destroy()
    return modes, candidates, solver.residuals


def orthonormalize(model: PanelModel, modes: Modes, candidates: list,
                   tolerance: float) -> tuple[list, list, list]:
    """M-orthonormal enrichment E (against the modes and itself), rotated so that E^T K_e E
    is diagonal. Returns (E, kept names, dropped [{vector, relative_norm}])."""
    M = model.M
    basis = list(modes.vectors)
    Mb = []
    for v in basis:
        Mb.append(M.createVecRight())
        M.mult(v, Mb[-1])
    kept, dropped, enrich = [], [], []
    for name, x in candidates:
        y = x.copy()
        my = M.createVecRight()
        M.mult(y, my)
        norm0 = np.sqrt(max(y.dot(my), 0.0))
        for _ in range(2):                    # twice is enough (Giraud et al. 2005)
            for b, mb in zip(basis, Mb):
                y.axpy(-y.dot(mb), b)
        M.mult(y, my)
        norm = np.sqrt(max(y.dot(my), 0.0))
        if not norm0 > 0 or norm < tolerance * norm0:
            dropped.append({"vector": name, "relative_norm": float(norm / norm0) if norm0 > 0
                            else 0.0})
            continue
        y.scale(1.0 / norm)
        my.scale(1.0 / norm)
        basis.append(y)
        Mb.append(my)
        enrich.append(y)
        kept.append(name)
    return _ritz_rotation(model, enrich), kept, dropped


def _ritz_rotation(model: PanelModel, enrich: list) -> list:
    """E W with W the eigenvectors of E^T K_e E (ascending): Ritz vectors of the enrichment."""
    if not enrich:
        return []
    lam, W = np.linalg.eigh(project_stiffness(model, enrich))
    local = np.column_stack([e.array for e in enrich]) @ W
    out = []
    for j in range(len(enrich)):
        v = enrich[j].duplicate()
        v.array[:] = local[:, j]
        fix_sign(v)                          # eigh's signs are arbitrary
        out.append(v)
    return out


# --- tensors --------------------------------------------------------------------------------

# Bytes of the per-chunk work arrays of ``strain_products`` (``_cell_chunks``).
TENSOR_CHUNK_BYTES = 2 ** 28


def strain_metric(material, components: tuple) -> np.ndarray:
    """The SVK stress work A(X, Y) = lambda tr X tr Y + 2 mu X : Y restricted to the strain
    ``components`` ((a, b) pairs, a <= b, off-diagonal ones counted twice), as a matrix D
    with A(X, Y) = x^T D y on the components' values x, y. Trace terms only join the
    diagonal components present (the transverse shear has none)."""
    from flexdyn.fem.forms import lame

    lmbda, mu = lame(material)
    diagonal = np.array([a == b for a, b in components], float)
    return lmbda * np.outer(diagonal, diagonal) + 2 * mu * np.diag(2.0 - diagonal)


def _strain_rules(quad) -> list:
    """(quadrature degree, strain components) of each measure of ``forms.stress_work``: every
    entry but E13, E23 on ``dx``, those two on ``shear`` (the same rule for ``solid``)."""
    full, shear = (q.metadata()["quadrature_degree"] for q in (quad.dx, quad.shear))
    if quad.shear is quad.dx:
        return [(full, ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)))]
    return [(full, ((0, 0), (1, 1), (2, 2), (0, 1))), (shear, ((0, 2), (1, 2)))]


class _StrainSamples:
    """Displacement gradients G = grad u of dof vectors at one quadrature rule's points of
    the cells, and the rule's weights times |det J| (``dolfinx.fem.Expression`` at
    ``basix.make_quadrature`` points: FFCx's rule for ``quadrature_degree`` on hexahedra)."""

    def __init__(self, V, degree: int):
        import basix
        import ufl
        from dolfinx import fem

        from flexdyn.fem import compat

        points, self.weights = basix.make_quadrature(basix.CellType.hexahedron, degree)
        self.u = compat.function(V)
        self.grad = fem.Expression(ufl.grad(self.u), points)
        self.det = fem.Expression(abs(ufl.JacobianDeterminant(V.mesh)), points)

    @property
    def size(self) -> int:
        return len(self.weights)

    def gradients(self, values: list, cells: np.ndarray) -> np.ndarray:
        """(m, points, 3, 3): G[c, a] = d u_c / d X_a of each ghosted dof vector, points
        ordered cell by cell."""
        out = np.empty((len(values), len(cells) * self.size, 3, 3))
        for i, x in enumerate(values):
            self.u.x.array[:] = x
            out[i] = self.grad.eval(cells).reshape(-1, 3, 3)
        return out

    def scale(self, cells: np.ndarray) -> np.ndarray:
        """(points,): the rule's weight times |det J| at each point."""
        return (self.det.eval(cells) * self.weights).ravel()


def strain_features(G: np.ndarray, pairs: tuple, components: tuple, R: np.ndarray,
                    scale: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows whose dot products are the stress work of the strains at the points: the linear
    strains L_i = sym G_i (m rows) and the quadratic ones H_jk = sym(G_j^T G_k) of the
    ``pairs`` (j, k) (len(pairs[0]) rows), each as its ``components`` times R (D = R^T R) and
    sqrt(scale) at every point, so that L_i . H_jk = sum_p scale_p A(L_i, H_jk)."""
    a, b = np.array(components).T
    weight = np.sqrt(scale)[:, None]

    def rows(T):
        sym = 0.5 * (T[:, :, a, b] + T[:, :, b, a])             # (rows, points, comps)
        return ((sym @ R.T) * weight).reshape(len(T), -1)

    return rows(G), rows(_gradient_products(G, pairs))


def _gradient_products(G: np.ndarray, pairs: tuple) -> np.ndarray:
    """(pairs, points, 3, 3): G_j^T G_k of the ``pairs`` (j, k) of G (m, points, 3, 3), from
    one batched product per point of all m^2 (faster than a product per pair)."""
    m, n = G.shape[:2]
    Gp = G.transpose(1, 2, 0, 3).reshape(n, 3, 3 * m)          # [point, c, (i, a)]
    GtG = np.matmul(Gp.transpose(0, 2, 1), Gp).reshape(n, m, 3, m, 3)
    return GtG[:, pairs[0], :, pairs[1], :]


def _cell_chunks(mesh, samples: list, m: int, budget: float) -> list:
    """The owned cells of this process in chunks whose work arrays (``strain_features``: the
    m^2 products G_j^T G_k and the pairs' strains, 9 doubles each per point) fit ``budget``
    bytes."""
    owned = mesh.topology.index_map(mesh.topology.dim).size_local
    per_cell = 9 * 8 * 2 * m * m * max(s.size for s in samples)
    step = max(1, int(budget // per_cell))
    return [np.arange(s, min(s + step, owned), dtype=np.int32) for s in range(0, owned, step)]


def strain_products(model: PanelModel, vectors: list,
                    budget: float = TENSOR_CHUNK_BYTES) -> tuple[np.ndarray, np.ndarray, tuple]:
    """P (m, pairs) = A(L_i, H_jk) and Q (pairs, pairs) = A(H_ij, H_kl), integrated with the
    element's rules (``forms.stress_work``) over the panel, for the pairs j <= k (returned,
    as ``np.triu_indices``). One BLAS product per chunk of owned cells, summed over ranks."""
    from mpi4py import MPI

    f = model.forms
    values = [_ghosted(model, v) for v in vectors]
    pairs = np.triu_indices(len(vectors))
    rules = [(_StrainSamples(model.V, degree), comps,
              np.linalg.cholesky(strain_metric(f.material, comps)).T)
             for degree, comps in _strain_rules(f.quad)]
    P = np.zeros((len(vectors), len(pairs[0])))
    Q = np.zeros((len(pairs[0]), len(pairs[0])))
    for cells in _cell_chunks(model.V.mesh, [r[0] for r in rules], len(vectors), budget):
        parts = [strain_features(s.gradients(values, cells), pairs, comps, R, s.scale(cells))
                 for s, comps, R in rules]
        L, H = (np.hstack(p) for p in zip(*parts))
        P += L @ H.T
        Q += H @ H.T                                   # symmetric: BLAS syrk
    return model.comm.allreduce(P, op=MPI.SUM), model.comm.allreduce(Q, op=MPI.SUM), pairs


def _pair_tensor(X: np.ndarray, pairs: tuple, m: int) -> np.ndarray:
    """X (..., pairs) -> (..., m, m), symmetric in the last two indices."""
    j, k = pairs
    out = np.empty(X.shape[:-1] + (m, m))
    out[..., j, k] = X
    out[..., k, j] = X
    return out


def _symmetrize(T: np.ndarray) -> np.ndarray:
    """Average over all index permutations (B and C are derivatives of the energy)."""
    perms = list(itertools.permutations(range(T.ndim)))
    return sum(np.transpose(T, p) for p in perms) / len(perms)


def internal_force_tensors(model: PanelModel, vectors: list) -> tuple[np.ndarray, np.ndarray]:
    """B (m, m, m) and C (m, m, m, m) of V^T f_int(V q) (module docstring) from the strain
    energy of E(V q) = sum_i q_i L_i + 1/2 sum_jk q_j q_k H_jk:

        B_ijk  = 1/2 [A(L_i, H_jk) + A(L_j, H_ik) + A(L_k, H_ij)],
        C_ijkl = 1/6 [A(H_ij, H_kl) + A(H_ik, H_jl) + A(H_il, H_jk)]

    (``strain_products``), symmetrized to round-off."""
    m = len(vectors)
    P, Q, pairs = strain_products(model, vectors)
    P3 = _pair_tensor(P, pairs, m)                                   # A(L_i, H_jk)
    Q4 = _pair_tensor(np.moveaxis(_pair_tensor(Q, pairs, m), 0, -1), pairs, m)
    B = 0.5 * (P3 + np.einsum("jik->ijk", P3) + np.einsum("kij->ijk", P3))
    C = (Q4 + np.einsum("ikjl->ijkl", Q4) + np.einsum("iljk->ijkl", Q4)) / 6.0
    return _symmetrize(B), _symmetrize(C)


def pair_inertia(model: PanelModel, vectors: list) -> np.ndarray:
    """(m, m, 3, 3) P_ij^{ab} = int rho V_i^a V_j^b dV: V^T M^{ab} V, M^{ab} the mass of
    components a, b (the inertia's measure of (W)), plus the point masses' sum_p w_p
    (W_p B V)_i^a (W_p B V)_j^b (``fem.attachments``)."""
    from flexdyn.fem import compat

    f, m = model.forms, len(vectors)
    P = np.zeros((m, m, 3, 3))
    for a, b in itertools.combinations_with_replacement(range(3), 2):
        A = compat.assemble_matrix(compat.compile_form(f.material.rho * f.v[a] * f.du[b] * f.dx),
                                   [], diagonal=0.0)
        P[:, :, a, b] = project(A, vectors, model.comm)
        P[:, :, b, a] = P[:, :, a, b].T
        A.destroy()
    for body, BV in _bodies(model, vectors):
        U = np.einsum("pij,jk->pik", body.Ws, BV)             # (points, 3, m)
        P += np.einsum("p,pai,pbj->ijab", body.weights, U, U)
    return P


# --- the whole offline stage ----------------------------------------------------------------


def build_basis(model: PanelModel, modes: Modes, load_cases: tuple,
                options: BasisOptions) -> NonlinearBasis:
    """Enriched basis, its internal-force tensors and the section 4 inertia on it."""
    panel = model.panel
    t0 = time.perf_counter()
    modes, candidates, residuals = enrichment_vectors(model, modes, load_cases, options)
    enrich, kept, dropped = orthonormalize(model, modes, candidates, options.drop_tolerance)
    vectors = list(modes.vectors) + enrich
    K = project_stiffness(model, vectors)   # in thickness coordinates (very thin panels)
    K = 0.5 * (K + K.T)
    t1 = time.perf_counter()
    B, C = internal_force_tensors(model, vectors)
    statics = {name[len("static_"):]: u for name, u in candidates
               if name.startswith("static_") and name[len("static_"):] in SCALARS}
    geometric = geometric_stiffness_of(model, vectors, statics)   # K_G^c, no new solves
    pairs = pair_inertia(model, vectors)
    t2 = time.perf_counter()
    m, n = len(vectors), len(modes.vectors)
    red = reduce_panel(model, Modes(panel.name, np.diag(K).copy(), vectors, np.zeros(m),
                                    modes.n_dofs, 0.0), ())
    applied = applied_operators(model, vectors, residuals, geometric=False)
    del applied["applied_geometric"]         # nl's stiffening of a load comes out of B
    t3 = time.perf_counter()
    report = {
        "vibration_modes": n, "size": m,
        "static_corrections": [k for k in kept if k.startswith("static_")],
        "modal_derivatives": [k for k in kept if k.startswith("theta_")],
        "dropped": dropped,
        "drop_tolerance": options.drop_tolerance,
        "enrichment_frequencies_hz": (np.sqrt(np.maximum(np.diag(K)[n:], 0))
                                      / (2 * np.pi)).tolist(),
        "static_residuals": residuals,
    }
    return NonlinearBasis(
        panel=panel.name, key=basis_key(panel, n, load_cases, options), n_modes=n,
        eigenvalues=np.asarray(modes.eigenvalues, float), stiffness=K, quadratic=B, cubic=C,
        geometric=geometric,
        gyroscopic=red.gyroscopic, coupling=red.coupling, spin=red.spin, load=red.load,
        load_rigid=red.load_rigid, load_q=red.load_q, load_qdot=red.load_qdot,
        load_qddot=red.load_qddot,
        monitor_modes=red.monitor_modes, mode_peak=red.mode_peak,
        load_cases=tuple(c for c in SCALARS if c in load_cases), report=report,
        n_dofs=modes.n_dofs, **applied, pair_inertia=pairs,
        timings={"static_solves": t1 - t0, "tensors": t2 - t1, "projections": t3 - t2})


def basis_key(panel: Panel, n: int, load_cases: tuple, options: BasisOptions) -> str:
    """``reduce.operator_key`` of the panel and n, plus the load cases and basis options."""
    blob = {"operators": operator_key(panel, n), "version": BASIS_VERSION,
            "applied": sorted(panel.applied),
            "load_cases": sorted(load_cases, key=SCALARS.index), "options": asdict(options)}
    return hashlib.sha256(json.dumps(blob, sort_keys=True).encode()).hexdigest()[:20]


def basis_path(panel: Panel, key: str, cache_dir: Path | None = None) -> Path:
    return (cache_dir or cache_directory()) / f"{panel.name}-nl-{key}.npz"


_ARRAYS = ("eigenvalues", "stiffness", "quadratic", "cubic", "geometric", "gyroscopic",
           "coupling", "spin",
           "load", "mode_peak", "load_rigid", "load_q", "load_qdot", "load_qddot",
           "applied_load", "applied_rigid", "applied_q", "pair_inertia")


def save_basis(basis: NonlinearBasis, path: Path) -> None:
    """Write the operators as ``.npz`` (``reduce.save_operators``)."""
    save_operators(basis, path, _ARRAYS, {
        "panel": basis.panel, "key": basis.key, "n_modes": basis.n_modes,
        "load_cases": list(basis.load_cases), "n_dofs": basis.n_dofs, "report": basis.report,
        "applied_names": list(basis.applied_names),
        "timings": basis.timings})


def load_basis(path: Path) -> NonlinearBasis:
    arrays, meta = load_operators(path, _ARRAYS)
    meta["load_cases"] = tuple(meta["load_cases"])
    meta["applied_names"] = tuple(meta["applied_names"])
    return NonlinearBasis(**arrays, **meta, from_cache=True)


def nonlinear_operators(panel: Panel, n: int, load_cases: tuple,
                        options: BasisOptions = BasisOptions(), *,
                        comm: MPI.Comm | None = None, use_cache: bool = True,
                        cache_dir: Path | None = None, solver: str = "auto") -> NonlinearBasis:
    """The panel's nl operators with n modes and the given load cases, from the cache when
    possible (then no finite-element work is done and its stack is not imported;
    ``solver``: the method of the modal and static solves, ``compat.linear_solver``)."""
    key = basis_key(panel, n, load_cases, options)
    path = basis_path(panel, key, cache_dir)
    t0 = time.perf_counter()
    cached = read_cache(path, load_basis, comm) if use_cache else None
    if cached is not None:
        cached.timings = {"cache_load": time.perf_counter() - t0}
        return cached
    model = build_panel_model(panel, comm, solver)
    modes = solve_modes(model, n)
    basis = build_basis(model, modes, load_cases, options)
    basis.timings.update(model.timings)
    basis.timings["modes"] = modes.wall_time_s
    basis.timings["total"] = time.perf_counter() - t0
    write_cache(basis, path, save_basis, comm)
    return basis
