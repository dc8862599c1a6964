"""The paper's example (demos/paper_two_plates/scene.toml), default reading: each plate on
its own hub turning about its clamped edge's line; plate 1 at 4 rad/s, plate 2 at the
paper's formula 0.1 (t - (20/pi) sin(pi t/20)) as written over all 80 s.

The kinematics are checked against the formula and its derivative written out here, and
plate 1's modal load against the symmetry argument: its only load is centrifugal, in its
own plane (-rho omega x (omega x X) with omega along x2 is rho (X1 e1 + X3 e3), odd in
x3 across the thickness), so it has no component on any bending mode.
"""

from dataclasses import replace

import numpy as np
import pytest

from conftest import DEMOS
from flexdyn.kinematics.motion import active_scalars, panel_motion
from flexdyn.models.modal_operators import reduced_operators
from flexdyn.models.modal_system import ReducedSystem
from flexdyn.input.scene import MeshSpec, load_scene

SCENE = DEMOS / "paper_two_plates" / "scene.toml"
T = np.linspace(0.0, 80.0, 321)


def paper_rate(t):
    """The paper's plate-2 rate and its derivative, written out (not parsed)."""
    return 0.1 * (t - 20 / np.pi * np.sin(np.pi * t / 20)), 0.1 * (1 - np.cos(np.pi * t / 20))


@pytest.fixture(scope="module")
def scene():
    return load_scene(SCENE)


def test_plate2_spin_and_angular_acceleration_follow_the_paper_formula(scene):
    m = panel_motion(scene, scene.panels["plate2"], T)
    rate, rate_dot = paper_rate(T)
    np.testing.assert_allclose(m.omega[:, 1], rate, rtol=0, atol=1e-12)
    np.testing.assert_allclose(m.alpha[:, 1], rate_dot, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(m.omega[:, [0, 2]], 0.0)
    np.testing.assert_array_equal(m.alpha[:, [0, 2]], 0.0)
    np.testing.assert_allclose(m.acc_origin, 0.0, atol=1e-12)   # hub on its own axis
    # as written over all 80 s: 0 to 8 rad/s, two bursts of 0.2 rad/s^2 at 20 and 60 s
    assert m.omega[-1, 1] == pytest.approx(8.0, abs=1e-12)
    for t_burst in (20.0, 60.0):
        assert m.alpha[np.argmin(np.abs(T - t_burst)), 1] == pytest.approx(0.2)


def test_plate1_constant_spin_and_hubs_side_by_side(scene):
    m1 = panel_motion(scene, scene.panels["plate1"], T)
    np.testing.assert_array_equal(m1.omega, np.tile([0.0, 4.0, 0.0], (len(T), 1)))
    np.testing.assert_array_equal(m1.alpha, 0.0)
    assert active_scalars(scene, scene.panels["plate1"], 80.0) == ("w22",)
    assert active_scalars(scene, scene.panels["plate2"], 80.0) == ("alpha2", "w22")
    # the hubs' axes are parallel and 1.6 m apart: the plates (1.2 m wide) never meet
    m2 = panel_motion(scene, scene.panels["plate2"], T)
    gap = np.abs(m2.position[:, 1] - m1.position[:, 1])
    np.testing.assert_allclose(gap, 1.6)
    assert gap.min() > scene.panels["plate1"].width


def test_plate1_has_no_out_of_plane_modal_load(scene):
    """Plate 1's modal load Q(t) vanishes on every retained mode (all bending modes, u3
    at the tip), while plate 2's does not; on a coarse mesh with 4 modes."""
    coarse = {name: replace(p, mesh=MeshSpec(4, 2, 1, 2), n_modes=4)
              for name, p in scene.panels.items()}
    loads = {}
    for name, panel in coarse.items():
        red = reduced_operators(panel, 4, active_scalars(scene, panel, 80.0))
        tip = red.monitor_modes["tip"]
        assert (np.abs(tip[2]) > 10 * np.abs(tip[:2]).max(axis=0)).all()  # bending modes
        m = panel_motion(scene, panel, T)
        _, _, Q = ReducedSystem(red, scene, panel, with_kg=True).operators(m.omega, m.scalars())
        loads[name] = np.abs(Q).max()
    assert loads["plate2"] > 1e-3
    assert loads["plate1"] < 1e-9 * loads["plate2"]
