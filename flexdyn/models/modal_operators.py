"""Stage 5: reduced operators of a panel, projected from the UFL forms of (W).

FORMULATION.md section 4. With Phi the mass-normalized modes and the 12 motion scalars
s = (a_O,1..3, alpha_1..3, omega_1^2, omega_2^2, omega_3^2, omega_1 omega_2, omega_1 omega_3,
omega_2 omega_3), the reduced equations are

    q'' + G(t) q' + [K_r + K_alpha(t) + K_omega(t) + K_G(t)] q = Q(t),
    G = sum_k omega_k G_k,  K_alpha = sum_k alpha_k S_k,  K_omega + K_G = sum_c s_c (W_c + K_G^c),
    Q = sum_c s_c Q_c   (c over all 12 scalars; W_c = 0 for the a_O, alpha cases).

Every matrix is Phi^T A Phi with A assembled from a derivative of (W) (``forms.PanelForms``)
at a unit value of the motion constants; the pair cases (omega_k omega_l, k < l) follow by
polarization, A(e_k + e_l) - A(e_k) - A(e_l).

The clamp loads (section 7), y = (F, M_O) in panel components, linearized in q like the
equations, are projected from ``forms.clamp_load`` in the same way:

    y = sum_c s_c (Y_c + L_c q) + sum_k omega_k D_k q' + A q''

with Y_c the rigid-body loads (the functional at rest), L_c, D_k and A its derivatives in u,
u_t and u_tt (modal participation factors; L_c includes the moment arm u of the rigid
acceleration).

The finite-element stack (``compat``: DOLFINx, PETSc; mpi4py) is imported inside the
functions that do finite-element work, so reading cached operators
(``reduced_operators`` on a cache hit) imports none of it.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flexdyn.errors import NumericalError
from flexdyn.fem.mesh import mesh_key
from flexdyn.fem.modes import (Modes, MonitorProbe, PanelModel, build_panel_model,
                               solve_failure_cause, project, solve_modes, solve_operators)
from flexdyn.kinematics.motion import MotionScalars
from flexdyn.output import atomic_write, world
from flexdyn.input.scene import Panel

SCALARS, PAIRS = MotionScalars.NAMES, MotionScalars.PAIRS  # the motion's one order
CACHE_VERSION = 8
CACHE_ENV = "FLEXDYN_CACHE_DIR"


@dataclass(kw_only=True)
class ProjectedPanel:
    """What every reduced model projects on its basis V of one panel (plain numpy, panel
    components; ``size`` columns): the motion's operators of section 4, the clamp loads'
    (section 7) and the applied loads' (section 12). ``kg``/``linear`` specialize it on the
    modes (:class:`ReducedPanel`), ``nl`` on its enriched basis
    (``nl_basis.NonlinearBasis``); the loads, momentum and field writers take either."""

    panel: str
    key: str
    eigenvalues: np.ndarray          # (n,) of the vibration modes, (rad/s)^2
    gyroscopic: np.ndarray           # (3, size, size)  G_k (omega_k = 1)
    coupling: np.ndarray             # (3, size, size)  S_k (alpha_k = 1)
    spin: np.ndarray                 # (6, size, size)  W_c for the omega-product cases
    load: np.ndarray                 # (12, size)    Q_c
    geometric: np.ndarray            # (12, size, size) K_G^c (zero where not computed)
    load_cases: tuple                # scalars whose K_G^c was computed
    load_rigid: np.ndarray           # (12, 6)    Y_c: rigid-body clamp loads (F, M_O)
    load_q: np.ndarray               # (12, 6, size) L_c
    load_qdot: np.ndarray            # (3, 6, size)  D_k (omega_k = 1)
    load_qddot: np.ndarray           # (6, size)     A
    monitor_modes: dict              # monitor -> (3, size) basis values at the point
    mode_peak: np.ndarray            # (size,) max |V_i| over the mesh
    n_dofs: int
    timings: dict = field(default_factory=dict)
    from_cache: bool = False
    applied_names: tuple = ()        # the unit applied loads (fem.attachments.UnitLoad)
    applied_load: np.ndarray | None = None        # (L, size)    V^T F_l
    applied_rigid: np.ndarray | None = None       # (L, 6)    their (F, M_O) at rest
    applied_q: np.ndarray | None = None           # (L, 6, size) the moment arm of u
    pair_inertia: np.ndarray | None = None  # (size, size, 3, 3) int rho V_i^a V_j^b dV: the
    # clamp loads' second-order terms (nl's; None: loads first order in q, like kg's equations)

    def __post_init__(self):
        m, L = self.size, len(self.applied_names)
        for name, shape in (("applied_load", (L, m)), ("applied_rigid", (L, 6)),
                            ("applied_q", (L, 6, m))):
            if getattr(self, name) is None:
                setattr(self, name, np.zeros(shape))

    @property
    def size(self) -> int:
        """The basis' column count (``n`` of the modal models, ``m`` of nl's)."""
        return self.load.shape[1]

    @property
    def frequencies_hz(self) -> np.ndarray:
        return np.sqrt(np.maximum(self.eigenvalues, 0)) / (2 * np.pi)


@dataclass(kw_only=True)
class ReducedPanel(ProjectedPanel):
    """The modal models' operators: V the n vibration modes (K_r = diag(eigenvalues))."""

    modal_residuals: np.ndarray
    static_residuals: dict
    applied_geometric: np.ndarray | None = None   # (L, n, n) K_G of their static stress

    def __post_init__(self):
        super().__post_init__()
        if self.applied_geometric is None:
            L = len(self.applied_names)
            self.applied_geometric = np.zeros((L, self.n, self.n))

    @property
    def n(self) -> int:
        return len(self.eigenvalues)


def cache_directory() -> Path:
    env = os.environ.get(CACHE_ENV)
    return Path(env) if env else Path.home() / ".cache" / "flexdyn" / "operators"


def operator_key(panel: Panel, n: int) -> str:
    """Hash of everything the operators depend on (geometry, material, mesh, monitors, n).

    The panel's offset and orientation in its frame do not enter: the operators are in
    panel components and the offset is carried by the panel's motion (``motion``)."""
    m, mat = panel.mesh, panel.material
    blob = {"L": panel.length, "W": panel.width, "H": panel.thickness,
            "E": mat.E, "nu": mat.nu, "rho": mat.rho, "mesh": [m.order, m.element, mesh_key(panel)],
            "monitors": {k: list(map(float, v)) for k, v in sorted(panel.monitors.items())},
            "n": n, "version": CACHE_VERSION}
    if panel.masses or panel.applied:     # what the panel carries (issue 19)
        blob["attached"] = attachment_key(panel)
    return hashlib.sha256(json.dumps(blob, sort_keys=True).encode()).hexdigest()[:20]


def attachment_key(panel: Panel) -> dict:
    """The point masses and applied loads as the operators see them (the loads' time
    functions only through which components are zero)."""
    from flexdyn.input.attached import PointLoad

    def load(a):
        if isinstance(a, PointLoad):
            return {"at": list(map(float, a.at)), "r": a.radius,
                    "zero": [f.text == "0" or f.text == "0.0" for f in a.force]}
        return {"on": a.on, "p": a.pressure is not None,
                "zero": [] if a.traction is None else
                [f.text == "0" or f.text == "0.0" for f in a.traction]}
    return {"masses": {k: [list(map(float, m.at)), m.mass, np.asarray(m.inertia).tolist(),
                           m.radius] for k, m in sorted(panel.masses.items())},
            "applied": {k: load(a) for k, a in sorted(panel.applied.items())}}


def project_vector(b: PETSc.Vec, vectors: list, comm: MPI.Comm) -> np.ndarray:
    """Phi^T b for distributed mode vectors."""
    from mpi4py import MPI

    phi = np.column_stack([v.array for v in vectors])
    return comm.allreduce(phi.T @ b.array, op=MPI.SUM)


class _Assembler:
    """Assembles a form at given motion constants, with polarization for omega pairs."""

    def __init__(self, model: PanelModel):
        from flexdyn.fem import compat

        self.model, self.compat = model, compat

    def matrix(self, form, **motion) -> PETSc.Mat:
        self.model.forms.motion.set(**motion)
        return self.compat.assemble_matrix(form, [], diagonal=0.0)

    def vector(self, form, **motion) -> PETSc.Vec:
        self.model.forms.motion.set(**motion)
        return self.compat.assemble_vector(form, self.model.bcs)

    def scalar(self, form, **motion) -> float:
        self.model.forms.motion.set(**motion)
        return self.compat.assemble_scalar(form, self.model.comm)

    def polarized(self, kind: str, form, index: int):
        """A(e_k + e_l) - A(e_k) - A(e_l) for pair cases, A(unit) otherwise."""
        get = {"matrix": self.matrix, "vector": self.vector, "scalar": self.scalar}[kind]
        A = get(form, **MotionScalars.unit(index))
        if index >= 6:
            k, l = PAIRS[index - 6]
            if k != l:
                e = np.eye(3)
                for other in (get(form, omega=e[k]), get(form, omega=e[l])):
                    if kind == "scalar":
                        A -= other
                    else:
                        A.axpy(-1.0, other)
        self.model.forms.motion.set()
        return A


def clamp_load_operators(model: PanelModel, vecs: list) -> dict:
    """Y_c, L_c, D_k and A of the clamp loads (module docstring) on the basis ``vecs`` (any
    distributed vectors vanishing on the clamp: modes, or an enriched basis), one load
    component at a time (``forms.RigidWeights.select``); keys as in ``ReducedPanel``."""
    from flexdyn.fem import compat

    comm, forms, n = model.comm, model.forms, len(vecs)
    asm = _Assembler(model)
    functional = compat.compile_form(forms.clamp_load())
    d_u, d_ut, d_utt = (compat.compile_form(f) for f in forms.clamp_load_derivatives())
    out = {"load_rigid": np.zeros((12, 6)), "load_q": np.zeros((12, 6, n)),
           "load_qdot": np.zeros((3, 6, n)), "load_qddot": np.zeros((6, n))}
    for j in range(6):
        forms.weights.select(j)
        for c in range(12):
            out["load_rigid"][c, j] = asm.polarized("scalar", functional, c)
            out["load_q"][c, j] = project_vector(asm.polarized("vector", d_u, c), vecs, comm)
        for k in range(3):
            out["load_qdot"][k, j] = project_vector(asm.vector(d_ut, omega=np.eye(3)[k]),
                                                    vecs, comm)
        out["load_qddot"][j] = project_vector(asm.vector(d_utt), vecs, comm)
    forms.weights.force.value[:] = forms.weights.moment.value[:] = 0.0
    forms.motion.set()
    for body, BV in _bodies(model, vecs):
        _add_body_clamp_loads(out, body, BV)
    return out


def _bodies(model: PanelModel, vecs: list) -> list:
    att = getattr(model, "attachments", None)
    return att.projected(vecs) if att else []


def _affine_jacobian(fn, size: int = 12) -> np.ndarray:
    """(rows, size) of an affine function of a 12-vector, exactly (its columns)."""
    zero = fn(np.zeros(size))
    return np.column_stack([fn(e) - zero for e in np.eye(size)])


def _linear_part(fn, size: int = 12) -> np.ndarray:
    """(rows, size): the linear part of a quadratic function of a 12-vector, exactly
    (central differences: fn(e) - fn(0) would add its quadratic term at e)."""
    return np.column_stack([0.5 * (fn(e) - fn(-e)) for e in np.eye(size)])


def _add_body_clamp_loads(out: dict, body, BV: np.ndarray) -> None:
    """A rigid body's Y_c, L_c, D_k, A (``fem.attachments.RigidBody.clamp_load``) on a
    basis whose region coordinates are BV (12, n)."""
    from flexdyn.fem.attachments import polarized

    z = np.zeros(12)
    for c in range(12):
        out["load_rigid"][c] += polarized(lambda m: body.clamp_load(m, z, z, z), c)
        out["load_q"][c] += polarized(lambda m: _linear_part(      # the moment arm u x a
            lambda y: body.clamp_load(m, y, z, z)), c) @ BV
    for k in range(3):
        m = MotionScalars.unit(6 + k)
        out["load_qdot"][k] += _affine_jacobian(lambda y: body.clamp_load(m, z, y, z)) @ BV
    rest = {"acc_origin": np.zeros(3), "omega": np.zeros(3), "alpha": np.zeros(3)}
    out["load_qddot"] += _affine_jacobian(lambda y: body.clamp_load(rest, z, z, y)) @ BV


def _add_body_inertia(gyro, coupling, spin, body, BV) -> None:
    """A rigid body's G_k, S_k and W_c (section 4's inertia operators) on the basis."""
    from flexdyn.fem.attachments import polarized

    for k in range(3):
        gyro[k] += BV.T @ body.acceleration_matrices(np.eye(3)[k], np.zeros(3))[1] @ BV
        coupling[k] += BV.T @ body.acceleration_matrices(np.zeros(3), np.eye(3)[k])[0] @ BV
    for p in range(6):
        S = polarized(lambda m: body.acceleration_matrices(m["omega"], m["alpha"])[0], 6 + p)
        spin[p] += BV.T @ S @ BV


def rigid_forces(model: PanelModel, rigid, asm) -> list:
    """The 12 polarized rigid-inertia vectors int rho v . (a_O + alpha x X + omega x omega x X)
    of the unit cases, the point masses' B^T sum_p w_p W_p^T (...) added."""
    from flexdyn.fem.attachments import polarized

    forces = [asm.polarized("vector", rigid, c) for c in range(12)]
    att = getattr(model, "attachments", None)
    for body in (att.bodies if att else []):
        for c in range(12):
            y = polarized(lambda m: body.rigid_load(**m), c)
            forces[c].axpy(1.0, body.region.adjoint(y, forces[c]))
    return forces


def reduce_panel(model: PanelModel, modes: Modes, load_cases: tuple[str, ...]) -> ReducedPanel:
    """All reduced operators of a panel; K_G^c only for the ``load_cases`` named."""
    from mpi4py import MPI

    from flexdyn.fem import compat

    comm, forms, vecs = model.comm, model.forms, modes.vectors
    n = len(vecs)
    asm = _Assembler(model)
    t0 = time.perf_counter()
    stiff_u = compat.compile_form(forms.inertia_stiffness())
    damp_u = compat.compile_form(forms.inertia_damping())
    rigid = compat.compile_form(forms.rigid_inertia())
    gyro = np.array([project(asm.matrix(damp_u, omega=np.eye(3)[k]), vecs, comm) for k in range(3)])
    coupling = np.array([project(asm.matrix(stiff_u, alpha=np.eye(3)[k]), vecs, comm)
                         for k in range(3)])
    spin = np.array([project(asm.polarized("matrix", stiff_u, 6 + p), vecs, comm)
                     for p in range(6)])
    for body, BV in _bodies(model, vecs):
        _add_body_inertia(gyro, coupling, spin, body, BV)
    forces = rigid_forces(model, rigid, asm)
    load = -np.array([project_vector(b, vecs, comm) for b in forces])
    loads = clamp_load_operators(model, vecs)
    forms.motion.set()
    t1 = time.perf_counter()
    unit = {name: _negated(forces[c]) for c, name in enumerate(SCALARS) if name in load_cases}
    geometric, residuals = load_case_geometric_stiffness(model, vecs, unit)
    applied = applied_operators(model, vecs, residuals)
    t2 = time.perf_counter()
    monitor_modes = _monitor_modes(model, vecs)
    peak = np.array([comm.allreduce(np.abs(v.array).max() if v.array.size else 0.0, op=MPI.MAX)
                     for v in vecs])
    t3 = time.perf_counter()
    return ReducedPanel(
        panel=model.panel.name, key=operator_key(model.panel, n), eigenvalues=modes.eigenvalues,
        gyroscopic=gyro, coupling=coupling, spin=spin, load=load, geometric=geometric,
        load_cases=tuple(c for c in SCALARS if c in load_cases), **loads,
        monitor_modes=monitor_modes,
        mode_peak=peak, n_dofs=modes.n_dofs, modal_residuals=modes.residuals,
        static_residuals=residuals, **applied,
        timings={"projections": (t1 - t0) + (t3 - t2), "static_solves": t2 - t1})


def applied_operators(model: PanelModel, vecs: list, residuals: dict,
                      geometric: bool = True) -> dict:
    """The applied loads on the basis: Phi^T F_l, their clamp loads at rest and the arm of
    u, and (``geometric``) K_G of their static stress, K_e u_l = F_l (FORMULATION.md
    sections 4, 12: kg's K_G^c machinery for a load that is not inertial)."""
    att = getattr(model, "attachments", None)
    units = att.loads if att else []
    n = len(vecs)
    out = {"applied_names": tuple(u.name for u in units),
           "applied_load": np.array([project_vector(u.vector, vecs, model.comm) for u in units])
           .reshape(len(units), n),
           "applied_rigid": np.array([u.rigid for u in units]).reshape(len(units), 6),
           "applied_q": np.array([u.arm(vecs) for u in units]).reshape(len(units), 6, n),
           "applied_geometric": np.zeros((len(units), n, n))}
    if units and geometric:
        from flexdyn.fem import compat

        solver = StaticSolver(model)
        try:
            u_c = compat.function(model.V)
            kg_form = compat.compile_form(model.forms.geometric_stiffness(u_c))
            for i, u in enumerate(units):
                x = solver.solve(u.vector.copy(), f"applied {u.name}")
                x.copy(compat.petsc_vec(u_c))
                compat.scatter_forward(u_c)
                out["applied_geometric"][i] = project(
                    compat.assemble_matrix(kg_form, [], diagonal=0.0), vecs, model.comm)
        finally:
            solver.destroy()
        residuals.update(solver.residuals)
    return out


def _negated(b: PETSc.Vec) -> PETSc.Vec:
    out = b.copy()
    out.scale(-1.0)
    return out


def unit_loads(model: PanelModel, load_cases: tuple) -> dict:
    """f_c = -int rho v . (rigid acceleration of unit case c) for the named cases (section
    4's body forces, the right-hand sides of the static solves; the omega-pair cases by
    polarization), constrained entries zero."""
    from flexdyn.fem import compat

    rigid = compat.compile_form(model.forms.rigid_inertia())
    forces = rigid_forces(model, rigid, _Assembler(model))
    return {name: _negated(forces[c]) for c, name in enumerate(SCALARS) if name in load_cases}


class StaticSolver:
    """K_e x = b on the full mesh (one MUMPS factorization), with the backward error of
    each solve in ``residuals`` (keyed by the name given). With the model's thickness
    coordinates (``modes.solve_operators``) it solves K' c = T^T b and returns x = T c."""

    def __init__(self, model: PanelModel):
        from flexdyn.fem import compat

        self.model, self.compat = model, compat
        self.K, _ = solve_operators(model)
        self.ksp = compat.linear_solver(self.K, model.V, model.solver, "stiffness")
        self.cause = solve_failure_cause(model)
        self.residuals = {}
        self.abs_K = None

    def solve(self, b: PETSc.Vec, name: str, what: str | None = None) -> PETSc.Vec:
        """x with K_e x = b (b's constrained entries are zeroed); ``what`` names the solve
        in a NumericalError (default ``name``)."""
        from petsc4py import PETSc

        model, what, basis = self.model, what or name, self.model.basis
        self.compat.zero_constrained(b, model.bcs)
        rhs = basis.restrict(b) if basis is not None else b
        x = self.K.createVecRight()
        try:
            self.ksp.solve(rhs, x)
        except PETSc.Error as exc:
            raise NumericalError(model.panel.name, None, f"static solve for {what} failed in "
                                 f"PETSc (error {exc.ierr}): {self.cause}") from None
        if self.ksp.getConvergedReason() < 0 or not np.isfinite(x.norm()):
            raise NumericalError(model.panel.name, None,
                                 f"static solve for {what} failed (singular stiffness?)")
        self.residuals[name] = self._backward_error(x, rhs)
        return basis.to_nodal(x) if basis is not None else x

    def _backward_error(self, x: PETSc.Vec, b: PETSc.Vec) -> float:
        """||K x - b|| / (|| |K| |x| || + ||b||): round-off level when the solve succeeded
        (the plain ||K x - b|| / ||b|| of a thin panel is the round-off of the product
        K x, ~ eps (L/t)^3, whatever the solution's accuracy: see modes.solve_modes)."""
        r = b.duplicate()
        self.K.mult(x, r)
        r.axpy(-1.0, b)
        if self.abs_K is None:
            self.abs_K = self.compat.absolute_matrix(self.K)
        mag = x.copy()
        mag.abs()
        scale = b.duplicate()
        self.abs_K.mult(mag, scale)
        return r.norm() / max(scale.norm() + b.norm(), 1e-300)

    def destroy(self) -> None:
        self.ksp.destroy()
        if self.abs_K is not None:
            self.abs_K.destroy()


def load_case_geometric_stiffness(model: PanelModel, vecs: list, loads: dict) -> tuple:
    """K_G^c from the static solution K_e u_c = f_c of each unit load case in ``loads``
    (name -> f_c, ``unit_loads``); returns (K_G (12, n, n), residuals by case name)."""
    if not loads:
        return np.zeros((12, len(vecs), len(vecs))), {}
    solver = StaticSolver(model)
    try:
        statics = {name: solver.solve(f, name, f"load case {name}") for name, f in loads.items()}
    finally:
        solver.destroy()
    return geometric_stiffness_of(model, vecs, statics), solver.residuals


def geometric_stiffness_of(model: PanelModel, vecs: list, statics: dict) -> np.ndarray:
    """(12, n, n): V^T K_G(sigma(u_c)) V (``forms.geometric_stiffness``) for the static
    solution u_c of each load case c in ``statics`` (name -> PETSc Vec), zero elsewhere."""
    from flexdyn.fem import compat

    geometric = np.zeros((12, len(vecs), len(vecs)))
    u_c = compat.function(model.V)
    kg_form = compat.compile_form(model.forms.geometric_stiffness(u_c))
    for name, u in statics.items():
        u.copy(compat.petsc_vec(u_c))
        compat.scatter_forward(u_c)
        geometric[SCALARS.index(name)] = project(
            compat.assemble_matrix(kg_form, [], diagonal=0.0), vecs, model.comm)
    return geometric


def _monitor_modes(model: PanelModel, vecs: list) -> dict:
    """Mode values (3, n) at each monitor point (``modes.MonitorProbe``)."""
    from flexdyn.fem import compat

    probe = MonitorProbe(model)
    phi = compat.function(model.V)
    values = np.zeros((len(probe.names) * 3, len(vecs)))
    for j, v in enumerate(vecs):
        v.copy(compat.petsc_vec(phi))
        compat.scatter_forward(phi)
        values[:, j] = probe.values(phi)
    return {k: values[3 * i:3 * i + 3] for i, k in enumerate(probe.names)}


# --- cache -----------------------------------------------------------------------------

_ARRAYS = ("eigenvalues", "gyroscopic", "coupling", "spin", "load", "geometric", "mode_peak",
           "modal_residuals", "load_rigid", "load_q", "load_qdot", "load_qddot",
           "applied_load", "applied_rigid", "applied_q", "applied_geometric")


def save_operators(obj, path: Path, arrays: tuple, meta: dict) -> None:
    """Write the named array attributes of ``obj``, its ``monitor_modes`` and the JSON
    ``meta`` as ``.npz`` (atomically, ``output.atomic_write``; no pickled objects)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    names = list(obj.monitor_modes)
    data = {k: getattr(obj, k) for k in arrays}
    data["monitor_values"] = (np.array([obj.monitor_modes[k] for k in names]) if names
                              else np.zeros((0, 3, len(obj.mode_peak))))
    data["meta"] = np.array(json.dumps({**meta, "monitors": names}))
    atomic_write(path, lambda fh: np.savez(fh, **data), binary=True)


def load_operators(path: Path, arrays: tuple) -> tuple[dict, dict]:
    """(arrays by name plus ``monitor_modes``, meta) of a file from ``save_operators``."""
    with np.load(path, allow_pickle=False) as z:
        meta = json.loads(str(z["meta"]))
        out = {k: z[k] for k in arrays}
        out["monitor_modes"] = {k: z["monitor_values"][i]
                                for i, k in enumerate(meta.pop("monitors"))}
    return out, meta


def read_cache(path: Path, load, comm=None):
    """The cache entry ``load(path)``, read by rank 0 and broadcast, or None (absent or
    unreadable): every rank then takes the same branch (none may enter the collective
    finite-element work alone)."""
    comm = comm or world()
    entry = None
    if comm.rank == 0 and path.exists():
        try:
            entry = load(path)
        except (OSError, ValueError, KeyError):
            entry = None
    return comm.bcast(entry, root=0)


def write_cache(entry, path: Path, save, comm=None) -> None:
    """``save(entry, path)`` on rank 0; a read-only cache only costs time."""
    if (comm or world()).rank == 0:
        try:
            save(entry, path)
        except OSError:
            pass


def save_reduced(red: ReducedPanel, path: Path) -> None:
    """Write the operators as ``.npz`` (``save_operators``)."""
    save_operators(red, path, _ARRAYS, {
        "panel": red.panel, "key": red.key, "load_cases": list(red.load_cases),
        "applied_names": list(red.applied_names),
        "n_dofs": red.n_dofs, "static_residuals": red.static_residuals, "timings": red.timings})


def load_reduced(path: Path) -> ReducedPanel:
    arrays, meta = load_operators(path, _ARRAYS)
    meta["load_cases"] = tuple(meta["load_cases"])
    meta["applied_names"] = tuple(meta["applied_names"])
    return ReducedPanel(**arrays, **meta, from_cache=True)


def reduced_operators(panel: Panel, n: int, load_cases: tuple[str, ...], *,
                      comm: MPI.Comm | None = None, use_cache: bool = True,
                      cache_dir: Path | None = None, solver: str = "auto") -> ReducedPanel:
    """The panel's reduced operators with ``n`` modes, from the cache when possible (then
    without importing the finite-element stack; ``comm``: default MPI.COMM_WORLD;
    ``solver``: the method of the modal and static solves, ``compat.linear_solver``).

    A cached entry is used when it holds every requested load case; otherwise the
    finite-element work is redone for the union of cached and requested cases.
    """
    key = operator_key(panel, n)
    path = (cache_dir or cache_directory()) / f"{panel.name}-{key}.npz"
    t0 = time.perf_counter()
    cached = read_cache(path, load_reduced, comm) if use_cache else None
    if cached is not None and set(load_cases) <= set(cached.load_cases):
        cached.timings = {"cache_load": time.perf_counter() - t0}
        return cached
    wanted = tuple(sorted(set(load_cases) | set(cached.load_cases if cached else ()),
                          key=SCALARS.index))
    t0 = time.perf_counter()
    model = build_panel_model(panel, comm, solver)
    modes = solve_modes(model, n)
    red = reduce_panel(model, modes, wanted)
    red.timings.update(model.timings)
    red.timings["modes"] = modes.wall_time_s
    red.timings["total"] = time.perf_counter() - t0
    write_cache(red, path, save_reduced, comm)
    return red
