"""nl's internal-force tensors B and C (FORMULATION.md section 5) from the quadrature of the
basis' strains (``nl_basis.internal_force_tensors``) against direct assemblies of the UFL
derivatives d2f, d3f of ``forms.internal_work``, written here as the independent reference:

    B_ijk = 1/2 V_i . d2f[V_j, V_k],   C_ijkl = 1/6 V_i . d3f[V_j, V_k, V_l].

Coarse panels with curved (second-order) geometry, so |det J| varies over each cell, and
random vectors; also runs under ``mpirun -n 2 python -m pytest``."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import DEMOS

PLATE2 = DEMOS / "paper_two_plates" / "plate2.toml"
M = 5                                                   # basis vectors
PAIRS = [(0, 0), (1, 3), (4, 2), (3, 3)]
TRIPLES = [(0, 0, 0), (1, 2, 3), (4, 1, 1), (2, 4, 0), (3, 3, 2)]
MESHES = {
    "sri Q3": {"order": 3},
    "sri Q2 graded": {"order": 2, "grading": 3},
    "solid Q2": {"order": 2, "element": "solid", "grading": 1},
}


def curved_model(**mesh):
    """Plate 2 on 3 x 2 elements (geometry order 2) with its nodes moved by a smooth
    field that curves the cells (K and M are not reassembled: only the forms matter)."""
    from flexdyn.fem.modes import build_panel_model
    from flexdyn.input.scene import load_scene

    keys = {"nx": 3, "ny": 2, **mesh}
    scene = load_scene(PLATE2, {f"panels.plate2.mesh.{k}": v for k, v in keys.items()})
    model = build_panel_model(scene.panels["plate2"], solver="direct")
    x = model.V.mesh.geometry.x
    x[:, 2] += 0.05 * np.sin(2.0 * x[:, 0]) * np.cos(3.0 * x[:, 1])
    x[:, 0] += 0.05 * x[:, 1] ** 2
    x[:, 1] += 0.3 * x[:, 2]                            # sheared through the thickness
    return model


def random_vectors(model, m: int, seed: int = 0) -> list:
    """m random dof vectors, zero on the clamp, the same on any number of processes."""
    from flexdyn.fem import compat

    rng = np.random.default_rng(seed)
    size = compat.global_size(model.V)
    out = []
    for _ in range(m):
        v = model.K.createVecRight()
        start, end = v.getOwnershipRange()
        v.array[:] = rng.standard_normal(size)[start:end]
        compat.zero_constrained(v, model.bcs)
        out.append(v)
    return out


class Reference:
    """V^T d2f[a, b] and V^T d3f[a, b, c] by assembling the UFL derivatives of the internal
    work at u = 0 in the directions a, b, c."""

    def __init__(self, model, vectors):
        import ufl

        from flexdyn.fem import compat, forms

        f = model.forms
        self.model, self.vectors = model, vectors
        self.dirs = [compat.function(model.V) for _ in range(3)]
        work = forms.internal_work(f.material, f.u0, f.v, f.quad)
        d2 = ufl.derivative(ufl.derivative(work, f.u0, self.dirs[0]), f.u0, self.dirs[1])
        self.forms = {2: compat.compile_form(d2),
                      3: compat.compile_form(ufl.derivative(d2, f.u0, self.dirs[2]))}

    def project(self, *directions: int) -> np.ndarray:
        """(m,): V_i . d^n f[V_j, V_k(, V_l)] for the given basis indices."""
        from mpi4py import MPI

        from flexdyn.fem import compat

        for slot, j in enumerate(directions):
            self.vectors[j].copy(compat.petsc_vec(self.dirs[slot]))
            compat.scatter_forward(self.dirs[slot])
        b = compat.assemble_vector(self.forms[len(directions)], self.model.bcs).array
        local = np.array([v.array @ b for v in self.vectors])
        return self.model.comm.allreduce(local, op=MPI.SUM)


@pytest.fixture(scope="module", params=list(MESHES), ids=list(MESHES))
def case(request):
    from flexdyn.models.nl_basis import internal_force_tensors

    model = curved_model(**MESHES[request.param])
    vectors = random_vectors(model, M)
    B, C = internal_force_tensors(model, vectors)
    return Reference(model, vectors), B, C


def test_quadratic_tensor_matches_assembled_second_derivative(case):
    ref, B, _ = case
    for j, k in PAIRS:
        np.testing.assert_allclose(B[:, j, k], 0.5 * ref.project(j, k), rtol=0,
                                   atol=1e-10 * np.abs(B).max())


def test_cubic_tensor_matches_assembled_third_derivative(case):
    ref, _, C = case
    for j, k, l in TRIPLES:
        np.testing.assert_allclose(C[:, j, k, l], ref.project(j, k, l) / 6.0, rtol=0,
                                   atol=1e-10 * np.abs(C).max())


def test_tensors_are_fully_symmetric(case):
    import itertools

    _, B, C = case
    for T in (B, C):
        for p in itertools.permutations(range(T.ndim)):
            np.testing.assert_allclose(np.transpose(T, p), T, rtol=0,
                                       atol=1e-14 * np.abs(T).max())


def test_chunking_does_not_change_the_products(case):
    """One cell per chunk gives the same strain products as the default chunks."""
    from flexdyn.models.nl_basis import strain_products

    ref, _, _ = case
    whole = strain_products(ref.model, ref.vectors)
    small = strain_products(ref.model, ref.vectors, budget=1.0)
    for a, b in zip(whole[:2], small[:2]):
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-12 * np.abs(a).max())
