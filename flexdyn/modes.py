"""Stage 4: vibration modes of a clamped panel with SLEPc (shift-invert, MUMPS).

K_e phi = lambda M phi, K assembled with 1 and M with 0 on the constrained diagonal so
the constrained dofs give no spurious finite eigenvalues; modes are mass-normalized.

The finite-element stack (DOLFINx, PETSc, SLEPc, mpi4py) is imported inside the functions
that use it: importing this module (e.g. for the ``Modes``/``PanelModel`` types when
cached operators are read) loads none of it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .errors import InputError, NumericalError
from .mesh import CLAMPED_TAG, PanelMesh, load_panel_mesh
from .output import mpi_world
from .scene import Panel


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

    @property
    def comm(self) -> MPI.Comm:
        return self.pmesh.mesh.comm

    @property
    def n_dofs(self) -> int:
        from . import compat
        return compat.global_size(self.V)


def build_panel_model(panel: Panel, comm=None, solver: str = "auto") -> PanelModel:
    """Mesh the panel, build its space and forms, assemble K_e and M (``comm``: default
    MPI.COMM_WORLD; ``solver``: the method of its linear solves, ``auto`` resolved here once
    by ``compat.choose_solver``)."""
    from . import compat
    from .forms import PanelForms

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
    t2 = time.perf_counter()
    return PanelModel(panel, pmesh, V, forms, bcs, K, M,
                      timings={"mesh": t1 - t0, "assemble": t2 - t1},
                      solver=compat.choose_solver(V, solver))


@dataclass
class Modes:
    """Lowest ``n`` mass-normalized modes: eigenvalues (rad/s)^2 and owned dof values."""

    panel: str
    eigenvalues: np.ndarray  # (n,)
    vectors: list            # n PETSc Vecs (distributed)
    residuals: np.ndarray    # relative residual ||K phi - lambda M phi|| / ||K phi||
    n_dofs: int
    wall_time_s: float

    @property
    def frequencies_hz(self) -> np.ndarray:
        return np.sqrt(np.maximum(self.eigenvalues, 0.0)) / (2 * np.pi)


def _eigensolver(model: PanelModel, n: int, tol: float):
    """SLEPc Krylov-Schur for the n eigenvalues of K_e phi = lambda M phi nearest zero, by
    shift-invert about zero (a MUMPS factorization, or CG + BoomerAMG: ``model.solver``)."""
    from slepc4py import SLEPc

    from . import compat

    eps = SLEPc.EPS().create(model.comm)
    eps.setOperators(model.K, model.M)
    eps.setProblemType(SLEPc.EPS.ProblemType.GHEP)
    eps.setType(SLEPc.EPS.Type.KRYLOVSCHUR)
    eps.setDimensions(nev=n, ncv=max(2 * n + 1, n + 15))
    eps.setTolerances(tol, 500)
    eps.setWhichEigenpairs(SLEPc.EPS.Which.TARGET_MAGNITUDE)
    eps.setTarget(0.0)
    st = eps.getST()
    st.setType(SLEPc.ST.Type.SINVERT)
    st.setShift(0.0)
    compat.configure_st_solver(st, model.K, model.V, model.solver)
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
    lam = np.empty(n)
    vectors, residuals = [], np.empty(n)
    Mphi = model.M.createVecRight()
    Kphi = model.M.createVecRight()
    for i in range(n):
        vr = model.K.createVecRight()
        lam[i] = eps.getEigenpair(i, vr).real
        model.M.mult(vr, Mphi)
        vr.scale(1.0 / np.sqrt(vr.dot(Mphi)))
        fix_sign(vr)
        model.K.mult(vr, Kphi)
        model.M.mult(vr, Mphi)
        # Rayleigh quotient: second-order accurate in the eigenvector, so the eigenvalue
        # does not carry the round-off of the shift-invert solves (serial == parallel)
        lam[i] = vr.dot(Kphi) / vr.dot(Mphi)
        scale = Kphi.norm()
        Kphi.axpy(-lam[i], Mphi)
        residuals[i] = Kphi.norm() / max(scale, 1e-300)
        vectors.append(vr)
    order = np.argsort(lam)
    low, res = lam[order[0]], residuals[order[0]]
    if np.all(np.isfinite(lam)) and low <= 0 and res > 1e-2:
        p = model.panel
        raise NumericalError(p.name, None,
                             f"modal solve inaccurate (eigenvalue {low:.3g}, relative residual "
                             f"{res:.2g}): the stiffness is too ill-conditioned for double "
                             f"precision (thickness/length = {p.thickness / p.length:.2g}; the "
                             "solid model resolves about 5e-4 and above)")
    if not np.all(np.isfinite(lam)) or lam[order[0]] <= 0:
        raise NumericalError(model.panel.name, None,
                             f"modal solve gave a non-positive eigenvalue {lam[order[0]]:.3g}: "
                             "the panel is not properly clamped")
    return Modes(model.panel.name, lam[order], [vectors[i] for i in order], residuals[order],
                 model.n_dofs, time.perf_counter() - t0)


def fix_sign(vec: PETSc.Vec) -> None:
    """Make the largest-magnitude entry positive, so mode signs agree across runs and ranks."""
    lo_idx, lo_val = vec.min()
    hi_idx, hi_val = vec.max()
    if abs(lo_val) > abs(hi_val) * (1 + 1e-9):
        vec.scale(-1.0)


class MonitorProbe:
    """Values of a panel's displacement at its monitor points, from the owning process."""

    def __init__(self, model: PanelModel):
        from . import compat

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

        from . import compat

        out = np.zeros((len(self.names), 3))
        if len(self.names):
            vals = compat.evaluate(u, self.points, self.cells)
            out[self.mine] = vals[self.mine]
        return self.comm.allreduce(out, op=MPI.SUM).ravel()
