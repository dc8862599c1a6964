"""Stage 4: vibration modes of a clamped panel with SLEPc (shift-invert, MUMPS).

K_e phi = lambda M phi, K assembled with 1 and M with 0 on the constrained diagonal so
the constrained dofs give no spurious finite eigenvalues; modes are mass-normalized.
With the direct solver the problem is solved in thickness coordinates
(:mod:`flexdyn.fem.thickness`), which keeps panels down to thickness/length ~ 1e-5 within
double precision; the modes are returned as nodal values.

The finite-element stack (DOLFINx, PETSc, SLEPc, mpi4py) is imported inside the functions
that use it: importing this module (e.g. for the ``Modes``/``PanelModel`` types when
cached operators are read) loads none of it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from flexdyn.errors import InputError, NumericalError
from flexdyn.fem.mesh import CLAMPED_TAG, PanelMesh, load_panel_mesh
from flexdyn.output import mpi_world
from flexdyn.input.scene import Panel
from flexdyn.fem.thickness import ThicknessBasis


@dataclass
class PanelModel:
    """A panel's finite-element model: space, forms, clamped condition, K and M."""

    panel: Panel
    pmesh: PanelMesh
    V: object
    forms: PanelForms
    bcs: list
    K: PETSc.Mat
    M: PETSc.Mat
    timings: dict = field(default_factory=dict)
    solver: str = "direct"   # its linear solves: direct or iterative (compat.linear_solver)
    basis: ThicknessBasis | None = None   # K, M in thickness coordinates (direct solver)
    attachments: object = None            # fem.attachments.Attachments: masses, loads

    @property
    def comm(self) -> MPI.Comm:
        return self.pmesh.mesh.comm

    @property
    def n_dofs(self) -> int:
        from flexdyn.fem import compat
        return compat.global_size(self.V)


def build_panel_model(panel: Panel, comm=None, solver: str = "auto") -> PanelModel:
    """Mesh the panel, build its space and forms, assemble K_e and M (``comm``: default
    MPI.COMM_WORLD; ``solver``: the method of its linear solves, ``auto`` resolved here once
    by ``compat.choose_solver``)."""
    from flexdyn.fem import attachments, compat
    from flexdyn.fem.forms import PanelForms
    from flexdyn.fem.thickness import thickness_basis

    comm = comm or mpi_world()
    t0 = time.perf_counter()
    pmesh = load_panel_mesh(panel, comm)
    t1 = time.perf_counter()
    V = compat.vector_space(pmesh.mesh, panel.mesh.order)
    forms = PanelForms.create(V, panel.material, panel.mesh.order, panel.mesh.element,
                              panel.damping)
    bcs = [compat.clamped_bc(V, pmesh.facet_tags, CLAMPED_TAG)]
    K = compat.assemble_matrix(compat.compile_form(forms.elastic_stiffness()), bcs, diagonal=1.0)
    M = compat.assemble_matrix(compat.compile_form(forms.mass()), bcs, diagonal=0.0)
    model = PanelModel(panel, pmesh, V, forms, bcs, K, M, solver=compat.choose_solver(V, solver))
    model.attachments = attachments.build(model)     # point masses and applied loads
    model.attachments.add_to_mass(M)                 # the masses count in the modes
    t2 = time.perf_counter()
    if model.solver == "direct":
        model.basis = thickness_basis(forms, bcs, K, M, panel.length)
    t3 = time.perf_counter()
    _check_finite(panel, K, M, model.basis)
    model.timings = {"mesh": t1 - t0, "assemble": t2 - t1, "thickness": t3 - t2}
    return model


def _check_finite(panel: Panel, K, M, basis) -> None:
    """An InputError (exit 2) when K_e or M (or their thickness-coordinate forms) overflow
    double precision: a material or a size far outside physics, not a numerical failure."""
    matrices = (K, M) + ((basis.K, basis.M) if basis is not None else ())
    if not all(np.isfinite(A.norm()) for A in matrices):
        raise InputError(f"panel {panel.name}: materials.{panel.material.name}",
                         f"E = {panel.material.E:g} Pa and rho = {panel.material.rho:g} kg/m^3 "
                         "with this panel's size overflow the stiffness or mass matrix")


def solve_operators(model: PanelModel) -> tuple:
    """(K, M) in the coordinates the solves use: the thickness coordinates when the model
    has them (vectors then map back by ``model.basis.to_nodal``), else the nodal K_e, M."""
    if model.basis is not None:
        return model.basis.K, model.basis.M
    return model.K, model.M


def project(A: PETSc.Mat, vectors: list, comm: MPI.Comm) -> np.ndarray:
    """Phi^T A Phi for distributed mode vectors."""
    from mpi4py import MPI

    phi = np.column_stack([v.array for v in vectors])
    y = vectors[0].duplicate()
    out = np.empty((len(vectors), len(vectors)))
    for j, v in enumerate(vectors):
        A.mult(v, y)
        out[:, j] = phi.T @ y.array
    return comm.allreduce(out, op=MPI.SUM)


def project_stiffness(model: PanelModel, vectors: list) -> np.ndarray:
    """V^T K_e V for nodal vectors V, in thickness coordinates when the model has them
    (V^T K_e V with the assembled nodal K_e carries its round-off: for the first mode of
    a 1e-4 strip +7 %, of a 1e-5 strip x800)."""
    if model.basis is None:
        return project(model.K, vectors, model.comm)
    return project(model.basis.K, [model.basis.coefficients(v) for v in vectors], model.comm)


@dataclass
class Modes:
    """Lowest ``n`` mass-normalized modes: eigenvalues (rad/s)^2 and owned dof values."""

    panel: str
    eigenvalues: np.ndarray  # (n,)
    vectors: list            # n PETSc Vecs (distributed)
    residuals: np.ndarray    # ||K phi - lambda M phi|| / || |K| |phi| + lambda |M| |phi| ||
    n_dofs: int
    wall_time_s: float
    error_estimates: np.ndarray | None = None   # relative round-off in lambda (``round_off``)

    @property
    def frequencies_hz(self) -> np.ndarray:
        return np.sqrt(np.maximum(self.eigenvalues, 0.0)) / (2 * np.pi)


def _eigensolver(model: PanelModel, n: int, tol: float):
    """SLEPc Krylov-Schur for the n eigenvalues of K_e phi = lambda M phi nearest zero, by
    shift-invert about zero (a MUMPS factorization, or CG + BoomerAMG: ``model.solver``)."""
    from slepc4py import SLEPc

    from flexdyn.fem import compat

    K, M = solve_operators(model)
    eps = SLEPc.EPS().create(model.comm)
    eps.setOperators(K, M)
    eps.setProblemType(SLEPc.EPS.ProblemType.GHEP)
    eps.setType(SLEPc.EPS.Type.KRYLOVSCHUR)
    eps.setDimensions(nev=n, ncv=max(2 * n + 1, n + 15))
    eps.setTolerances(tol, 500)
    eps.setWhichEigenpairs(SLEPc.EPS.Which.TARGET_MAGNITUDE)
    eps.setTarget(0.0)
    st = eps.getST()
    st.setType(SLEPc.ST.Type.SINVERT)
    st.setShift(0.0)
    compat.configure_st_solver(st, K, model.V, model.solver)
    return eps


def solve_failure_cause(model: PanelModel) -> str:
    """Why a solve with K_e most likely failed, for the message of a NumericalError."""
    if model.solver == "iterative":
        return ("the iterative solver (CG + BoomerAMG) did not converge on K_e, which thin "
                "panels make too ill-conditioned for it: use --solver direct")
    return "singular stiffness?"


def solve_modes(model: PanelModel, n: int, tol: float = 1e-13) -> Modes:
    """The ``n`` lowest modes by shift-invert Krylov-Schur about zero."""
    from mpi4py import MPI
    from petsc4py import PETSc

    from flexdyn.fem import compat

    t0 = time.perf_counter()
    free = model.comm.allreduce(int(np.count_nonzero(model.M.getDiagonal().array)), op=MPI.SUM)
    if n + 1 > free // 2:
        raise InputError(f"panel {model.panel.name}: n_modes / --n",
                         f"{n} modes requested but the mesh has only {free} free dofs "
                         "(refine the mesh or ask for fewer modes)")
    eps = _eigensolver(model, n, tol)
    try:
        eps.solve()
    except PETSc.Error as exc:  # e.g. MUMPS on a singular (unclamped) stiffness
        raise NumericalError(model.panel.name, None, "modal solve failed in SLEPc/PETSc "
                             f"(error {exc.ierr}): {solve_failure_cause(model)}") from None
    nconv = eps.getConverged()
    if nconv < n:
        raise NumericalError(model.panel.name, None,
                             f"SLEPc converged {nconv} of {n} requested modes "
                             f"(reason {eps.getConvergedReason()})")
    K, M = solve_operators(model)
    lam, estimates = np.empty(n), np.empty(n)
    vectors, residuals = [], np.empty(n)
    absolute = (compat.absolute_matrix(K), compat.absolute_matrix(M))
    weights = sign_weights(model)
    for i in range(n):
        vr = K.createVecRight()
        eps.getEigenpair(i, vr)
        lam[i], residuals[i], estimates[i] = _rayleigh(K, M, vr, absolute)
        phi = model.basis.to_nodal(vr) if model.basis is not None else vr
        fix_sign(phi, weights)
        vectors.append(phi)
    for A in absolute:
        A.destroy()
    order = np.argsort(lam)
    low, estimate = lam[order[0]], estimates[order[0]]
    if np.all(np.isfinite(lam)) and estimate > ROUND_OFF_LIMIT:
        p = model.panel
        raise NumericalError(p.name, None,
                             f"modal solve inaccurate (eigenvalue {low:.3g}, which round-off "
                             f"in the stiffness may change by {100 * estimate:.2g} %): the "
                             "stiffness is too ill-conditioned for double precision "
                             f"(thickness/length = {p.thickness / p.length:.2g}; "
                             f"{_resolvable(model)}), or the panel is not clamped")
    if not np.all(np.isfinite(lam)) or low <= 0:
        raise NumericalError(model.panel.name, None,
                             f"modal solve gave a non-positive eigenvalue {low:.3g}: "
                             "the panel is not properly clamped")
    return Modes(model.panel.name, lam[order], [vectors[i] for i in order], residuals[order],
                 model.n_dofs, time.perf_counter() - t0, estimates[order])


# Largest relative round-off estimate (``_rayleigh``) of the lowest eigenvalue accepted. The
# estimate is pessimistic: on the thin strips of bench/bench_thin.py the eigenvalue errors
# were 1/25 to 1/50 of it (0.07 estimated, 0.27 % observed at thickness/length 1e-5).
ROUND_OFF_LIMIT = 0.25


def _rayleigh(K, M, vec, absolute) -> tuple:
    """Mass-normalize ``vec`` (in place); its Rayleigh quotient lambda, the relative residual
    ||K v - lambda M v|| / || |K| |v| + lambda |M| |v| || (a backward error: round-off
    level when the solve converged), and the estimated relative round-off in lambda,
    eps |v|^T |K| |v| / lambda: the shift of lambda by entrywise round-off in the stored
    (or assembled) K, ~ eps (L/t)^4 in the nodal unknowns of a thin panel and
    ~ eps (L/t)^2 (L/h)^2 in thickness coordinates (:mod:`flexdyn.fem.thickness`)."""
    Mv, Kv = M.createVecLeft(), M.createVecLeft()
    M.mult(vec, Mv)
    vec.scale(1.0 / np.sqrt(vec.dot(Mv)))
    K.mult(vec, Kv)
    M.mult(vec, Mv)
    # Rayleigh quotient: second-order accurate in the eigenvector, so the eigenvalue
    # does not carry the round-off of the shift-invert solves (serial == parallel)
    lam = vec.dot(Kv) / vec.dot(Mv)
    Kv.axpy(-lam, Mv)
    mag = vec.copy()
    mag.abs()
    aK, aM = M.createVecLeft(), M.createVecLeft()
    absolute[0].mult(mag, aK)
    absolute[1].mult(mag, aM)
    estimate = np.finfo(float).eps * mag.dot(aK) / max(abs(lam), 1e-300)
    aK.axpy(abs(lam), aM)
    return lam, Kv.norm() / max(aK.norm(), 1e-300), estimate


def _resolvable(model: PanelModel) -> str:
    """What the solver resolves, for the refusal's message."""
    if model.basis is not None:
        return ("in thickness coordinates about 1e-5 on 20 elements per length: fewer, "
                "longer elements resolve thinner panels")
    return "in nodal unknowns about 5e-4: use --solver direct for thickness coordinates"


def fix_sign(vec: PETSc.Vec, weights: PETSc.Vec | None = None) -> None:
    """Make the largest-magnitude entry positive, so mode signs agree across runs and ranks.

    Where the largest positive and negative entries have the same magnitude (to 1e-6; a
    mode antisymmetric about a plane of symmetry), the sign is set by ``weights`` (see
    ``sign_weights``) instead, so that it does not depend on the solver's arbitrary one."""
    lo_idx, lo_val = vec.min()
    hi_idx, hi_val = vec.max()
    if weights is not None and abs(abs(lo_val) - abs(hi_val)) <= 1e-6 * abs(hi_val):
        if vec.dot(weights) < 0:
            vec.scale(-1.0)
    elif abs(lo_val) > abs(hi_val) * (1 + 1e-9):
        vec.scale(-1.0)


def sign_weights(model: PanelModel) -> PETSc.Vec:
    """A smooth field with no symmetry, cos(1.3 x1/L + 2.1 x2/L + 2.9 x3/L + 0.7 k + 0.3) on
    component k, in the nodal layout: its product with a mode breaks ``fix_sign``'s ties
    the same way whatever the dof numbering."""
    from flexdyn.fem import compat

    x, _ = compat.owned_nodes(model.V)
    arg = (x / model.panel.length) @ np.array([1.3, 2.1, 2.9])
    values = np.cos(arg[:, None] + 0.7 * np.arange(3)[None, :] + 0.3).ravel()
    w = model.M.createVecRight()
    w.array[:] = values
    return w


class MonitorProbe:
    """Values of a panel's displacement at its monitor points, from the owning process."""

    def __init__(self, model: PanelModel):
        from flexdyn.fem import compat

        panel, comm = model.panel, model.comm
        self.comm = comm
        self.names = list(panel.monitors)
        self.points = np.array([panel.monitors[k] for k in self.names], dtype=float).reshape(-1, 3)
        cells = compat.locate_points(model.pmesh.mesh, self.points)
        found = comm.allgather(cells >= 0)
        owner = [next((r for r in range(comm.size) if found[r][i]), -1)
                 for i in range(len(self.names))]
        missing = [k for k, o in zip(self.names, owner) if o < 0]
        if missing:
            raise InputError(panel.name, f"monitor point(s) {', '.join(missing)} lie outside "
                             "the panel")
        self.mine = np.array([o == comm.rank for o in owner], dtype=bool)
        self.cells = np.where(self.mine, cells, -1)

    def values(self, u) -> np.ndarray:
        """(n_monitors * 3,) displacement components, identical on every rank."""
        from mpi4py import MPI

        from flexdyn.fem import compat

        out = np.zeros((len(self.names), 3))
        if len(self.names):
            vals = compat.evaluate(u, self.points, self.cells)
            out[self.mine] = vals[self.mine]
        return self.comm.allreduce(out, op=MPI.SUM).ravel()
