"""What a panel carries, on its mesh: point masses and applied loads (FORMULATION.md section 12).

DOLFINx 0.5 has no point integrals, so a point (a mass's or a point force's) is bonded to a
region: the body's quadrature points within ``radius`` of it (the indicator of the ball in
the UFL integrand, on the mass matrix's own rule). The region's motion is the L2 projection
of u onto affine fields over it,

    u_bar(X) = c + H (X - Xc),   c = mean of u,   H = (int u (X - Xc)^T) G^-1,
    G = int (X - Xc)(X - Xc)^T                      (12 coordinates y = (c, H) = B u),

which is exact for any rigid motion of the region, finite rotations included (they are
affine). A point mass is a rigid body of mass m and inertia J about its point X_k; it is
represented by points X_p of weights w_p with its mass, centroid and second moment
(6 points X_k +- s_i e_i, e_i, s_i from J; one point when J = 0), which move with u_bar.
Its inertia work is (W)'s integrand at those points,

    sum_p w_p a(X_p + u_bar(X_p)) . v_bar(X_p),

with a the absolute acceleration of section 2 (a_O, alpha, omega x omega x, Coriolis, gravity
through a_O): exact in the rigid limit (translation, rotation and its turning inertia J),
and positive (a rank-12 term B^T M_y B added to M: a rigid body, never a negative density).
A point force P is spread the same way: its virtual work P . v_bar(X_k).

Tractions and pressures are UFL integrals over a facet group (``ds``): a box's faces by
name (located geometrically), a drawing's physical groups and a surface drawing's ``top``
and ``bottom`` by their mesh tags (:func:`flexdyn.input.drawing.face_groups`).
Every applied load is dead (panel axes; a pressure along minus the undeformed normal).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import ufl

from flexdyn.errors import InputError
from flexdyn.input.attached import FaceLoad, PointLoad, PointMass, is_zero
from flexdyn.kinematics.motion import MotionScalars, point_acceleration
from flexdyn.kinematics.vectors import cross_matrix

PAIRS = MotionScalars.PAIRS
BOX_FACE_TAGS = {"tip": 11, "top": 12, "bottom": 13, "side_neg": 14, "side_pos": 15}


# --- regions -------------------------------------------------------------------------------


@dataclass
class Region:
    """The body within ``radius`` of ``point`` (module docstring): its volume, centroid,
    second moment G and the 12 functionals y = B u as distributed vectors (constrained
    entries zero)."""

    point: np.ndarray
    radius: float
    volume: float
    centroid: np.ndarray
    G: np.ndarray
    B: list            # 12 PETSc Vecs: y_j = B[j] . u (every dof, the clamped ones too)
    B0: list           # the same with the clamped entries zero (for M, J: u = 0 there)

    def W(self, X: np.ndarray) -> np.ndarray:
        """(3, 12): u_bar(X) = W(X) y."""
        d = np.asarray(X, float) - self.centroid
        W = np.zeros((3, 12))
        for i in range(3):
            W[i, i] = 1.0
            W[i, 3 + 3 * i:6 + 3 * i] = d
        return W

    def values(self, u) -> np.ndarray:
        """y = B u (12,) of a distributed vector u (every rank)."""
        from mpi4py import MPI

        local = np.array([b.array @ u.array for b in self.B])
        return self.B[0].comm.tompi4py().allreduce(local, op=MPI.SUM)

    def values_of(self, owned: np.ndarray) -> np.ndarray:
        """y = B u (12,) from u's owned dof values (every rank)."""
        from mpi4py import MPI

        n = len(self.B[0].array)
        local = np.array([b.array @ owned[:n] for b in self.B])
        return self.B[0].comm.tompi4py().allreduce(local, op=MPI.SUM)

    def project(self, vectors: list) -> np.ndarray:
        """B V (12, len(vectors)) of distributed vectors."""
        from mpi4py import MPI

        Bm = np.array([b.array for b in self.B])
        V = np.column_stack([v.array for v in vectors]) if vectors else np.zeros((len(Bm[0]), 0))
        return self.B[0].comm.tompi4py().allreduce(Bm @ V, op=MPI.SUM)

    def adjoint(self, y: np.ndarray, like):
        """B^T y as a distributed vector shaped like ``like``."""
        out = like.duplicate()
        out.set(0.0)
        for j, b in enumerate(self.B):
            if y[j]:
                out.axpy(float(y[j]), b)
        return out


class _RegionForms:
    """One scalar and one vector form over the ball's indicator, their polynomial weights
    set by constants (compiled once per panel)."""

    def __init__(self, model):
        from flexdyn.fem import compat

        mesh, f = model.V.mesh, model.forms
        self.model, self.compat = model, compat
        self.centre = compat.constant(mesh, np.zeros(3))
        self.r2 = compat.constant(mesh, 0.0)
        self.k0 = compat.constant(mesh, 0.0)
        self.k1 = compat.constant(mesh, np.zeros(3))
        self.K2 = compat.constant(mesh, np.zeros((3, 3)))
        self.e = compat.constant(mesh, np.zeros(3))
        X = f.X
        d = X - self.centre
        chi = ufl.conditional(ufl.le(ufl.dot(d, d), self.r2), 1.0, 0.0)
        poly = self.k0 + ufl.dot(self.k1, X) + ufl.dot(X, self.K2 * X)
        self.scalar = compat.compile_form(chi * poly * f.dx)
        self.vector = compat.compile_form(chi * poly * ufl.dot(self.e, f.v) * f.dx)

    def ball(self, point, radius) -> None:
        self.centre.value[:] = point
        self.r2.value = float(radius) ** 2

    def integral(self, k0=0.0, k1=(0, 0, 0), K2=np.zeros((3, 3))) -> float:
        self.k0.value, self.k1.value[:], self.K2.value[:] = k0, k1, K2
        return self.compat.assemble_scalar(self.scalar, self.model.comm)

    def functional(self, k0, k1, e):
        self.k0.value, self.k1.value[:], self.K2.value[:] = k0, k1, 0.0
        self.e.value[:] = e
        return self.compat.assemble_vector(self.vector, [])


def region(model, forms: _RegionForms, point, radius, where: str) -> Region:
    """The region of a point bonded within ``radius`` (InputError naming ``where`` when no
    body lies within it, or too little to carry a rotation)."""
    forms.ball(point, radius)
    e = np.eye(3)
    volume = forms.integral(1.0)
    if not volume > 0:
        raise InputError(where, f"no body within radius {radius:g} m of the point "
                         f"({', '.join(f'{x:g}' for x in point)}): enlarge `radius`")
    centroid = np.array([forms.integral(0.0, e[i]) for i in range(3)]) / volume
    S = np.array([[forms.integral(0.0, K2=0.5 * (np.outer(e[i], e[j]) + np.outer(e[j], e[i])))
                   for j in range(3)] for i in range(3)])
    G = S - volume * np.outer(centroid, centroid)
    size = max(np.sqrt(volume / max(np.linalg.eigvalsh(G).max(), 1e-300)), 1e-300)
    if np.linalg.eigvalsh(G).min() <= 1e-10 * np.linalg.eigvalsh(G).max() or size <= 0:
        raise InputError(where, f"the body within radius {radius:g} m holds too few "
                         "quadrature points to carry a rotation: enlarge `radius`")
    Ginv = np.linalg.inv(G)
    B = [forms.functional(1.0 / volume, np.zeros(3), e[i]) for i in range(3)]
    for i in range(3):            # H_ij = sum_k (int u_i r_k) Ginv_kj, r = X - Xc
        raw = [forms.functional(-centroid[k], e[k], e[i]) for k in range(3)]
        for j in range(3):
            b = raw[0].duplicate()
            b.set(0.0)
            for k in range(3):
                b.axpy(Ginv[k, j], raw[k])
            B.append(b)
    B0 = [b.copy() for b in B]
    for b in B0:
        forms.compat.zero_constrained(b, model.bcs)
    return Region(np.asarray(point, float), float(radius), volume, centroid, G, B, B0)


# --- point masses ---------------------------------------------------------------------------


@dataclass
class RigidBody:
    """A point mass on its region: points X_p, weights w_p and their W_p = dW(X_p)/dy."""

    mass: PointMass
    region: Region
    points: np.ndarray     # (p, 3)
    weights: np.ndarray    # (p,)
    Ws: np.ndarray         # (p, 3, 12)

    @classmethod
    def create(cls, mass: PointMass, reg: Region) -> "RigidBody":
        J = np.asarray(mass.inertia, float)
        S = 0.5 * np.trace(J) * np.eye(3) - J           # second moment about the point
        lam, vec = np.linalg.eigh(S)
        if np.all(np.abs(lam) <= 1e-14 * max(mass.mass, 1e-300)):
            pts, w = mass.at[None, :].astype(float), np.array([mass.mass])
        else:
            s = np.sqrt(3 * np.maximum(lam, 0.0) / mass.mass)
            pts = np.array([mass.at + sign * s[i] * vec[:, i] for i in range(3)
                            for sign in (1.0, -1.0)])
            w = np.full(6, mass.mass / 6)
        return cls(mass, reg, pts, w, np.array([reg.W(x) for x in pts]))

    def _sum(self, inner) -> np.ndarray:
        """sum_p w_p W_p^T inner(p) W_p for a (3, 3) ``inner``."""
        return np.einsum("p,pia,pij,pjb->ab", self.weights, self.Ws,
                         np.array([inner(i) for i in range(len(self.weights))]), self.Ws)

    def mass_matrix(self) -> np.ndarray:
        return self._sum(lambda p: np.eye(3))

    def acceleration_matrices(self, omega, alpha) -> tuple[np.ndarray, np.ndarray]:
        """(S, Gc): the rigid body's d(inertia)/dy (alpha x + omega x omega x) and
        d(inertia)/dy_t (2 omega x), (12, 12), at the motion (omega, alpha)."""
        Wo, Wa = cross_matrix(omega), cross_matrix(alpha)
        return self._sum(lambda p: Wa + Wo @ Wo), self._sum(lambda p: 2 * Wo)

    def rigid_acceleration(self, acc_origin, omega, alpha) -> np.ndarray:
        """(p, 3): a_O + alpha x X_p + omega x (omega x X_p) at the points."""
        return point_acceleration(acc_origin, omega, alpha, self.points)

    def rigid_load(self, acc_origin, omega, alpha) -> np.ndarray:
        """(12,): sum_p w_p W_p^T (a_O + alpha x X_p + omega x omega x X_p)."""
        a = self.rigid_acceleration(acc_origin, omega, alpha)
        return np.einsum("p,pia,pi->a", self.weights, self.Ws, a)

    def inertia_force(self, motion: dict, y, y_t, y_tt) -> np.ndarray:
        """(12,): the inertia work's coefficients at region coordinates y, y_t, y_tt."""
        S, Gc = self.acceleration_matrices(motion["omega"], motion["alpha"])
        return (self.rigid_load(**motion) + S @ y + Gc @ y_t + self.mass_matrix() @ y_tt)

    def clamp_load(self, motion: dict, y, y_t, y_tt) -> np.ndarray:
        """(6,) (F, M_O) the body puts on the panel's frame: -sum_p w_p (a_p, (X_p + u_p) x a_p)."""
        u = np.einsum("pij,j->pi", self.Ws, y)
        ut, utt = (np.einsum("pij,j->pi", self.Ws, z) for z in (y_t, y_tt))
        r = self.points + u
        a = point_acceleration(motion["acc_origin"], np.asarray(motion["omega"], float),
                               np.asarray(motion["alpha"], float), r, ut, utt)
        F = -self.weights @ a
        M = -self.weights @ np.cross(r, a)
        return np.concatenate([F, M])


def polarized(fn, index: int):
    """fn(unit motion) with the pair cases polarized, fn(e_k + e_l) - fn(e_k) - fn(e_l)."""
    out = fn(MotionScalars.unit(index))
    if index >= 6:
        k, l = PAIRS[index - 6]
        if k != l:
            e, z = np.eye(3), np.zeros(3)
            for w in (e[k], e[l]):
                out = out - fn({"acc_origin": z, "omega": w, "alpha": z})
    return out


# --- applied loads --------------------------------------------------------------------------


@dataclass
class UnitLoad:
    """One time function f(t) of an applied load times a fixed load: its vector F (the
    virtual work's coefficients), and what it puts on the frame at rest (``rigid``, 6) and
    per unit displacement (``arm``: a function giving (6, n) on a basis)."""

    name: str
    expr: object
    vector: object          # PETSc Vec, the clamped entries zero
    rigid: np.ndarray       # (6,)
    arm: object             # callable(vectors) -> (6, n)
    full: object = None     # PETSc Vec with the clamped entries (the clamp reaction's)


def _box_facets(model) -> object:
    """Mesh tags of a box's named faces (``BOX_FACE_TAGS``), located geometrically
    (DOLFINx 0.5: ``mesh.locate_entities_boundary``, ``mesh.meshtags``)."""
    from dolfinx import mesh as dmesh

    p, msh = model.panel, model.V.mesh
    tol = 1e-8 * max(p.length, p.width, p.thickness)
    tests = {"tip": lambda x: np.abs(x[0] - p.length) < tol,
             "top": lambda x: np.abs(x[2] - p.thickness / 2) < tol,
             "bottom": lambda x: np.abs(x[2] + p.thickness / 2) < tol,
             "side_neg": lambda x: np.abs(x[1] + p.width / 2) < tol,
             "side_pos": lambda x: np.abs(x[1] - p.width / 2) < tol}
    msh.topology.create_connectivity(2, 3)
    facets, tags = [], []
    for name, test in tests.items():
        found = dmesh.locate_entities_boundary(msh, 2, test)
        facets.append(found)
        tags.append(np.full(len(found), BOX_FACE_TAGS[name], dtype=np.int32))
    facets, tags = np.concatenate(facets), np.concatenate(tags)
    order = np.argsort(facets, kind="stable")
    facets, tags = facets[order], tags[order]
    keep = np.concatenate([[True], facets[1:] != facets[:-1]]) if len(facets) else facets
    return dmesh.meshtags(msh, 2, facets[keep].astype(np.int32), tags[keep])


def _face_measure(model, load: FaceLoad):
    """ds over the load's facet group: a box's face by name, a drawing's facet tags."""
    if load.tags is None:                  # the box's faces, located once per model
        if "_box_facets" not in model.__dict__:
            model.__dict__["_box_facets"] = _box_facets(model)
        data, ids = model.__dict__["_box_facets"], BOX_FACE_TAGS[load.on]
    else:
        data, ids = model.pmesh.facet_tags, tuple(int(t) for t in load.tags)
    return ufl.Measure("ds", domain=model.V.mesh, subdomain_data=data)(ids)


def _face_unit_loads(model, load: FaceLoad) -> list[UnitLoad]:
    """A traction's three components (or a pressure) on its facet group as UnitLoads."""
    from flexdyn.fem import compat
    f, ds = model.forms, _face_measure(model, load)
    X = f.X
    if load.pressure is not None:
        directions = [(load.name, load.pressure, -ufl.FacetNormal(model.V.mesh))]
    else:
        directions = [(f"{load.name}.{k + 1}", fx, ufl.as_vector(np.eye(3)[k].tolist()))
                      for k, fx in enumerate(load.traction) if not is_zero(fx)]
    area = compat.assemble_scalar(compat.compile_form(1.0 * ds), model.comm)
    if not area > 0:
        raise InputError(load.where, f"the facet group {load.on!r} has no faces on this mesh")
    out = []
    for name, fx, t in directions:
        full = compat.assemble_vector(compat.compile_form(ufl.dot(t, f.v) * ds), [])
        vec = full.copy()
        compat.zero_constrained(vec, model.bcs)
        w = f.weights
        rigid = []
        arm_form = compat.compile_form(ufl.dot(t, ufl.cross(w.moment, f.v)) * ds)
        rigid_form = compat.compile_form(ufl.dot(t, w.force + ufl.cross(w.moment, X)) * ds)
        arms = []
        for j in range(6):
            w.select(j)
            rigid.append(compat.assemble_scalar(rigid_form, model.comm))
            arms.append(compat.assemble_vector(arm_form, model.bcs))
        w.force.value[:] = w.moment.value[:] = 0.0
        out.append(UnitLoad(name, fx, vec, np.array(rigid),
                            lambda vecs, arms=arms: np.array([project_vector(a, vecs, model.comm)
                                                              for a in arms]), full))
    return out


def _point_unit_loads(model, load: PointLoad, reg: Region) -> list[UnitLoad]:
    """A point force's components, spread by its region: F = B^T W(X_k)^T e_k."""
    like = reg.B[0]
    Wk = reg.W(load.at)
    out = []
    for k, fx in enumerate(load.force):
        if is_zero(fx):
            continue
        e = np.eye(3)[k]
        rigid = np.concatenate([e, np.cross(load.at, e)])
        # M = (X_k + u_k) x e: the arm's part -[e]x W_k B V
        arm = (lambda vecs, e=e: np.vstack([np.zeros((3, len(vecs))),
                                            -cross_matrix(e) @ Wk @ reg.project(vecs)]))
        full = reg.adjoint(Wk.T @ e, like)
        vec = full.copy()
        from flexdyn.fem import compat
        compat.zero_constrained(vec, model.bcs)
        out.append(UnitLoad(f"{load.name}.{k + 1}", fx, vec, rigid, arm, full))
    return out


def project_vector(b, vectors: list, comm) -> np.ndarray:
    """V^T b for distributed vectors."""
    from mpi4py import MPI

    return comm.allreduce(np.array([v.array @ b.array for v in vectors]), op=MPI.SUM)


# --- everything a panel carries ---------------------------------------------------------------


@dataclass
class Attachments:
    """A panel's rigid bodies and unit applied loads on its mesh."""

    bodies: list = field(default_factory=list)
    loads: list = field(default_factory=list)

    def __bool__(self) -> bool:
        return bool(self.bodies or self.loads)

    @property
    def names(self) -> tuple:
        return tuple(u.name for u in self.loads)

    def load_functions(self, t: np.ndarray) -> np.ndarray:
        """(nt, L): f_l(t) of every unit load."""
        t = np.atleast_1d(np.asarray(t, float))
        return np.column_stack([u.expr.value(t) for u in self.loads]) if self.loads else \
            np.zeros((len(t), 0))

    # modal projections (section 4 operators of the bodies, on a basis V) ---------------------

    def projected(self, vectors: list) -> list:
        """(body, B V) per rigid body."""
        return [(b, b.region.project(vectors)) for b in self.bodies]

    def add_to_mass(self, M, constrained: bool = True) -> None:
        """M += sum_k B_k^T M_k B_k (the bodies' mass, rank 12 each); ``constrained``: M has
        the clamped rows and columns taken out (else every dof's)."""
        for b in self.bodies:
            add_low_rank(M, b.region.B0 if constrained else b.region.B, b.mass_matrix())


def build(model) -> Attachments:
    """The panel's point masses and applied loads on its model's mesh (InputError naming the
    scene key when a point has no body within its radius or lies outside the body)."""
    from flexdyn.fem import compat

    panel = model.panel
    if not (panel.masses or panel.applied):
        return Attachments()
    forms = _RegionForms(model)
    bodies = [RigidBody.create(m, region(model, forms, m.at, m.radius, f"{m.where}.radius"))
              for m in panel.masses.values()]
    loads = []
    for load in panel.applied.values():
        if isinstance(load, PointLoad):
            from mpi4py import MPI

            inside = compat.locate_points(model.V.mesh, np.array([load.at], float))[0] >= 0
            if not model.comm.allreduce(bool(inside), op=MPI.LOR):
                raise InputError(f"{load.where}.at", "the point lies outside the body")
            reg = region(model, forms, load.at, load.radius, f"{load.where}.radius")
            loads += _point_unit_loads(model, load, reg)
        else:
            loads += _face_unit_loads(model, load)
    return Attachments(bodies, loads)


def add_low_rank(A, vectors: list, C: np.ndarray, scale: float = 1.0) -> None:
    """A += scale sum_ij C_ij b_i b_j^T for distributed vectors b (few nonzero entries): the
    dense block over their support, added to the rows this process owns."""
    from petsc4py import PETSc

    comm = vectors[0].comm.tompi4py()
    Bm = np.array([b.array for b in vectors])                 # (k, owned)
    local = np.nonzero(np.any(Bm != 0, axis=0))[0]
    start = vectors[0].getOwnershipRange()[0]
    rows = comm.allgather((local + start, Bm[:, local]))
    cols = np.concatenate([r for r, _ in rows]).astype(PETSc.IntType)
    Bc = np.hstack([v for _, v in rows])                       # (k, support)
    if not len(cols):
        return
    block = np.ascontiguousarray(scale * (Bm[:, local].T @ C @ Bc))                  # (owned support, support)
    _make_room(A, local, cols)
    if len(local):
        A.setValues((local + start).astype(PETSc.IntType), cols, block, addv=PETSc.InsertMode.ADD)
    A.assemble()


def _make_room(A, local: np.ndarray, cols: np.ndarray) -> None:
    """Preallocate the assembled AIJ matrix A anew for its pattern and the block of its
    owned rows ``local`` (from its first row) by global ``cols``, keeping its values, unless
    the block is in the pattern already (collective). PETSc would otherwise reallocate A
    at each row of the block it inserts: minutes for a region of a thousand dofs. The
    pattern is read row by row (the block's rows only: a Jacobian assembled again keeps its
    pattern, so this is all the check costs then), the whole matrix only to grow it."""
    start = A.getOwnershipRange()[0]
    missing = any(not np.isin(cols, A.getRow(int(start + i))[0], assume_unique=True).all()
                  for i in local)
    if not A.getComm().tompi4py().allreduce(missing, op=_mpi_lor()):
        return
    indptr, indices, values = A.getValuesCSR()
    rows = np.split(indices, indptr[1:-1])
    vals = np.split(values, indptr[1:-1])
    for i in local:
        merged = np.union1d(rows[i], cols)
        v = np.zeros(len(merged), dtype=values.dtype)
        v[np.searchsorted(merged, rows[i])] = vals[i]
        rows[i], vals[i] = merged, v
    counts = np.array([len(r) for r in rows], dtype=indptr.dtype)
    A.setPreallocationCSR((np.concatenate([[0], np.cumsum(counts)]).astype(indptr.dtype),
                           np.concatenate(rows).astype(indices.dtype),
                           np.concatenate(vals)))


def _mpi_lor():
    from mpi4py import MPI

    return MPI.LOR


# --- the full model ---------------------------------------------------------------------------


def motion_of(constants) -> dict:
    """The current values of ``forms.MotionConstants`` as a motion dict."""
    return {"acc_origin": np.array(constants.acc_origin.value, float),
            "omega": np.array(constants.omega.value, float),
            "alpha": np.array(constants.alpha.value, float)}


class FullTerms:
    """The attachments' share of the full model's residual and Jacobian (module docstring):
    R += sum_k B_k^T [inertia_k(y_u, y_v, y_a) + alpha_R M_k y_v] - sum_l f_l(t) F_l and
    J += sum_k B_k^T [S_k + c_v (G_k + alpha_R M_k) + c_a M_k] B_k, alpha_R the
    mass-proportional Rayleigh coefficient (the masses are part of M)."""

    def __init__(self, att: Attachments, bcs, rayleigh_alpha: float = 0.0):
        self.att, self.bcs, self.alpha = att, bcs, float(rayleigh_alpha)
        self.masses = [b.mass_matrix() for b in att.bodies]

    def __bool__(self) -> bool:
        return bool(self.att)

    def add_residual(self, R, motion: dict, u, v, a, f: np.ndarray,
                     constrained: bool = True) -> None:
        """u, v, a: owned dof arrays; f: the unit loads' f_l at this time; ``constrained``:
        R's clamped entries are zero (the Newton residual), else every dof's (the clamp
        reaction's r0: the loads at clamped nodes count in it)."""
        for body, Mk in zip(self.att.bodies, self.masses):
            reg = body.region
            yu, yv, ya = (reg.values_of(x) for x in (u, v, a))
            y = body.inertia_force(motion, yu, yv, ya) + self.alpha * (Mk @ yv)
            R.axpy(1.0, reg.adjoint(y, R))
        for fl, unit in zip(f, self.att.loads):
            if fl:
                R.axpy(-float(fl), unit.full)
        if constrained:
            from flexdyn.fem import compat
            compat.zero_constrained(R, self.bcs)

    def block(self, body, Mk, motion: dict, cv: float, ca: float) -> np.ndarray:
        """A mass's Jacobian in its region coordinates, S + cv (G + alpha M) + ca M, for
        rates that change by cv, ca per unit displacement."""
        S, Gc = body.acceleration_matrices(motion["omega"], motion["alpha"])
        return S + cv * (Gc + self.alpha * Mk) + ca * Mk

    def add_jacobian(self, J, motion: dict, cv: float, ca: float) -> None:
        for body, Mk in zip(self.att.bodies, self.masses):
            add_low_rank(J, body.region.B0, self.block(body, Mk, motion, cv, ca))

    def add_mass(self, M, constrained: bool = True) -> None:
        self.att.add_to_mass(M, constrained)
