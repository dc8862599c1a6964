"""nl's inertia terms of second order in q (``kinematics.pair_inertia``: the mode-pair inertia
tensor P_ij^{ab} = int rho V_i^a V_j^b of ``nl_basis.pair_inertia``) against the finite-element
model on the same displacement field u = V q, V the nl basis rebuilt on the mesh:

- the clamp loads (``loads.clamp_loads``) of a bent (a tenth of the length), moving and
  deforming beam with a point mass and mass-proportional damping against the full model's
  UFL clamp-load functional (``forms.clamp_load``) evaluated on u = V q, u_t = V q', u_tt =
  V q'' (the damping force as a body force, like u_tt) plus the point mass's own load
  (``fem.attachments.RigidBody.clamp_load``): to round-off, where the loads linear in q
  (kg's) are off by 1e-2 of the moment;
- the angular momentum and kinetic energy (``momentum.panel_momentum``, ``panel_energy``)
  against int rho (X + u) x v dV and 1/2 int rho |v|^2 dV in UFL, with
  v = v_O + omega x (X + u) + u_t;
- P's contractions against the UFL inertia operators of section 4 (mass, Coriolis,
  alpha coupling, spin softening) on the basis;
- the clamp loads' Jacobians (``loads.clamp_load_gradients``, the coupled models' Newton)
  against central differences (exact for the quadratic loads).
Coarse beam (10 quadratic elements), a few seconds."""

from __future__ import annotations

import dataclasses
import textwrap

import numpy as np
import pytest

from conftest import write_scene
from flexdyn.input.scene import load_scene
from flexdyn.kinematics import loads, pair_inertia
from flexdyn.kinematics.motion import MotionScalars

L = 1.0
BEAM = textwrap.dedent(f"""\
    name = "bent"
    t_end = 1.0
    [materials.al]
    E = 7e10
    nu = 0.3
    rho = 2700.0
    [frames.hub]
    [panels.beam]
    frame = "hub"
    length = {L}
    width = 0.04
    thickness = 0.02
    material = "al"
    mesh = {{nx = 10, ny = 1, layers = 1, order = 2}}
    monitors = {{tip = [{L}, 0.0, 0.0]}}
    n_modes = 4
    damping = {{alpha = 0.7}}
    [panels.beam.masses.tip]
    at = [{L}, 0, 0]
    mass = 0.6
    radius = 0.12
    inertia = [[2e-4, 0, 0], [0, 3e-4, 0], [0, 0, 1e-4]]
    """)
CASES = ("a1", "a2", "a3", "alpha1", "alpha2", "alpha3", "w11", "w22", "w33")
A_O, OMEGA, ALPHA = (np.array([0.3, -0.8, 1.1]), np.array([0.9, -1.3, 2.2]),
                     np.array([0.7, 0.4, -1.6]))
V_O = np.array([0.5, 0.2, -0.4])


@pytest.fixture(scope="module")
def bent(tmp_path_factory):
    """The panel, its FE model, the nl basis, its vectors rebuilt, and a bent state."""
    from flexdyn.fem.modes import build_panel_model, project_stiffness, solve_modes
    from flexdyn.models.nl_basis import BasisOptions, build_basis
    from flexdyn.models.fields import enriched_vectors

    path = write_scene(tmp_path_factory.mktemp("bent"), BEAM)
    panel = load_scene(path).panels["beam"]
    model = build_panel_model(panel, solver="direct")
    options = BasisOptions(modal_derivatives=6)
    basis = build_basis(model, solve_modes(model, panel.n_modes), CASES, options)
    vectors, _ = enriched_vectors(model, {"options": dataclasses.asdict(options),
                                          "n_modes": panel.n_modes, "load_cases": CASES})
    np.testing.assert_allclose(project_stiffness(model, vectors), basis.stiffness,
                               rtol=1e-9, atol=1e-9 * np.abs(basis.stiffness).max())
    rng = np.random.default_rng(3)
    m = basis.m
    q = rng.uniform(0.5, 1.0, m) / basis.mode_peak
    q *= 0.1 * L / np.linalg.norm(basis.monitor_modes["tip"] @ q)   # the tip by L / 10
    state = (q, 2.0 * q * rng.standard_normal(m), 8.0 * q * rng.standard_normal(m))
    return panel, model, basis, vectors, state


def field(model, vectors, q):
    """The Function u = V q."""
    from flexdyn.fem import compat
    from flexdyn.models.nl_basis import _ghosted

    u = compat.function(model.V)
    u.x.array[:] = sum(c * _ghosted(model, v) for v, c in zip(vectors, q))
    return u


def body_terms(model, vectors):
    """(body, B V) of every point mass on the basis."""
    return model.attachments.projected(vectors)


def reference_loads(model, vectors, state, alpha_R):
    """(F, M_O) from the UFL functional on u = V q (+ the point mass's load)."""
    from flexdyn.fem import compat, forms

    q, qd, qdd = state
    f = model.forms
    u, ut, utt = (field(model, vectors, x) for x in (q, qd, qdd + alpha_R * qd))
    form = compat.compile_form(forms.clamp_load(f.material, f.X, u, ut, utt, f.motion,
                                                f.weights, f.dx))
    f.motion.set(acc_origin=A_O, omega=OMEGA, alpha=ALPHA)
    y = np.empty(6)
    for j in range(6):
        f.weights.select(j)
        y[j] = compat.assemble_scalar(form, model.comm)
    f.weights.force.value[:] = f.weights.moment.value[:] = 0.0
    f.motion.set()
    motion = {"acc_origin": A_O, "omega": OMEGA, "alpha": ALPHA}
    for body, BV in body_terms(model, vectors):
        y += body.clamp_load(motion, BV @ q, BV @ qd, BV @ (qdd + alpha_R * qd))
    return y


def reduced_loads(basis, panel, state) -> np.ndarray:
    s = MotionScalars.of(A_O, ALPHA, OMEGA)
    return loads.clamp_loads(basis, panel, OMEGA[None], s, *(x[None] for x in state))[0]


def test_clamp_loads_equal_the_functional_on_the_field(bent):
    panel, model, basis, vectors, state = bent
    assert panel.rotation is None or np.allclose(panel.rotation, np.eye(3))
    assert np.allclose(panel.origin, 0.0)
    ref = reference_loads(model, vectors, state, panel.damping.alpha)
    nl = reduced_loads(basis, panel, state)
    linear = reduced_loads(dataclasses.replace(basis, pair_inertia=None), panel, state)
    scale = np.abs(ref[:3]).max(), np.abs(ref[3:]).max()
    err_F, err_M = np.abs(nl - ref)[:3].max() / scale[0], np.abs(nl - ref)[3:].max() / scale[1]
    lin_M = np.abs(linear - ref)[3:].max() / scale[1]
    print(f"nl against the functional: F {err_F:.2e}, M {err_M:.2e}; first order {lin_M:.2e}")
    assert err_F < 1e-12 and err_M < 1e-12, (err_F, err_M)
    assert lin_M > 1e-3, lin_M                   # the second-order terms matter here


def test_momentum_and_energy_equal_the_integrals_on_the_field(bent):
    import ufl
    from types import SimpleNamespace

    from flexdyn.fem import compat
    from flexdyn.kinematics import momentum

    panel, model, basis, vectors, (q, qd, _) = bent
    f = model.forms
    u, ut = field(model, vectors, q), field(model, vectors, qd)
    r = f.X + u
    v = ufl.as_vector(V_O) + ufl.cross(ufl.as_vector(OMEGA), r) + ut
    rho = f.material.rho
    H = np.array([compat.assemble_scalar(compat.compile_form(
        rho * ufl.cross(r, v)[k] * f.dx), model.comm) for k in range(3)])
    T = compat.assemble_scalar(compat.compile_form(0.5 * rho * ufl.dot(v, v) * f.dx),
                               model.comm)
    for body, BV in body_terms(model, vectors):
        x = body.points + np.einsum("pij,j->pi", body.Ws, BV @ q)
        vp = V_O + np.cross(OMEGA, x) + np.einsum("pij,j->pi", body.Ws, BV @ qd)
        H += body.weights @ np.cross(x, vp)
        T += 0.5 * body.weights @ (vp * vp).sum(1)
    motion = SimpleNamespace(omega=OMEGA[None], velocity=V_O[None], rotation=np.eye(3)[None],
                             position=np.zeros((1, 3)))
    H_nl = momentum.panel_momentum(basis, motion, q[None], qd[None])[0]
    H_lin = momentum.panel_momentum(dataclasses.replace(basis, pair_inertia=None), motion,
                                    q[None], qd[None])[0]
    T_nl = momentum.panel_energy(basis, motion, q[None], qd[None], np.zeros(3))[0]
    print(f"H: nl {np.abs(H_nl - H).max() / np.abs(H).max():.2e}, first order "
          f"{np.abs(H_lin - H).max() / np.abs(H).max():.2e}; T {abs(T_nl - T) / T:.2e}")
    np.testing.assert_allclose(H_nl, H, rtol=0, atol=1e-12 * np.abs(H).max())
    assert np.abs(H_lin - H).max() > 1e-4 * np.abs(H).max()
    assert T_nl == pytest.approx(T, rel=1e-12)


def test_pair_inertia_contracts_to_the_inertia_operators(bent):
    """tr_a P^aa = V^T M V = I; G_k = 2 eps_akb P^ab and S_k = G_k / 2 (Coriolis, alpha
    coupling: int rho V_i . (e_k x V_j)); q^T K_omega q = -omega . J2(q) omega."""
    _, _, b, _, (q, qd, _) = bent
    P = b.pair_inertia
    np.testing.assert_allclose(np.einsum("ijaa->ij", P), np.eye(b.m), atol=1e-12)
    eps = np.zeros((3, 3, 3))
    eps[0, 1, 2] = eps[1, 2, 0] = eps[2, 0, 1] = 1.0
    eps[0, 2, 1] = eps[2, 1, 0] = eps[1, 0, 2] = -1.0
    G = 2 * np.einsum("akb,ijab->kij", eps, P)
    scale = np.abs(b.gyroscopic).max()
    np.testing.assert_allclose(G, b.gyroscopic, atol=1e-12 * scale)
    np.testing.assert_allclose(G / 2, b.coupling, atol=1e-12 * scale)
    J2 = pair_inertia.field_inertia(pair_inertia.products(P, q[None], q[None])[0])[0]
    products = MotionScalars.products(OMEGA)[0]
    np.testing.assert_allclose(q @ np.tensordot(products, b.spin, axes=1) @ q,
                               -OMEGA @ J2 @ OMEGA, rtol=1e-11)


def test_gradients_are_the_loads_derivatives(bent):
    """dy/dq, dy/dq', dy/dq'' (panel components) against central differences."""
    panel, _, basis, _, state = bent
    s = MotionScalars.of(A_O, ALPHA, OMEGA)[0]
    grads = loads.clamp_load_gradients(basis, panel, OMEGA, s, state)
    for k, g in enumerate(grads):
        h = 1e-3 * np.abs(state[k]).max()
        fd = np.empty_like(g)
        for j in range(basis.m):
            plus, minus = [list(state), list(state)]
            for sign, st in ((1, plus), (-1, minus)):
                st[k] = state[k] + sign * h * np.eye(basis.m)[j]
            fd[:, j] = (reduced_loads(basis, panel, plus)
                        - reduced_loads(basis, panel, minus)) / (2 * h)
        np.testing.assert_allclose(g, fd, rtol=0, atol=1e-8 * np.abs(g).max())
