"""A hub on a torque-driven hinge to ground (FORMULATION.md section 10): set turning by a short
torque pulse, then free, undamped, rho_inf = 1, its flexible beam vibrating and exchanging
momentum with it. The angular momentum about the hinge axis (``system.H3``, computed from
the panels' and bodies' momenta, not from the torque) must equal the pulse's impulse
int tau dt and stay constant afterwards, in both modal models and at two steps; the energy
(kinetic, from the same operators, plus the strain energy) to the models' order in q; in
nl (loads and momentum of second order in q) both to the integrator's accuracy."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import write_scene
from flexdyn import models
from flexdyn.input.scene import load_scene
from flexdyn.models.driver import RunOptions

PULSE = """
name = "pulse"
t_end = 1.2
dt = {dt}
output_dt = 0.01
rho_inf = 1.0
[materials.al]
E = 7e10
nu = 0.3
rho = 2700.0
[frames.hub]
mass = 5.0
inertia = [[1.0, 0, 0], [0, 1.0, 0], [0, 0, 0.05]]
hinge = {{axis = [0, 0, 1], torque = "{A}*where(t < {T}, sin(pi*t/{T})**2, 0)"}}
[frames.arm]
parent = "hub"
origin = [0.1, 0, 0]
rotation = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]
mass = 0.5
center = [0.02, 0, 0]
inertia = [[1e-4, 0, 0], [0, 1e-4, 0], [0, 0, 1e-4]]
[panels.beam]
frame = "arm"
length = 0.8
width = 0.03
thickness = 0.01
material = "al"
mesh = {{nx = 10, ny = 1, layers = 1, order = 2}}
monitors = {{tip = [0.8, 0.0, 0.0]}}
n_modes = 6
"""
A, T = 25.0, 0.04
IMPULSE = A * T / 2          # int_0^T A sin^2(pi t / T) dt


@pytest.mark.parametrize("model", ("linear", "kg"))
def test_momentum_after_pulse(model, tmp_path):
    drifts = []
    for dt in (2e-3, 1e-3):
        path = write_scene(tmp_path, PULSE.format(dt=dt, A=A, T=T), name=f"pulse{dt}.toml")
        opts = RunOptions(model=model, out=tmp_path / f"{model}{dt}", plots=False, quiet=True)
        result = models.run(load_scene(path), opts)
        assert result.status == 0, result.summary["reason"]
        cols, data = result.columns, result.history
        t = data[:, 0]
        after = t >= T
        H3 = data[after, 1 + cols.index("system.H3")]
        rate = data[after, 1 + cols.index("hub.theta_dot")]
        assert rate.max() - rate.min() > 0.01 * rate.mean(), "no momentum exchange to test"
        np.testing.assert_allclose(H3, IMPULSE, rtol=1e-6)
        record = result.summary["angular_momentum"]
        assert record["max_relative_change"] < 1e-6
        # the energy too (undamped, rho_inf = 1), to the order of the models in q: their
        # carrier's equations are first order in q, their inertia second, so the energy
        # changes by ~ (deflection / length)^2 of itself (8e-4 at 2.7 % of the length,
        # 8e-6 at a tenth of the pulse)
        tip = np.abs(data[:, 1 + cols.index("beam.tip.u3")]).max() / 0.8
        assert result.summary["energy"]["max_relative_change"] < 2 * tip ** 2
        assert t[record["from_row"]] == pytest.approx(T + 0.01, abs=0.011)
        drifts.append(float(np.abs(H3 - H3[0]).max()) / IMPULSE)
    # the drift falls with the step (dt^2) or is at round-off already
    assert drifts[1] < max(0.4 * drifts[0], 1e-10), drifts


def test_nl_momentum_and_energy_after_pulse(tmp_path):
    """nl, whose clamp loads hold the moment's terms of second order in q (the mode-pair
    inertia) and whose H_O holds them too (``kinematics.pair_inertia``): after the pulse the
    exact angular momentum and energy on its basis are conserved to generalized-alpha's
    accuracy, H3 as dt^2 (3.9e-6, 9.9e-7, 2.5e-7 at dt = 2, 1, 0.5 ms), the energy faster
    (1.0e-2, 6.7e-4, 4.3e-5), where with the first-order loads the energy kept a change of
    8e-4 of itself at either step. A short run (0.08 s, about a period, after the pulse) on
    4 modes and 2 modal derivatives (m = 10). At dt = 2 ms the coupled Newton's iteration on
    its reused Jacobian stops contracting in some steps, which it then redoes from the
    predictor with the Jacobian refreshed at every iterate (``timestep.coupled.Stepper``;
    without that the run stopped at t = 0.109 s)."""
    text = (PULSE.replace("t_end = 1.2", "t_end = 0.12").replace("n_modes = 6", "n_modes = 4"))
    changes, retries = [], []
    for dt in (2e-3, 1e-3, 5e-4):
        path = write_scene(tmp_path, text.format(dt=dt, A=A, T=T), name=f"pulse{dt}.toml")
        opts = RunOptions(model="nl", out=tmp_path / f"nl{dt}", plots=False, quiet=True,
                          model_options={"modal_derivatives": 2})
        result = models.run(load_scene(path), opts)
        assert result.status == 0, result.summary["reason"]
        cols, data = result.columns, result.history
        after = data[:, 0] >= T
        H3 = data[after, 1 + cols.index("system.H3")]
        rate = data[after, 1 + cols.index("hub.theta_dot")]
        assert rate.max() - rate.min() > 0.01 * rate.mean(), "no momentum exchange to test"
        np.testing.assert_allclose(H3, IMPULSE, rtol=1e-5 if dt > 1e-3 else 3e-6)
        changes.append((result.summary["angular_momentum"]["max_relative_change"],
                        result.summary["energy"]["max_relative_change"]))
        retries.append(result.summary["integration"]["beam"]["newton_retries"])
    (H_2, E_2), (H_coarse, E_coarse), (H_fine, E_fine) = changes
    assert H_coarse < 2e-6 and H_fine < 0.35 * H_coarse, changes
    assert 0.2 < H_coarse / H_2 < 0.35, changes          # dt^2 from 2 ms on
    assert E_fine < 0.25 * E_coarse and E_fine < 1e-4 and E_coarse < 0.25 * E_2, changes
    assert retries[0] > 0, retries                        # the 2 ms run needed the retries
