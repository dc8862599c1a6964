"""Thin-panel elements (FORMULATION.md section 11) against an independent Kirchhoff plate.

The paper's plate (2.0 m x 1.2 m x 2 mm, one layer of elements 100 times longer than
thick) on its 10 x 6 in-plane mesh: the linear static deflection under the uniform load
case a_O,3 (the static solution kg's K_G is built from) and the natural frequencies, against
a Ritz solution of the Kirchhoff plate (``kirchhoff_ritz``, converged to ~1e-6). The 3D
solution equals Kirchhoff's to O(t/L) ~ 1e-3 away from the clamp's boundary layer.
"""

import numpy as np
import pytest

import kirchhoff_ritz as ritz
from conftest import DEMOS

PLATE2 = DEMOS / "paper_two_plates" / "plate2.toml"
A, B, H, E, NU, RHO = 2.0, 1.2, 0.002, 7.0e10, 0.3, 2766.0


def plate_model(**mesh):
    """The finite-element model of plate 2 on 10 x 6 elements (the plate's defaults for
    the rest: ``sri``, graded 5) with the mesh keys ``mesh`` replacing them."""
    from flexdyn.fem.modes import build_panel_model
    from flexdyn.input.scene import load_scene

    keys = {"nx": 10, "ny": 6, **mesh}
    scene = load_scene(PLATE2, {f"panels.plate2.mesh.{k}": v for k, v in keys.items()})
    return build_panel_model(scene.panels["plate2"], solver="direct")


def static_u3(model) -> np.ndarray:
    """u3 at the monitors (centre, tip) of the static solution K_e u = f for a_O,3 = 1."""
    from flexdyn.fem import compat
    from flexdyn.models import modal_operators as reduce
    from flexdyn.fem.modes import MonitorProbe

    case = reduce.SCALARS[2]   # a_O,3
    solver = reduce.StaticSolver(model)
    x = solver.solve(reduce.unit_loads(model, (case,))[case], case)
    u = compat.function(model.V)
    x.copy(compat.petsc_vec(u))
    compat.scatter_forward(u)
    return MonitorProbe(model).values(u).reshape(-1, 3)[:, 2]


@pytest.fixture(scope="module")
def kirchhoff():
    """The Kirchhoff plate's deflection (centre, tip) under the inertial load rho h of
    a_O,3 = 1 (acting along -x3) and its first 20 frequencies (rad/s)."""
    w = ritz.static_deflection(A, B, H, E, NU, -RHO * H, np.array([[1.0, 0.0], [2.0, 0.0]]))
    return w, ritz.frequencies(A, B, H, E, NU, RHO, 20)


def test_static_deflection_on_10x6_within_half_a_percent_of_kirchhoff(kirchhoff):
    """Q3 ``sri`` graded towards the clamp: centre and tip within 0.5 %; the default Q2
    ``sri`` on the same mesh: the tip within 0.5 % (its centre is 0.5 % low)."""
    cubic = plate_model(order=3)
    assert (cubic.panel.mesh.element, cubic.panel.mesh.nx, cubic.panel.mesh.ny) == ("sri", 10, 6)
    np.testing.assert_allclose(static_u3(cubic), kirchhoff[0], rtol=5e-3)
    np.testing.assert_allclose(static_u3(plate_model(order=2))[1], kirchhoff[0][1], rtol=5e-3)


def test_fully_integrated_uniform_mesh_locks(kirchhoff):
    """Today's element on the same mesh is too stiff by more than 1 % (the cause of the
    issue): the test above measures a real improvement, not a loose tolerance."""
    u3 = static_u3(plate_model(order=2, element="solid", grading=1))
    assert np.all(np.abs(u3) < 0.99 * np.abs(kirchhoff[0]))


def test_frequencies_and_no_spurious_modes(kirchhoff):
    """On 10 x 6: Q3 ``sri``'s first 20 frequencies within 0.5 % of Kirchhoff's, the default
    Q2 ``sri``'s first eight within 0.5 % and its first 20 one-to-one with them. Reduced
    integration brings no zero-energy (hourglass) mode: it would appear as an extra low
    frequency and shift every later one."""
    from flexdyn.fem.modes import solve_modes

    reference = kirchhoff[1]
    cubic = np.sqrt(solve_modes(plate_model(order=3), 20).eigenvalues)
    np.testing.assert_allclose(cubic, reference, rtol=5e-3)
    quadratic = np.sqrt(solve_modes(plate_model(order=2), 20).eigenvalues)
    np.testing.assert_allclose(quadratic[:8], reference[:8], rtol=5e-3)
    assert quadratic[0] > 0.995 * reference[0]
    np.testing.assert_allclose(quadratic, reference, rtol=6e-2)


def strip_scene(nx: int, element: str, grading: float) -> str:
    """A 1 m x 50 mm x 2 mm aluminium strip (aspect 25: ``sri`` by default) on a hub spun
    up about its x2 axis to 3 rad/s in 2 s: the angular acceleration bends it by 3.3 cm,
    17 thicknesses, and the tip shortens by 0.6 mm."""
    return f"""
    name = "strip"
    t_end = 2.5
    dt = 0.005
    [materials.al]
    E = 7.0e10
    nu = 0.3
    rho = 2766.0
    [frames.hub]
    hinge = {{axis = [0, 1, 0], rate = "spinup(3, 2)"}}
    [panels.strip]
    frame = "hub"
    length = 1.0
    width = 0.05
    thickness = 0.002
    material = "al"
    mesh = {{nx = {nx}, ny = 1, layers = 1, order = 2, element = "{element}", grading = {grading}}}
    monitors = {{tip = [1.0, 0.0, 0.0]}}
    n_modes = 6
    """


def tip_peaks(tmp_path, env, name: str, scene: str, model: str) -> np.ndarray:
    """Peak |u3| and |u1| of the strip's tip over the run."""
    import csv

    from conftest import run_cli, write_scene

    path = write_scene(tmp_path, scene, f"{name}.toml")
    out = tmp_path / f"{name}-{model}"
    result = run_cli(["run", path, "--model", model, "--out", out, "--no-plots"], env)
    assert result.returncode == 0, result.stderr
    rows = list(csv.DictReader(open(out / "history.csv")))
    return np.array([max(abs(float(r[f"strip.tip.{c}"])) for r in rows) for c in ("u3", "u1")])


@pytest.mark.parametrize("model", ["full", "nl"])
def test_large_deflection_of_a_strip_coarse_new_element_against_fine_old(tmp_path, cache_env,
                                                                        model):
    """The new element on 8 elements against the fully integrated one on 48 (the fine
    reference: elements 12 times longer than thick): 0.5 % on the deflection, 1 % on the
    second-order shortening; the old element on the coarse mesh is 3 % (5 %) off."""
    fine = tip_peaks(tmp_path, cache_env, "fine", strip_scene(48, "solid", 1), model)
    new = tip_peaks(tmp_path, cache_env, "new", strip_scene(8, "sri", 5), model)
    old = tip_peaks(tmp_path, cache_env, "old", strip_scene(8, "solid", 1), model)
    assert fine[0] > 15 * 0.002                      # a large deflection: 15+ thicknesses
    np.testing.assert_allclose(new[0], fine[0], rtol=5e-3)
    np.testing.assert_allclose(new[1], fine[1], rtol=1e-2)
    assert abs(old[0] / fine[0] - 1) > 2e-2
