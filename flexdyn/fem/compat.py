"""Every call that differs between DOLFINx versions, in one place (written for 0.5.2).

Moving to a newer DOLFINx should be this file's work: ``VectorFunctionSpace`` became
``functionspace(mesh, ("Lagrange", k, (3,)))``, ``gmshio.model_to_mesh`` gained a partitioner,
``geometry.BoundingBoxTree`` became ``bb_tree``, ``fem.Constant`` / ``petsc`` moved, etc.
"""

from __future__ import annotations

import logging

import numpy as np
import ufl
from mpi4py import MPI
from petsc4py import PETSc

import dolfinx
from dolfinx import fem, geometry, io
from dolfinx.io import gmshio
import dolfinx.fem.petsc  # noqa: F401  (registers fem.petsc)

from flexdyn.input.schema import SOLVER_METHODS

DOLFINX_VERSION = dolfinx.__version__
# The JIT's C build (setuptools) resets the root logger to INFO on every compile: filter.
logging.getLogger().addFilter(lambda record: record.levelno >= logging.WARNING)


def mesh_from_gmsh(model, comm: MPI.Comm, rank: int = 0):
    """Distributed mesh and tags from a gmsh model that lives on ``rank``.

    Returns
    -------
    (mesh, cell_tags, facet_tags)
    """
    return gmshio.model_to_mesh(model, comm, rank, gdim=3)


def vector_space(mesh, degree: int) -> fem.FunctionSpace:
    """Continuous Lagrange space of 3-vectors of the given degree."""
    return fem.VectorFunctionSpace(mesh, ("CG", degree))


def constant(mesh, value) -> fem.Constant:
    """A mesh constant (scalar or array) whose value can be changed without recompiling."""
    return fem.Constant(mesh, PETSc.ScalarType(value) if np.isscalar(value)
                        else np.asarray(value, dtype=PETSc.ScalarType))


def function(V, name: str | None = None) -> fem.Function:
    """A finite-element function on V (zero)."""
    return fem.Function(V, name=name) if name else fem.Function(V)


def petsc_vec(u: fem.Function) -> PETSc.Vec:
    """The PETSc vector behind a Function (``x.petsc_vec`` in newer DOLFINx)."""
    return u.vector


def compile_form(form: ufl.Form):
    """JIT-compile a UFL form (cached on disk by FFCx)."""
    return fem.form(form)


def clamped_bc(V, facet_tags, tag: int) -> fem.DirichletBCMetaClass:
    """Homogeneous Dirichlet condition u = 0 on the facets marked ``tag``."""
    facets = facet_tags.find(tag)
    dofs = fem.locate_dofs_topological(V, V.mesh.topology.dim - 1, facets)
    zero = np.zeros(3, dtype=PETSc.ScalarType)
    return fem.dirichletbc(zero, dofs, V)


def assemble_matrix(form, bcs=(), diagonal: float = 1.0) -> PETSc.Mat:
    """Assembled PETSc matrix; constrained rows/columns get ``diagonal`` on the diagonal."""
    A = fem.petsc.assemble_matrix(form, bcs=list(bcs), diagonal=diagonal)
    A.assemble()
    return A


def assemble_matrix_into(A: PETSc.Mat, form, bcs=(), diagonal: float = 1.0) -> PETSc.Mat:
    """Re-assemble ``form`` into an existing matrix (same sparsity)."""
    A.zeroEntries()
    fem.petsc.assemble_matrix(A, form, bcs=list(bcs), diagonal=diagonal)
    A.assemble()
    return A


def create_vector(form) -> PETSc.Vec:
    return fem.petsc.create_vector(form)


def assemble_vector(form, bcs=(), b: PETSc.Vec | None = None) -> PETSc.Vec:
    """Assembled, ghost-accumulated vector with the constrained entries set to zero."""
    if b is None:
        b = fem.petsc.create_vector(form)
    with b.localForm() as loc:
        loc.set(0.0)
    fem.petsc.assemble_vector(b, form)
    b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    if bcs:
        fem.petsc.set_bc(b, list(bcs))
    return b


def assemble_scalar(form, comm: MPI.Comm) -> float:
    """A functional, summed over the processes."""
    return comm.allreduce(fem.assemble_scalar(form), op=MPI.SUM)


def zero_constrained(b: PETSc.Vec, bcs) -> None:
    """Set the constrained entries of ``b`` to zero."""
    fem.petsc.set_bc(b, list(bcs))


def scatter_forward(u: fem.Function) -> None:
    """Update ghost values of a Function after writing its owned entries."""
    u.x.scatter_forward()


def owned_size(V) -> int:
    """Number of owned scalar dofs of a (blocked) space on this process."""
    return V.dofmap.index_map.size_local * V.dofmap.index_map_bs


def global_size(V) -> int:
    return V.dofmap.index_map.size_global * V.dofmap.index_map_bs


def locate_points(mesh, points: np.ndarray) -> np.ndarray:
    """For each point, a local cell containing it, or -1 if none on this process. A point
    on the body's boundary (a tip edge's corner) that the collision test misses by
    round-off is looked for again nudged by 1e-9 of the mesh's extent towards its centre."""
    tree = geometry.BoundingBoxTree(mesh, mesh.topology.dim)
    cells = _colliding(mesh, tree, points)
    missing = cells < 0
    if missing.any():
        x = mesh.geometry.x
        lo, hi = x.min(axis=0), x.max(axis=0)
        centre = 0.5 * (lo + hi)
        step = 1e-9 * float(np.linalg.norm(hi - lo))
        away = centre - points[missing]
        norm = np.maximum(np.linalg.norm(away, axis=1, keepdims=True), 1e-300)
        cells[missing] = _colliding(mesh, tree, points[missing] + step * away / norm)
    return cells


def _colliding(mesh, tree, points: np.ndarray) -> np.ndarray:
    candidates = geometry.compute_collisions(tree, points)
    colliding = geometry.compute_colliding_cells(mesh, candidates, points)
    cells = np.full(len(points), -1, dtype=np.int32)
    for i in range(len(points)):
        links = colliding.links(i)
        if len(links) > 0:
            cells[i] = links[0]
    return cells


def evaluate(u: fem.Function, points: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """Values of ``u`` at points (rows with cell -1 are NaN)."""
    out = np.full((len(points), u.function_space.num_sub_spaces or 1), np.nan)
    mask = cells >= 0
    if mask.any():
        out[mask] = u.eval(points[mask], cells[mask].astype(np.int32))
    return out


def xdmf_file(comm: MPI.Comm, path: str, mode: str = "w") -> io.XDMFFile:
    return io.XDMFFile(comm, path, mode)


def write_xdmf_function(xdmf: io.XDMFFile, u: fem.Function, t: float) -> None:
    """Write a (degree-2) field interpolated to the mesh's geometry degree."""
    xdmf.write_function(u, t)


def linear_space_for_output(mesh) -> fem.FunctionSpace:
    """Space XDMF can hold: the mesh geometry's own degree."""
    return fem.VectorFunctionSpace(mesh, ("CG", mesh.geometry.cmap.degree))


def interpolate(target: fem.Function, source: fem.Function) -> None:
    target.interpolate(source)


def lu_solver(A: PETSc.Mat, comm: MPI.Comm, prefix: str = "") -> PETSc.KSP:
    """Direct (MUMPS) solver for A."""
    return _factor_solver(A, comm, "lu", prefix)


def _factor_solver(A: PETSc.Mat, comm: MPI.Comm, factor: str, prefix: str) -> PETSc.KSP:
    ksp = PETSc.KSP().create(comm)
    ksp.setOperators(A)
    _configure_factor(ksp, factor)
    if prefix:
        ksp.setOptionsPrefix(prefix)
    ksp.setFromOptions()
    return ksp


def _configure_factor(ksp: PETSc.KSP, factor: str = "lu") -> None:
    ksp.setType("preonly")
    ksp.getPC().setType(factor)
    ksp.getPC().setFactorSolverType("mumps")


# --- linear solvers: direct (MUMPS) or iterative (Krylov + algebraic multigrid) -------------

# ``auto`` factorizes (MUMPS) unless the factor would not fit: its size is estimated at
# DIRECT_BYTES_PER_DOF per dof (measured on thin Q2 panels by bench/bench_solvers.py) and
# compared with DIRECT_MEMORY_FRACTION of the memory the node has available. On those
# panels the direct solver is two orders of magnitude faster per step, and its factor is
# smaller than the assembled matrices, so it is the choice wherever it fits.
DIRECT_BYTES_PER_DOF = 8.0e3
DIRECT_MEMORY_FRACTION = 0.5

# Per kind of operator: Krylov method, preconditioner options and tolerances.
#   newton:    the full model's Jacobian K_T + c M + gyroscopic terms (c ~ 1 / (beta dt^2)),
#              non-symmetric; GMRES, right-preconditioned, so the test is on the true
#              residual. The Newton iteration restores the accuracy, so rtol is loose.
#   stiffness: K_e (static and shift-invert modal solves), symmetric positive definite;
#              CG, tight tolerance.
#   mass:      M, well conditioned; CG + Jacobi.
# BoomerAMG with nodal coarsening (3x3 blocks kept together) was the one multigrid that
# converged well on these thin solid panels (see bench/bench_solvers.py's docstring).
# A loose Newton rtol costs fewer Krylov iterations per step for the same result: the
# Newton test on |du| decides (rtol 1e-2 to 1e-4 all end within 1e-7 of the direct run).
_BOOMERAMG = {"pc_type": "hypre", "pc_hypre_type": "boomeramg",
              "pc_hypre_boomeramg_nodal_coarsen": "6",
              "pc_hypre_boomeramg_strong_threshold": "0.7"}
ITERATIVE_SETTINGS = {
    "newton": {"ksp_type": "gmres", "ksp_gmres_restart": "60", "ksp_pc_side": "right",
               "ksp_rtol": "1e-3", "ksp_max_it": "400", **_BOOMERAMG},
    "stiffness": {"ksp_type": "cg", "ksp_rtol": "1e-11", "ksp_max_it": "3000", **_BOOMERAMG},
    "mass": {"ksp_type": "cg", "ksp_rtol": "1e-12", "ksp_max_it": "500", "pc_type": "jacobi"},
}
SYMMETRIC_KINDS = ("stiffness", "mass")   # factorized by LDL^T


def rigid_body_modes(V) -> PETSc.NullSpace:
    """The six rigid-body motions of a 3D vector space (translations e_k, rotations
    e_k x X), orthonormalized: the near-nullspace of elasticity for smoothed-aggregation
    multigrid (GAMG, selectable through the options database)."""
    bs = V.dofmap.index_map_bs
    x = V.tabulate_dof_coordinates()[:V.dofmap.index_map.size_local]
    basis = [_owned_vector(V) for _ in range(6)]
    arrays = [b.array.reshape(-1, bs) for b in basis]
    for k in range(3):
        arrays[k][:, k] = 1.0
    arrays[3][:, 0], arrays[3][:, 1] = -x[:, 1], x[:, 0]      # e3 x X
    arrays[4][:, 0], arrays[4][:, 2] = x[:, 2], -x[:, 0]      # e2 x X
    arrays[5][:, 1], arrays[5][:, 2] = -x[:, 2], x[:, 1]      # e1 x X
    for i, b in enumerate(basis):                             # Gram-Schmidt
        for prev in basis[:i]:
            b.axpy(-b.dot(prev), prev)
        b.normalize()
    return PETSc.NullSpace().create(vectors=basis, comm=V.mesh.comm)


def _owned_vector(V) -> PETSc.Vec:
    """A zero PETSc vector with V's owned layout (no ghosts)."""
    index_map, bs = V.dofmap.index_map, V.dofmap.index_map_bs
    vec = PETSc.Vec().createMPI((index_map.size_local * bs, index_map.size_global * bs),
                                bsize=bs, comm=V.mesh.comm)
    vec.set(0.0)
    return vec


def choose_solver(V, method: str = "auto", kind: str = "newton") -> str:
    """``direct`` or ``iterative`` for an operator of ``kind`` on V (collective).

    ``auto`` is ``direct`` when ``direct_fits(V)``. Note that the stiffness K_e of a thin
    panel (condition number 1e12 and more) defeats the iterative solver: its static and
    modal solves then fail with PETSc error 91 rather than return a wrong answer.
    """
    if method not in SOLVER_METHODS:
        raise ValueError(f"unknown linear solver {method!r} (one of {', '.join(SOLVER_METHODS)})")
    if kind not in ITERATIVE_SETTINGS:
        raise ValueError(f"unknown operator kind {kind!r} (one of {', '.join(ITERATIVE_SETTINGS)})")
    if method != "auto":
        return method
    return "direct" if direct_fits(V) else "iterative"


def direct_fits(V) -> bool:
    """Whether the estimated MUMPS factor of an operator on V fits in every node's
    available memory (``DIRECT_BYTES_PER_DOF``, ``DIRECT_MEMORY_FRACTION``)."""
    comm = V.mesh.comm
    node = comm.Split_type(MPI.COMM_TYPE_SHARED)
    need = node.allreduce(DIRECT_BYTES_PER_DOF * owned_size(V), op=MPI.SUM)
    node.Free()
    fits = need <= DIRECT_MEMORY_FRACTION * available_memory()
    return bool(comm.allreduce(int(fits), op=MPI.MIN))


def available_memory() -> float:
    """Bytes of memory available on this node (Linux ``MemAvailable``; inf if unknown)."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024.0
    except OSError:
        pass
    return float("inf")


def iterative_solver(A: PETSc.Mat, V, kind: str = "newton", prefix: str = "") -> PETSc.KSP:
    """Krylov solver for A (an operator of ``kind`` on V) with ``ITERATIVE_SETTINGS``.

    Every setting can be overridden from the options database under the prefix
    (default ``flexdyn_KIND_``), e.g. ``PETSC_OPTIONS="-flexdyn_newton_ksp_rtol 1e-8"`` or
    ``-flexdyn_newton_pc_type gamg`` (A carries the rigid-body near-nullspace for it).
    A solve that does not converge raises ``PETSc.Error`` (the full model then halves
    its step, which makes the Newton operator more mass-dominated and easier).
    """
    ksp = PETSc.KSP().create(V.mesh.comm)
    ksp.setOperators(A)
    _configure_iterative(ksp, A, V, kind, prefix or f"flexdyn_{kind}_")
    return ksp


def _configure_iterative(ksp: PETSc.KSP, A: PETSc.Mat, V, kind: str, prefix: str) -> None:
    A.setNearNullSpace(rigid_body_modes(V))
    ksp.setOptionsPrefix(prefix)
    with _default_options(prefix, ITERATIVE_SETTINGS[kind]):
        ksp.setFromOptions()
    ksp.setNormType(PETSc.KSP.NormType.UNPRECONDITIONED)
    ksp.setErrorIfNotConverged(True)


class _default_options:
    """Set options under ``prefix`` that the user has not set, for one setFromOptions."""

    def __init__(self, prefix: str, values: dict):
        self.opts, self.prefix, self.values = PETSc.Options(), prefix, values
        self.added: list[str] = []

    def __enter__(self):
        for key, value in self.values.items():
            name = self.prefix + key
            if not self.opts.hasName(name):
                self.opts.setValue(name, value)
                self.added.append(name)

    def __exit__(self, *exc):
        for name in self.added:
            self.opts.delValue(name)


def linear_solver(A: PETSc.Mat, V, method: str = "auto", kind: str = "newton",
                  prefix: str = "") -> PETSc.KSP:
    """A KSP for A (an operator of ``kind`` on V): MUMPS LU, or LDL^T for the symmetric
    kinds (``direct``), Krylov with algebraic multigrid (``iterative``), or ``auto``
    (``choose_solver``)."""
    if choose_solver(V, method, kind) == "iterative":
        return iterative_solver(A, V, kind, prefix)
    factor = "cholesky" if kind in SYMMETRIC_KINDS else "lu"
    return _factor_solver(A, V.mesh.comm, factor, prefix)


# MUMPS's INFOG(1) when a workspace it sized from its analysis ran out: delayed pivots of a
# badly conditioned matrix (a very thin panel's Newton matrix, thickness/length 1e-5) need
# more than the estimate's 20 % margin (ICNTL(14))
_MUMPS_WORKSPACE = (-8, -9, -11, -12, -14, -15, -17, -20)


def factorize(ksp: PETSc.KSP, attempts: int = 4) -> None:
    """Set up (factorize) ksp's operator now; with MUMPS, refactorize with a workspace
    margin four times larger while it reports one too small (``_MUMPS_WORKSPACE``). A
    factorization that still fails is left failed: the solve reports it."""
    ksp.setUp()
    pc = ksp.getPC()
    if solver_method(ksp) != "direct" or pc.getFactorSolverType() != "mumps":
        return
    margin = 20
    for _ in range(attempts):
        if pc.getFactorMatrix().getMumpsInfog(1) not in _MUMPS_WORKSPACE:
            return
        margin *= 4
        A, P = ksp.getOperators()
        pc.reset()
        pc.setOperators(A, P)
        pc.setFactorSetUpSolverType()
        pc.getFactorMatrix().setMumpsIcntl(14, margin)
        ksp.setUp()


def solver_method(ksp: PETSc.KSP) -> str:
    """``direct`` or ``iterative``: what a KSP from ``linear_solver`` is."""
    return "direct" if ksp.getType() == "preonly" else "iterative"


def configure_st_solver(st, A: PETSc.Mat, V, method: str = "auto") -> str:
    """Set the shift-invert solver of a SLEPc spectral transformation ``st`` (operator
    A - sigma M, like K_e): MUMPS LU or CG + BoomerAMG. Returns the method used."""
    chosen = choose_solver(V, method, "stiffness")
    if chosen == "direct":
        _configure_factor(st.getKSP(), "cholesky")
    else:
        _configure_iterative(st.getKSP(), A, V, "stiffness", "flexdyn_modes_")
    return chosen


# --- thickness coordinates (flexdyn/fem/thickness.py) --------------------------------------------

def owned_nodes(V) -> tuple[np.ndarray, int]:
    """Coordinates (n_owned, 3) of the owned nodes of a blocked space and the global index of
    the first (node i's dofs are block i: global dof 3 i + k)."""
    index_map = V.dofmap.index_map
    x = V.tabulate_dof_coordinates()[:index_map.size_local]
    return np.array(x, dtype=float), int(index_map.local_range[0])


def matrix_from_rows(like: PETSc.Mat, rows: np.ndarray, cols: np.ndarray,
                     values: np.ndarray) -> PETSc.Mat:
    """A matrix with ``like``'s row and column layout from (global row, global column, value)
    triplets of this process's owned rows."""
    r0, r1 = like.getOwnershipRange()
    order = np.lexsort((cols, rows))
    rows, cols, values = rows[order], cols[order], values[order]
    indptr = np.searchsorted(rows, np.arange(r0, r1 + 1)).astype(PETSc.IntType)
    A = PETSc.Mat().createAIJ(size=like.getSizes(), comm=like.comm,
                              csr=(indptr, cols.astype(PETSc.IntType),
                                   values.astype(PETSc.ScalarType)))
    A.assemble()
    return A


def triple_product(A: PETSc.Mat, P: PETSc.Mat) -> PETSc.Mat:
    """P^T A P (PETSc MatPtAP), a new matrix."""
    return A.ptap(P)


def add_matrix(Y: PETSc.Mat, a: float, X: PETSc.Mat, same_pattern: bool = False) -> None:
    """Y += a X."""
    structure = (PETSc.Mat.Structure.SAME_NONZERO_PATTERN if same_pattern
                 else PETSc.Mat.Structure.DIFFERENT_NONZERO_PATTERN)
    Y.axpy(a, X, structure=structure)


def zero_rows_columns(A: PETSc.Mat, rows: np.ndarray, diagonal: float = 0.0) -> None:
    """Zero the rows and columns ``rows`` (global indices, each process its own) of A."""
    A.zeroRowsColumns(np.asarray(rows, dtype=PETSc.IntType), diag=diagonal)


def absolute_matrix(A: PETSc.Mat) -> PETSc.Mat:
    """|A| entrywise, same layout."""
    indptr, indices, values = A.getValuesCSR()
    B = PETSc.Mat().createAIJ(size=A.getSizes(), comm=A.comm,
                              csr=(indptr, indices, np.abs(values)))
    B.assemble()
    return B
