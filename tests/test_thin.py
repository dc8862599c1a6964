"""Very thin panels (thickness / length 1e-4 and 1e-5) against Euler-Bernoulli, in the
thickness coordinates of flexdyn/fem/thickness.py, and the refusal of the nodal unknowns.

The strip of demos/extreme/thin_panel.toml (1 m x 20 mm, steel, nu = 0 so that its bending
stiffness is E I whatever the width/thickness ratio), 20 x 1 x 1 Q2 of the default element.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from conftest import DEMOS
from flexdyn.errors import NumericalError
from flexdyn.fem.modes import MonitorProbe, build_panel_model, project_stiffness, solve_modes
from flexdyn.models.modal_operators import StaticSolver, unit_loads
from flexdyn.input.scene import load_scene

BETA_L2 = np.array([3.5160, 22.0345, 61.6972, 120.902])


def strip(thickness: float, **mesh):
    panel = load_scene(DEMOS / "extreme" / "thin_panel.toml").panels["strip"]
    return dataclasses.replace(panel, thickness=thickness,
                               mesh=dataclasses.replace(panel.mesh, **mesh))


def euler_bernoulli(panel) -> np.ndarray:
    """Cantilever bending frequencies (rad/s) through the thickness."""
    E, rho = panel.material.E, panel.material.rho
    return BETA_L2 * math.sqrt(E * panel.thickness ** 2 / (12 * rho * panel.length ** 4))


@pytest.mark.parametrize("thickness", [1e-4, 1e-5])
@pytest.mark.parametrize("element", ["sri", "solid"])
def test_thin_strip_modes_match_euler_bernoulli(thickness, element):
    panel = strip(thickness, element=element)
    model = build_panel_model(panel)
    assert model.basis is not None
    modes = solve_modes(model, 4)
    omega = np.sqrt(modes.eigenvalues)
    # the fully integrated solid element shear-locks where the curvature varies
    # (+0.3 %, +0.8 %, +1.5 % for modes 2-4 on 20 elements): its first mode only
    count = 4 if element == "sri" else 1
    np.testing.assert_allclose(omega[:count], euler_bernoulli(panel)[:count], rtol=5e-3)
    assert np.all(modes.error_estimates < 0.25)
    assert np.all(modes.residuals < 1e-10)
    # the modes come back as nodal values: M-orthonormal with the nodal M, and their
    # stiffness projection (nl's reduced stiffness) diag(lambda)
    Mphi = model.M.createVecLeft()
    model.M.mult(modes.vectors[0], Mphi)
    assert modes.vectors[0].dot(Mphi) == pytest.approx(1.0, rel=1e-10)
    K_r = project_stiffness(model, modes.vectors)
    np.testing.assert_allclose(np.diag(K_r), modes.eigenvalues, rtol=5e-3)
    assert np.abs(K_r - np.diag(np.diag(K_r))).max() < 5e-3 * modes.eigenvalues.max()


@pytest.mark.parametrize("thickness", [1e-4, 1e-5])
def test_thin_strip_static_deflection(thickness):
    """Uniform transverse load (the unit case a3 = a_O,3 of kg's static solves): tip deflection
    q L^4 / (8 E I) with q = rho A."""
    panel = strip(thickness)
    model = build_panel_model(panel)
    solver = StaticSolver(model)
    u = solver.solve(unit_loads(model, ("a3",))["a3"], "a3")
    from flexdyn.fem import compat

    field = compat.function(model.V)
    u.copy(compat.petsc_vec(field))
    compat.scatter_forward(field)
    probe = MonitorProbe(model)
    tip = probe.values(field).reshape(-1, 3)[probe.names.index("tip"), 2]
    E, rho, t, L = panel.material.E, panel.material.rho, panel.thickness, panel.length
    assert -tip == pytest.approx(12 * rho * L ** 4 / (8 * E * t ** 2), rel=5e-3)
    assert solver.residuals["a3"] < 1e-10
    solver.destroy()


def test_nodal_unknowns_refused_with_the_cause():
    """Without the thickness coordinates the same strip's stiffness is ruined by the
    round-off of its assembly (omega_1 off by -44 % to +98 %): a clean refusal."""
    panel = strip(1e-4)
    model = dataclasses.replace(build_panel_model(panel), basis=None)
    with pytest.raises(NumericalError) as err:
        solve_modes(model, 2)
    text = str(err.value)
    assert "panel strip" in text and "ill-conditioned" in text, text


def test_full_model_at_thickness_1e_minus_5_follows_kg(tmp_path):
    """The full model at thickness / length 1e-5 (the strip on 10 x 1 Q2, a hub turning by
    1e-4 rad in 10 s: deflections of 3e-4 L, the linear regime): its Newton matrix, whose
    condition grows as (omega_thickness dt)^2 ~ 1e15, needs a larger MUMPS workspace than
    the analysis estimates (compat.factorize; without it the first step stopped, exit 3),
    and its answer equals kg's, whose modes are Euler-Bernoulli's here (the test above),
    to 1.6e-4 at the tip."""
    from conftest import column, run_stable, write_scene

    text = (DEMOS / "extreme" / "thin_panel.toml").read_text()
    for old, new in (("thickness = 1.0e-4", "thickness = 1.0e-5"), ("nx = 20", "nx = 10"),
                     ('rate = "spinup(5, 10)"', 'rate = "spinup(5.0e-5, 10)"'),
                     ("t_end = 15.0", "t_end = 10.0"), ("output_dt = 0.01", "output_dt = 0.5")):
        assert old in text, old
        text = text.replace(old, new)
    path = write_scene(tmp_path, text)
    runs = {m: run_stable(path, m, tmp_path / m, dt=0.1) for m in ("kg", "full")}
    for name, tol in (("strip.tip.u3", 1e-3), ("strip.mid.u3", 3e-3)):
        kg, full = (column(runs[m], name) for m in ("kg", "full"))
        peak = np.abs(kg).max()
        assert peak > 1e-4, peak
        assert np.abs(full - kg).max() <= tol * peak, (name, np.abs(full - kg).max() / peak)
