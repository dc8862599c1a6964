"""Monitor points on a drawn body's boundary: a corner of the solar wing's tip edge, on the
mesh `flexdyn check` refines to (size 0.125), where the collision test alone misses the
point by round-off. The probe finds it, and its value of the first mode is the mode's
limit from inside the body."""

from __future__ import annotations

import numpy as np

from conftest import write_scene
from flexdyn.fem.modes import MonitorProbe, build_panel_model, solve_modes
from flexdyn.input.scene import load_scene

ROOT = __import__("pathlib").Path(__file__).resolve().parent.parent
CORNER, INSIDE = (4.4, 0.5, 0.0), (4.4 - 1e-4, 0.5 - 1e-4, 0.0)


def test_corner_of_a_drawn_wing_is_found_and_continuous(tmp_path, cache_env):
    text = f"""
    name = "corner"
    t_end = 1.0
    [materials.m]
    E = 7.0e9
    nu = 0.3
    rho = 300.0
    [frames.bus]
    parent = "ground"
    hinge = {{axis = [0, 1, 0], rate = "0"}}
    [panels.wing]
    frame = "bus"
    geometry = "{ROOT / 'meshes' / 'solar_wing.geo'}"
    clamp = "root"
    thickness = 0.025
    material = "m"
    mesh = {{size = 0.125, layers = 1, order = 2}}
    monitors = {{corner = [{CORNER[0]}, {CORNER[1]}, 0.0], inside = [{INSIDE[0]}, {INSIDE[1]}, 0.0]}}
    n_modes = 1
    """
    panel = load_scene(write_scene(tmp_path, text)).panels["wing"]
    model = build_panel_model(panel)
    probe = MonitorProbe(model)
    from flexdyn.models.modal_operators import _monitor_modes

    modes = _monitor_modes(model, solve_modes(model, 1).vectors)
    assert probe.names == ["corner", "inside"]
    values = np.array([modes["corner"][:, 0], modes["inside"][:, 0]])
    assert np.abs(values[1, 2]) > 0
    np.testing.assert_allclose(values[0], values[1], rtol=2e-3, atol=1e-6 * np.abs(values).max())
