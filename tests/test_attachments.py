"""Point masses and applied loads (issue 19, parts 2 and 3) against independent results: a
cantilever's first frequency with an end mass (the closed-form frequency equation), a tip
force's static deflection P L^3 / (3 E I) in every model, the clamp loads of a pressure and a
point force (their resultant, rigid limit), the drive torque of a point mass on a spun
rigid panel (m r^2 alpha), and bad input through the command line. Coarse meshes."""

from __future__ import annotations

import textwrap

import numpy as np
import pytest
from scipy.optimize import brentq

from conftest import run_cli, write_scene
from flexdyn import models
from flexdyn.models.driver import RunOptions
from flexdyn.input.scene import load_scene

E, RHO, L, W, H = 2.0e11, 7800.0, 1.0, 0.02, 0.01
EI = E * W * H ** 3 / 12
RHO_A = RHO * W * H


def beam(extra: str, t_end=1.0, dt=None, header="", nx=20) -> str:
    step = f"dt = {dt}\n" if dt else ""
    return textwrap.dedent(f"""\
        name = "attached"
        t_end = {t_end}
        {step}{header}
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
        """) + textwrap.dedent(extra)


def history(result) -> dict:
    """Columns of a run's history by name (``t`` first)."""
    cols = list(result.columns)
    data = result.history
    if len(cols) == data.shape[1] - 1:
        cols = ["t"] + cols
    return dict(zip(cols, data.T))


def end_mass_frequency(mu: float) -> float:
    """omega_1 of a clamped-free Euler-Bernoulli beam with an end mass mu m_b (reference
    README: 1 + cos cosh + mu bL (cos sinh - sin cosh) = 0)."""
    f = lambda b: (1 + np.cos(b) * np.cosh(b)
                   + mu * b * (np.cos(b) * np.sinh(b) - np.sin(b) * np.cosh(b)))
    b = brentq(f, 0.3, 1.8751)
    return b * b * np.sqrt(EI / (RHO_A * L ** 4))


@pytest.mark.parametrize("mu", [0.5, 2.0])
def test_tip_mass_frequency(tmp_path, mu):
    from flexdyn.fem.modes import build_panel_model, solve_modes

    m = mu * RHO_A * L
    path = write_scene(tmp_path, beam(f"masses = {{tip = {{at = [{L}, 0, 0], mass = {m}, "
                                      "radius = 0.03}}\n"))
    model = build_panel_model(load_scene(path).panels["beam"], solver="direct")
    w1 = np.sqrt(solve_modes(model, 2).eigenvalues[0])
    assert w1 == pytest.approx(end_mass_frequency(mu), rel=5e-3)


def test_tip_mass_on_bracket_moves_the_mass(tmp_path):
    """A mass 5 cm beyond the tip on a (rigid) bracket: the first frequency falls below the
    end mass's at the tip, by about its extra modal participation."""
    from flexdyn.fem.modes import build_panel_model, solve_modes

    m = RHO_A * L
    freqs = []
    for x in (L, L + 0.05):
        path = write_scene(tmp_path, beam(f"masses = {{tip = {{at = [{x}, 0, 0], mass = {m}, "
                                          "radius = 0.1}}\n"))
        model = build_panel_model(load_scene(path).panels["beam"], solver="direct")
        freqs.append(np.sqrt(solve_modes(model, 1).eigenvalues[0]))
    assert freqs[1] < 0.97 * freqs[0]


def test_tip_force_static_deflection(tmp_path):
    """A tip force ramped over 12 first periods with 6 % damping, then held: the tip
    deflection is P L^3 / (3 E I) in every model (3D solid, shear adds ~(H/L)^2)."""
    P = 1.0
    w1 = 3.516 * np.sqrt(EI / (RHO_A * L ** 4))
    ramp = 12 * 2 * np.pi / w1
    alpha = 2 * 0.06 * w1
    path = write_scene(tmp_path, beam(
        f"damping = {{alpha = {alpha}}}\napplied = {{push = {{at = [{L}, 0, 0], force = "
        f"[0, 0, \"ramp({P}, {ramp})\"], radius = 0.03}}}}\n", t_end=2.5 * ramp, dt=0.005))
    scene = load_scene(path)
    target = P * L ** 3 / (3 * EI)
    for model, tol in (("kg", 1e-2), ("nl", 3e-3), ("full", 3e-3)):
        result = models.run(scene, RunOptions(model=model, out=tmp_path / model, plots=False,
                                              quiet=True))
        h = history(result)
        assert h["beam.tip.u3"][-1] == pytest.approx(target, rel=tol), model
        assert h["beam.clamp.F3"][-1] == pytest.approx(P, rel=2e-3), model
        assert h["beam.clamp.M2"][-1] == pytest.approx(-P * L, rel=2e-3), model


def test_nl_takes_many_independent_load_histories(tmp_path):
    """Four point forces with four different ramps (four independent histories, more than
    the motion's columns) on the strip in nl, then held: the tip deflection is the sum of
    P x^2 (3 L - x) / (6 E I) over the loads (Euler-Bernoulli superposition)."""
    w1 = 3.516 * np.sqrt(EI / (RHO_A * L ** 4))
    period = 2 * np.pi / w1
    alpha = 2 * 0.06 * w1
    loads = ((0.4, 0.6, 10), (0.6, -0.4, 11), (0.8, 0.5, 12), (1.0, 0.3, 13))  # x, P, periods
    items = ", ".join(f'f{i} = {{at = [{x}, 0, 0], force = [0, 0, "ramp({P}, {k * period})"], '
                      f"radius = 0.03}}" for i, (x, P, k) in enumerate(loads))
    path = write_scene(tmp_path, beam(f"damping = {{alpha = {alpha}}}\napplied = {{{items}}}\n",
                                      t_end=30 * period, dt=0.005))
    result = models.run(load_scene(path), RunOptions(model="nl", out=tmp_path / "nl",
                                                     plots=False, quiet=True))
    assert result.status == 0, result.summary["reason"]
    target = sum(P * x ** 2 * (3 * L - x) / (6 * EI) for x, P, _ in loads)
    assert history(result)["beam.tip.u3"][-1] == pytest.approx(target, rel=5e-3)


def test_pressure_and_point_force_clamp_loads(tmp_path):
    """Rigid limit: a pressure on the top face and a point force give the clamp force and
    moment of their resultant (p A at the face's centre, P at its point)."""
    p, P, at = 200.0, np.array([3.0, -2.0, 5.0]), np.array([0.7, 0.004, 0.002])
    ramp = "*ramp(1, 0.05)"
    text = beam(f"""\
        damping = {{alpha = 3000.0}}
        [panels.beam.applied.wind]
        on = "top"
        pressure = "{p}{ramp}"
        [panels.beam.applied.thruster]
        at = [{at[0]}, {at[1]}, {at[2]}]
        force = ["{P[0]}{ramp}", "{P[1]}{ramp}", "{P[2]}{ramp}"]
        radius = 0.03
        """, t_end=0.2, dt=0.001, nx=10).replace(f"E = {E}", "E = 2.0e15")
    path = write_scene(tmp_path, text)
    F_p = np.array([0.0, 0.0, -p * L * W])
    F = F_p + P
    M = np.cross([L / 2, 0, H / 2], F_p) + np.cross(at, P)
    scene = load_scene(path)
    for model in ("kg", "full"):
        result = models.run(scene, RunOptions(model=model, out=tmp_path / model, plots=False,
                                              quiet=True))
        h = history(result)
        got = np.array([h[f"beam.clamp.{c}"][-1] for c in ("F1", "F2", "F3", "M1", "M2", "M3")])
        assert np.allclose(got[:3], F, rtol=0, atol=1e-4 * np.abs(F).max()), (model, got)
        assert np.allclose(got[3:], M, rtol=0, atol=1e-4 * np.abs(M).max()), (model, got)


def test_point_mass_drive_torque(tmp_path):
    """A point mass (with its own inertia J33) on a very stiff panel spun up about x3 at the
    root: the drive torque is (I_panel + m r^2 + J33) alpha."""
    m, r, J33 = 2.0, 0.8, 0.01
    text = beam(f"""\
        [panels.beam.masses.camera]
        at = [{r}, 0, 0.02]
        mass = {m}
        radius = 0.04
        inertia = [[0.005, 0, 0], [0, 0.005, 0], [0, 0, {J33}]]
        """, t_end=0.5, dt=0.005, nx=8).replace(f"E = {E}", "E = 2.0e16").replace(
        "[frames.hub]", "[frames.hub]\nhinge = {axis = [0, 0, 1], rate = \"2*t**2\"}")
    path = write_scene(tmp_path, text)
    scene = load_scene(path)
    I_panel = RHO * W * H * (L ** 3 / 3 + L * W ** 2 / 12)
    for model in ("kg", "full"):
        result = models.run(scene, RunOptions(model=model, out=tmp_path / model, plots=False,
                                              quiet=True))
        h = history(result)
        t = result.history[:, 0]
        alpha = 4 * t
        expected = (I_panel + m * r ** 2 + J33) * alpha
        late = t > 0.2
        assert np.allclose(h["hub.torque"][late], expected[late],
                           rtol=2e-3, atol=0), model


BAD = [
    ('applied = {p = {on = "root", pressure = "1"}}', "applied.p.on", "clamp"),
    ('applied = {p = {on = "tips", pressure = "1"}}', "applied.p.on", "unknown facet group"),
    ('applied = {f = {at = [1.2, 0, 0], force = [0, 0, 1], radius = 0.01}}', "applied.f.at",
     "outside"),
    ('masses = {m = {at = [1.5, 0, 0], mass = 1.0, radius = 0.1}}', "masses.m.radius",
     "no body within"),
    ('applied = {f = {at = [1.0, 0, 0], force = [0, 0, 1]}}', "applied.f.radius", "radius"),
    ('applied = {f = {on = "top"}}', "applied.f", "exactly one"),
]


@pytest.mark.parametrize("extra, key, reason", BAD)
def test_bad_attachments_exit_2(tmp_path, cache_env, extra, key, reason):
    path = write_scene(tmp_path, beam(extra + "\n"))
    proc = run_cli(["modes", path], cache_env, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and key in lines[0] and reason in lines[0], proc.stderr
    assert str(path) in lines[0]
