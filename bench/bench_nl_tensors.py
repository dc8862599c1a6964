"""Benchmark of nl's offline tensors B and C (FORMULATION.md section 5, issue 17 item 5):
``nl_basis.internal_force_tensors`` (quadrature of the basis' strains, one BLAS product over
the pairs) against the per-pair / per-triple finite-element assembly of d2f and d3f it
replaced (``assembled_tensors`` below, m(m+1)(m+2)/6 vector assemblies), on the same basis.

Cases: the paper demo's two plates (demos/paper_two_plates/scene.toml, 8 x 4 Q3 ``sri``,
20 modes and the demo's NL_MODAL_DERIVATIVES = 20) and plate 2 on a finer mesh (plate2.toml
at 20 x 12 Q2). For each: m, both wall times and their ratio, the flops of the new path's
products, and the largest difference of the tensors relative to each tensor's largest entry.

Run: ``python3 bench/bench_nl_tensors.py [--skip-old]`` (--skip-old: the new path only;
the old one takes minutes on the finer mesh). Also under ``mpirun -n N``.
"""

from __future__ import annotations

import itertools
import sys
import time
from pathlib import Path

import numpy as np

DEMO = Path(__file__).resolve().parent.parent / "demos" / "paper_two_plates"
MODAL_DERIVATIVES = 20           # run_demo.NL_MODAL_DERIVATIVES
CASES = [
    ("demo plate1 8x4 Q3 sri", DEMO / "scene.toml", "plate1", {}),
    ("demo plate2 8x4 Q3 sri", DEMO / "scene.toml", "plate2", {}),
    ("plate2 20x12 Q2 sri", DEMO / "plate2.toml", "plate2",
     {"panels.plate2.mesh.nx": 20, "panels.plate2.mesh.ny": 12, "panels.plate2.mesh.order": 2}),
]


def basis_vectors(path: Path, name: str, overrides: dict):
    """The model and the nl basis of ``build_basis`` (modes, static corrections, modal
    derivatives, M-orthonormalized) of one panel of a scene."""
    from flexdyn.models import nl_basis as nlbasis
    from flexdyn.fem.modes import build_panel_model, solve_modes
    from flexdyn.kinematics.motion import active_scalars
    from flexdyn.input.scene import load_scene

    scene = load_scene(path, overrides=overrides)
    panel = scene.panels[name]
    model = build_panel_model(panel)
    options = nlbasis.BasisOptions(modal_derivatives=MODAL_DERIVATIVES)
    cases = active_scalars(scene, panel, scene.t_end)
    modes, candidates, _ = nlbasis.enrichment_vectors(model, solve_modes(model, panel.n_modes),
                                                      cases, options)
    enrich, _, _ = nlbasis.orthonormalize(model, modes, candidates, options.drop_tolerance)
    return model, list(modes.vectors) + enrich


def assembled_tensors(model, vectors: list) -> tuple[np.ndarray, np.ndarray]:
    """The replaced path: B_ijk = 1/2 V_i . d2f[V_j, V_k] and C_ijkl = 1/6 V_i . d3f[V_j, V_k,
    V_l], one assembly of the UFL derivatives per unordered pair and triple."""
    import ufl
    from mpi4py import MPI

    from flexdyn.fem import compat, forms

    f, m = model.forms, len(vectors)
    dirs = [compat.function(model.V) for _ in range(3)]
    work = forms.internal_work(f.material, f.u0, f.v, f.quad)
    d2 = ufl.derivative(ufl.derivative(work, f.u0, dirs[0]), f.u0, dirs[1])
    d2f, d3f = compat.compile_form(d2), compat.compile_form(ufl.derivative(d2, f.u0, dirs[2]))
    phi = np.column_stack([v.array for v in vectors])

    def project(form, *idx):
        for slot, j in enumerate(idx):
            vectors[j].copy(compat.petsc_vec(dirs[slot]))
            compat.scatter_forward(dirs[slot])
        return phi.T @ compat.assemble_vector(form, model.bcs).array

    B, C = np.zeros((m, m, m)), np.zeros((m, m, m, m))
    for idx in itertools.combinations_with_replacement(range(m), 2):
        col = model.comm.allreduce(project(d2f, *idx), op=MPI.SUM) / 2.0
        for p in set(itertools.permutations(idx)):
            B[(slice(None),) + p] = col
    for idx in itertools.combinations_with_replacement(range(m), 3):
        col = model.comm.allreduce(project(d3f, *idx), op=MPI.SUM) / 6.0
        for p in set(itertools.permutations(idx)):
            C[(slice(None),) + p] = col
    return B, C


def product_flops(model, m: int) -> float:
    """Multiply-adds of the new path's products L H^T and H H^T (syrk: half of it)."""
    from flexdyn.models import nl_basis as nlbasis

    mesh = model.V.mesh
    cells = mesh.comm.allreduce(mesh.topology.index_map(3).size_local)
    import basix
    columns = sum(len(comps) * len(basix.make_quadrature(basix.CellType.hexahedron, d)[1])
                  for d, comps in nlbasis._strain_rules(model.forms.quad)) * cells
    pairs = m * (m + 1) // 2
    return 2.0 * columns * (m * pairs + pairs * pairs / 2.0)


def timed(fn, *args):
    t0 = time.perf_counter()
    out = fn(*args)
    return out, time.perf_counter() - t0


def main(skip_old: bool) -> None:
    from flexdyn.fem.mesh import mesh_text
    from flexdyn.models.nl_basis import internal_force_tensors

    for label, path, name, overrides in CASES:
        model, vectors = basis_vectors(path, name, overrides)
        m = len(vectors)
        internal_force_tensors(model, vectors[:2])          # JIT of the expressions
        (B, C), t_new = timed(internal_force_tensors, model, vectors)
        flops = product_flops(model, m)
        line = (f"{label:24s} ({mesh_text(model.panel.mesh)}, {model.n_dofs} dofs) m = {m}: "
                f"new {t_new:6.2f} s ({flops / 1e9:.1f} GFlop in the products)")
        if not skip_old:
            (B0, C0), t_old = timed(assembled_tensors, model, vectors)
            dB = np.abs(B - B0).max() / np.abs(B0).max()
            dC = np.abs(C - C0).max() / np.abs(C0).max()
            line += (f", old {t_old:7.2f} s, ratio {t_old / t_new:5.1f}x; "
                     f"max |new - old| / max |old|: B {dB:.1e}, C {dC:.1e}")
        if model.comm.rank == 0:
            print(line, flush=True)


if __name__ == "__main__":
    main("--skip-old" in sys.argv)
