"""The elastica (issue 19, tests): a cantilever strip under a dead tip load P with
P L^2 / EI = 1, ramped slowly and held, in `full` and `nl` against the large-deflection
solution of the end-loaded inextensible Euler-Bernoulli cantilever, solved here by
shooting on EI theta'' = -P cos(theta) (Bisshopp & Drucker 1945: tip 0.3017 L across,
0.0564 L back, 26.4 degrees).

The strip: 1 x 0.02 x 0.01 m steel, nu = 0 (no anticlastic stiffening: the solid's
flapwise EI is E W H^3 / 12 whatever the width), 20 x 1 quadratic hexahedra. Shear adds
about 0.6 (H/L)^2 = 6e-5 to the tip deflection. Its load is a uniform traction on the tip face,
`on = "tip"`: every applied load of flexdyn is dead (fixed in the panel's axes), so this
is the classical elastica, not the follower-load one; a uniform dead traction on a face
that turns rigidly has no moment about the face's centroid, so it is a tip force there.

How far the mesh is from converged, measured (`flexdyn run`, same scene, `full`): the tip
deflection u3 is 0.13 % and the shortening u1 0.23 % short of the elastica at 20
elements, 1.6 % and 3.0 % at 10, 0.005 % and 0.007 % at 40 (the discretization error;
dt = 0.005 changes them by 1e-7). In the linear limit the same mesh is 0.04 % short of
P L^3 / (3 EI) (0.22 % at 10 elements, 0.001 % at 40; checked below on its static solve). Tolerances, the issue's: `full`
0.5 % (met by 2x), `nl` 2 % (measured 0.42 % on u3, 0.85 % on u1: its basis is built
about the undeformed strip, 26 degrees of tip rotation stretch it).
"""

from __future__ import annotations

import textwrap

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from conftest import write_scene
from flexdyn import models
from flexdyn.input.scene import load_scene
from flexdyn.models.driver import RunOptions

E, RHO, L, W, H = 2.0e11, 7800.0, 1.0, 0.02, 0.01
EI = E * W * H ** 3 / 12
P = 1.0 * EI / L ** 2                       # P L^2 / EI = 1
W1 = 3.516 * np.sqrt(EI / (RHO * W * H * L ** 4))
RAMP = 12 * 2 * np.pi / W1                  # 12 first periods (1.47 s)
ALPHA = 20.0                                # mass-proportional: zeta_1 = ALPHA / (2 w1) = 0.19


def elastica(k: float) -> tuple[float, float, float]:
    """(shortening, deflection, tip angle) / (L, L, rad) of the inextensible cantilever
    under a dead end load across its axis, k = P L^2 / EI: theta'' = -k cos(theta) on
    s in [0, 1], theta(0) = 0, theta'(1) = 0, shot on theta'(0)."""
    def rhs(s, y):
        return [y[1], -k * np.cos(y[0]), np.cos(y[0]), np.sin(y[0])]

    def end(c):
        return solve_ivp(rhs, (0.0, 1.0), [0.0, c, 0.0, 0.0], rtol=1e-12, atol=1e-14).y[:, -1]

    c = brentq(lambda c: end(c)[1], 0.0, k)           # theta'(0) = k int cos <= k
    theta, _, x, z = end(c)
    return 1.0 - x, z, theta


def scene_text(nx: int = 20) -> str:
    return textwrap.dedent(f"""\
        name = "elastica"
        t_end = {RAMP + 1.0}
        dt = 0.01
        [materials.steel]
        E = {E}
        nu = 0.0
        rho = {RHO}
        [frames.hub]
        [panels.beam]
        frame = "hub"
        length = {L}
        width = {W}
        thickness = {H}
        material = "steel"
        mesh = {{nx = {nx}, ny = 1, layers = 1, order = 2}}
        n_modes = 4
        damping = {{alpha = {ALPHA}}}
        applied = {{push = {{on = "tip", traction = [0, 0, "ramp({P / (W * H)}, {RAMP})"]}}}}
        """)


def test_elastica_reference():
    """The shooting solution: the small-load limit k/3 and Bisshopp & Drucker's table."""
    short, deflection, angle = elastica(1e-4)
    assert deflection == pytest.approx(1e-4 / 3, rel=1e-6)
    short, deflection, angle = elastica(1.0)
    assert deflection == pytest.approx(0.3017, abs=1e-4)
    assert short == pytest.approx(0.0564, abs=1e-4)
    assert np.degrees(angle) == pytest.approx(26.43, abs=0.01)


def test_mesh_linear_deflection(tmp_path):
    """The 20-element strip's linear static tip deflection under the same traction:
    P L^3 / (3 EI) within 0.1 % (measured 0.04 % short: the mesh's error in the linear
    limit, Timoshenko shear and the clamped face's end effects 1e-4 or less)."""
    from dolfinx import fem

    from flexdyn.fem import compat
    from flexdyn.fem.modes import MonitorProbe, build_panel_model

    model = build_panel_model(load_scene(write_scene(tmp_path, scene_text())).panels["beam"],
                              solver="direct")
    (unit,) = model.attachments.loads               # unit traction e3 on the tip face
    u = fem.Function(model.V)
    compat.lu_solver(model.K, model.comm).solve(unit.vector, u.vector)
    u.x.scatter_forward()
    tip = MonitorProbe(model).values(u)[2] * P / (W * H)
    assert tip == pytest.approx(P * L ** 3 / (3 * EI), rel=1e-3)


@pytest.mark.parametrize("model, tol", [("full", 5e-3), ("nl", 2e-2)])
def test_elastica_tip(tmp_path, model, tol):
    """Held at P L^2 / EI = 1: the tip (the end face's centre) within ``tol`` of the
    elastica in both components; the clamp carries P and the moment of P about the
    deformed arm, P (L + u1) (the dead load's equilibrium, to 1e-3)."""
    short, deflection, _ = elastica(P * L ** 2 / EI)
    scene = load_scene(write_scene(tmp_path, scene_text()))
    result = models.run(scene, RunOptions(model=model, out=tmp_path / model, plots=False,
                                          quiet=True))
    assert result.status == 0, result.summary["reason"]
    cols = list(result.columns)
    h = dict(zip(["t"] * (len(cols) < result.history.shape[1]) + cols, result.history.T))
    u1, u3 = h["beam.tip.u1"][-1], h["beam.tip.u3"][-1]
    assert u3 == pytest.approx(deflection * L, rel=tol), (u3, deflection * L)
    assert -u1 == pytest.approx(short * L, rel=tol), (u1, short * L)
    assert h["beam.clamp.F3"][-1] == pytest.approx(P, rel=1e-3)
    assert h["beam.clamp.M2"][-1] == pytest.approx(-P * (L + u1), rel=1e-3)
