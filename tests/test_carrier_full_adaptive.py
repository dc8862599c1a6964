"""Error-controlled steps of the full model under a torque-driven hinge (``--rtol``;
FORMULATION.md sections 9 and 10): the bordered system (the panel's field and the hinge's
angle) stepped by the error control of the reduced coupled models. Against the same case at
a small fixed step (the error of the order of rtol, smaller at a tenth of it) and against
``kg`` with the same rtol (full and kg differ as they do at fixed steps).

The scene: the spin-up beam's panel (10 m, EI = 14000 N m^2, rho A = 1.2 kg/m) on four
quadratic elements, clamped on the axis of a hub with half the beam's rigid inertia, turned
from rest by a smooth rest-to-rest torque (a sin^2 bang-bang, 0.01 rad for a rigid beam in
1 s), then 0.2 s of coast."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import column as col, run_stable as run, write_scene

T_SLEW, I_HUB, I_BEAM, THETA_F = 1.0, 200.0, 400.0, 0.01
A = 8 * THETA_F / T_SLEW ** 2 * (I_HUB + I_BEAM)   # the torque's amplitude, N m
S = f"sin(2*pi*t/{T_SLEW})"

SLEW = f"""
name = "slew_rtol"
t_end = 1.2
dt = 0.01
output_dt = 0.02
[materials.beam_material]
E = 4.66667e9
nu = 0.0
rho = 200.0
[frames.hub]
parent = "ground"
mass = 50.0
inertia = [[{I_HUB}, 0, 0], [0, {I_HUB}, 0], [0, 0, {I_HUB}]]
hinge = {{axis = [0, 0, 1], torque = "{A}*where(t < {T_SLEW}, {S}*abs({S}), 0)"}}
[panels.beam]
frame = "hub"
length = 10.0
width = 0.0774597
thickness = 0.0774597
material = "beam_material"
mesh = {{nx = 4, ny = 1, layers = 1, order = 2}}
monitors = {{tip = [10.0, 0.0, 0.0]}}
n_modes = 4
"""

COLUMNS = ("hub.theta", "hub.theta_dot", "beam.tip.u2")


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("slew_rtol")
    path = write_scene(tmp, SLEW)
    cases = {"full_ref": ("full", 1e-3, None), "full_2": ("full", None, 1e-2),
             "full_3": ("full", None, 1e-3), "kg_ref": ("kg", 1e-3, None),
             "kg_3": ("kg", None, 1e-3)}
    return path, {name: run(path, model, tmp / name, dt=dt, rtol=rtol)
                  for name, (model, dt, rtol) in cases.items()}


def _error(result, reference, name: str) -> float:
    """The largest difference over the rows, relative to the reference's peak."""
    assert np.allclose(result.history[:, 0], reference.history[:, 0])
    a, b = col(result, name), col(reference, name)
    return float(np.abs(a - b).max() / np.abs(b).max())


def test_error_follows_the_tolerance(runs):
    """Measured (theta, theta_dot, tip u2, of their peaks): rtol 1e-2 -> 2.3e-3, 2.0e-3,
    2.7e-3 (152 steps); rtol 1e-3 -> 2.2e-4, 1.4e-4, 2.1e-4 (560 steps; kg's 311), against
    1200 fixed steps."""
    _, res = runs
    ref = res["full_ref"]
    for name in COLUMNS:
        loose, tight = _error(res["full_2"], ref, name), _error(res["full_3"], ref, name)
        assert loose < 1e-2 and tight < 1e-3, (name, loose, tight)
        assert tight < loose / 4, (name, loose, tight)
    steps = {k: res[k].summary["time_steps"]["beam"] for k in ("full_2", "full_3")}
    assert steps["full_3"]["steps"] > steps["full_2"]["steps"]
    assert steps["full_3"]["smallest_step"] < steps["full_3"]["largest_step"]
    assert res["full_3"].summary["rtol"] == 1e-3


def test_kg_and_full_with_rtol_differ_as_at_fixed_steps(runs):
    """kg - full with rtol = 1e-3 against kg - full at 1 ms fixed steps (4.6e-3, 3.5e-3,
    5.2e-3 of the peaks: the beam deflects by 1.6 % of its length, kg's terms of second
    order in q): the same to 3.5e-4, 5.7e-4, 4.8e-4, the two runs' error control."""
    _, res = runs
    for name in COLUMNS:
        fixed = col(res["kg_ref"], name) - col(res["full_ref"], name)
        adaptive = col(res["kg_3"], name) - col(res["full_3"], name)
        scale = np.abs(col(res["full_ref"], name)).max()
        assert np.abs(adaptive - fixed).max() < 1e-3 * scale, name
