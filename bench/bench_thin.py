"""Experiment: modes of very thin strips (t/L = 1e-4, 1e-5) in double precision.

The strip of demos/extreme/thin_panel.toml (1 m x 20 mm, nu = 0, 20 x 1 x 1 Q2), elements
solid and sri, grading 1 and 5; omega_1..4 against Euler-Bernoulli and the estimated
round-off eps |phi|^T |K| |phi| / lambda of each. Measured (2026-12):

- nodal unknowns, MUMPS LDL^T: omega_1 -177 %, -44 %, +98 % at 1e-4; at 1e-5 MUMPS
  fails (INFOG -9) or x250. MUMPS scaling/iterative refinement (ICNTL 8 = 77,
  ICNTL 10 = 5) and a shift at 0.9 omega_1^2 change nothing: the error is in the
  assembled K (eps E A / t in the thickness-stretch entries), not in the solve.
- T^T K T of the assembled K (Legendre coefficients through the thickness, MatPtAP):
  still -22 % .. +49 % at 1e-4, x50 .. x250 at 1e-5, for the same reason.
- K split in K_r (no E33) + K_33, T^T K_r T + Z T^T K_33 T Z (Z: zero the mean-w rows;
  flexdyn/fem/thickness.py): sri within 0.003 / 0.003 / 0.023 / 0.084 % at 1e-4 and
  0.13 % / 0.004 % / 0.02 / 0.08 % at 1e-5; solid +0.05 / +0.34 / +0.81 / +1.5 % at both
  (its shear locking, not round-off). Scaling the coefficients by (t/2)^k: no gain.

Run: .venv/bin/python bench/bench_thin.py [thickness ...]
"""

import dataclasses
import math
import sys
import time

import numpy as np
import ufl
from petsc4py import PETSc
from slepc4py import SLEPc

from flexdyn.fem import compat
from flexdyn.fem.forms import stress_work
from flexdyn.fem.modes import build_panel_model
from flexdyn.input.scene import load_scene

BL2 = np.array([3.5160, 22.0345, 61.6972, 120.902])


def eb(panel):
    E, rho = panel.material.E, panel.material.rho
    return BL2 * math.sqrt(E * panel.thickness ** 2 / (12 * rho * panel.length ** 4))


def column_transform(model, scale=False):
    """Serial T: nodal values in each through-thickness column -> Legendre coefficients."""
    V = model.V
    x = V.tabulate_dof_coordinates()
    n = V.dofmap.index_map.size_local
    x = x[:n]
    t = model.panel.thickness
    key = np.round(x[:, :2] / 1e-9).astype(np.int64)
    _, col = np.unique(key, axis=0, return_inverse=True)
    fixed = model.M.getDiagonal().array.reshape(-1, 3)[:, 0] == 0.0
    rows, cols, vals = [], [], []
    mean_w = []
    for c in range(col.max() + 1):
        nodes = np.flatnonzero(col == c)
        nodes = nodes[np.argsort(x[nodes, 2])]
        if fixed[nodes].all():
            for i in nodes:
                for k in range(3):
                    rows.append(3 * i + k); cols.append(3 * i + k); vals.append(1.0)
            continue
        zeta = 2 * x[nodes, 2] / t
        Vd = np.polynomial.legendre.legvander(zeta, len(nodes) - 1)
        if scale:
            Vd = Vd * (t / 2) ** np.arange(len(nodes))
        for a, i in enumerate(nodes):
            for b, j in enumerate(nodes):
                for k in range(3):
                    rows.append(3 * i + k); cols.append(3 * j + k); vals.append(Vd[a, b])
        mean_w.append(3 * nodes[0] + 2)
    import scipy.sparse as sp
    S = sp.csr_matrix((vals, (rows, cols)), shape=(3 * n, 3 * n))
    T = PETSc.Mat().createAIJ(size=S.shape, csr=(S.indptr, S.indices, S.data))
    T.assemble()
    return T, np.array(mean_w, dtype=np.int32)


def split_stiffness(model):
    """K_r: the elastic stiffness without any thickness-stretch strain E33."""
    f = model.forms
    eps = lambda w: ufl.sym(ufl.grad(w))
    strip = lambda e: e - e[2, 2] * ufl.as_matrix([[0, 0, 0], [0, 0, 0], [0, 0, 1]])
    form = stress_work(strip(eps(f.du)), strip(eps(f.v)), f.material, f.quad)
    return compat.assemble_matrix(compat.compile_form(form), model.bcs, diagonal=0.0)


def abs_matrix(A):
    """|A| entrywise (local rows, global columns)."""
    ai, aj, av = A.getValuesCSR()
    B = PETSc.Mat().createAIJ(size=A.getSizes(), csr=(ai, aj, np.abs(av)), comm=A.comm)
    B.assemble()
    return B


def eigs(K, M, n=4, opts=None, shift=0.0):
    eps = SLEPc.EPS().create()
    eps.setOperators(K, M)
    eps.setProblemType(SLEPc.EPS.ProblemType.GHEP)
    eps.setDimensions(nev=n, ncv=max(2 * n + 1, n + 15))
    eps.setTolerances(1e-13, 500)
    eps.setWhichEigenpairs(SLEPc.EPS.Which.TARGET_MAGNITUDE)
    eps.setTarget(shift)
    st = eps.getST()
    st.setType(SLEPc.ST.Type.SINVERT)
    st.setShift(shift)
    ksp = st.getKSP()
    ksp.setType("preonly")
    ksp.getPC().setType("cholesky")
    ksp.getPC().setFactorSolverType("mumps")
    o = PETSc.Options()
    for k, v in (opts or {}).items():
        o.setValue(k, v)
    ksp.setFromOptions()
    try:
        eps.solve()
    except PETSc.Error as exc:
        return f"PETSc error {exc.ierr}"
    for k in (opts or {}):
        o.delValue(k)
    lam, res = [], []
    absK = abs_matrix(K)
    for i in range(eps.getConverged()):
        v = K.createVecRight()
        eps.getEigenpair(i, v)
        Kv, Mv = K.createVecLeft(), K.createVecLeft()
        K.mult(v, Kv); M.mult(v, Mv)
        q = v.dot(Kv) / v.dot(Mv)
        s = Kv.norm(); Kv.axpy(-q, Mv)
        v.abs(); absK.mult(v, Kv)
        lam.append(q); res.append(np.finfo(float).eps * v.dot(Kv) / abs(q * v.dot(Mv)))
    o = np.argsort(lam)[:n]
    return np.sqrt(np.abs(np.array(lam)[o])) * np.sign(np.array(lam)[o]), np.array(res)[o]


def report(name, result, ref):
    if isinstance(result, str):
        print(f"  {name:38s} failed: {result}", flush=True)
        return
    w, res = result
    err = (w[:len(ref)] / ref[:len(w)] - 1) * 100
    print(f"  {name:38s} " + " ".join(f"{e:+8.3f}%" for e in err)
          + "  eps*kappa " + " ".join(f"{r:.1e}" for r in res), flush=True)


def main():
    scene = load_scene("demos/extreme/thin_panel.toml")
    base = scene.panels["strip"]
    for t in [float(a) for a in sys.argv[1:]] or [1e-4, 1e-5]:
        for element, grading in (("solid", 1.0), ("sri", 1.0), ("sri", 5.0)):
            mesh = dataclasses.replace(base.mesh, element=element, grading=grading)
            panel = dataclasses.replace(base, thickness=t, mesh=mesh)
            ref = eb(panel)
            print(f"t/L = {t:g}  element {element} grading {grading}  EB omega {ref}", flush=True)
            model = build_panel_model(panel)
            K, M = model.K, model.M
            report("nodal, mumps default", eigs(K, M), ref)
            report("nodal, ICNTL(8)=77 ICNTL(10)=5", eigs(K, M, opts={
                "mat_mumps_icntl_8": "77", "mat_mumps_icntl_10": "5"}), ref)
            report("nodal, shift 0.9 omega1^2", eigs(K, M, shift=0.9 * ref[0] ** 2), ref)
            T, mean_w = column_transform(model)
            Kt, Mt = K.ptap(T), M.ptap(T)
            report("T^T K T (PtAP of assembled K)", eigs(Kt, Mt), ref)
            Kr = split_stiffness(model)
            K33 = K.copy(); K33.axpy(-1.0, Kr)
            K33t = K33.ptap(T)
            K33t.zeroRowsColumns(mean_w, diag=0.0)
            Krt = Kr.ptap(T)
            Kc = Krt.copy(); Kc.axpy(1.0, K33t)
            report("split: T^T K_r T + Z(T^T K_33 T)", eigs(Kc, Mt), ref)
            Ts, mean_ws = column_transform(model, scale=True)
            K33s = K33.ptap(Ts); K33s.zeroRowsColumns(mean_ws, diag=0.0)
            Kcs = Kr.ptap(Ts); Kcs.axpy(1.0, K33s)
            report("split, scaled (t/2)^k", eigs(Kcs, M.ptap(Ts)), ref)


if __name__ == "__main__":
    main()
