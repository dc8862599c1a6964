"""A free-floating root body carrying flexible panels (FORMULATION.md section 10), against
mechanics written in the test: Newton's second law for the centre of mass of a symmetric
spacecraft pushed by a constant force, and the conservation of the total angular momentum
(all three ground components) of a tumbling one after a torque pulse, its change during the
pulse being the pulse's impulse; the drift falls with the step like the integrator's error;
the reduced model against the full one on the same tumble."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import column as col, run_stable as run, write_scene

TUMBLE = """
name = "tumble"
t_end = {t_end}
dt = {dt}
output_dt = 0.01
rho_inf = 1.0
[materials.al]
E = 7e10
nu = 0.3
rho = 2700.0
[frames.bus]
mass = 20.0
inertia = [[1.0, 0.1, 0], [0.1, 1.5, 0], [0, 0, 2.0]]
free = {{omega0 = [0.5, -0.3, 1.0], torque = ["where(t < 0.1, 2, 0)", "0", "0"]}}
[panels.wing]
frame = "bus"
origin = [0.3, 0, 0]
length = 0.8
width = 0.1
thickness = 0.005
material = "al"
mesh = {{nx = 8, ny = 2, layers = 1, order = 2}}
monitors = {{tip = [0.8, 0.0, 0.0]}}
n_modes = 6
"""

PUSH = """
name = "push"
t_end = 0.5
dt = 2e-3
output_dt = 0.01
[materials.stiff]
E = 1e13
nu = 0.3
rho = 2000.0
[frames.bus]
mass = 30.0
inertia = [[2.0, 0, 0], [0, 2.0, 0], [0, 0, 2.0]]
free = {{force = ["{F}", "0", "0"]}}
[panels.left]
frame = "bus"
origin = [-0.2, 0, 0]
rotation = [[-1, 0, 0], [0, -1, 0], [0, 0, 1]]
length = 0.6
width = 0.05
thickness = 0.02
material = "stiff"
mesh = {{nx = 4, ny = 1, layers = 1, order = 2}}
n_modes = 4
[panels.right]
frame = "bus"
origin = [0.2, 0, 0]
length = 0.6
width = 0.05
thickness = 0.02
material = "stiff"
mesh = {{nx = 4, ny = 1, layers = 1, order = 2}}
n_modes = 4
"""




def rotations(result, frame):
    q = np.column_stack([col(result, f"{frame}.q{k}") for k in range(4)])
    w, x, y, z = q.T
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                     np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                     np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)],
                    axis=1)


def test_push_accelerates_centre_of_mass(tmp_path):
    """Symmetric wings, a constant force along them at the bus's centre: no rotation, the
    origin (the centre of mass) at x = F t^2 / (2 M), M the bus's and the wings' mass."""
    F = 12.0
    M = 30.0 + 2 * 2000.0 * 0.6 * 0.05 * 0.02
    result = run(write_scene(tmp_path, PUSH.format(F=F)), "kg", tmp_path / "push")
    t = result.history[:, 0]
    np.testing.assert_allclose(col(result, "bus.x1"), F * t * t / (2 * M), rtol=1e-6,
                               atol=1e-12)
    np.testing.assert_allclose(col(result, "bus.v1"), F * t / M, rtol=1e-6, atol=1e-12)
    assert np.abs(col(result, "bus.omega3")).max() < 1e-9


@pytest.mark.parametrize("model", ("kg", "nl"))
def test_tumble_conserves_angular_momentum(model, tmp_path):
    """After the pulse every ground component of H is constant, to 5e-7 of |H| at dt = 2 ms (1.2e-7 measured),
    the change falling about as dt^2 at dt = 1 ms (generalized-alpha conserves it to its
    accuracy); the change during the pulse is int R T dt (R from the recorded attitude)."""
    drifts = []
    for dt in (2e-3, 1e-3):
        path = write_scene(tmp_path, TUMBLE.format(t_end=0.6, dt=dt), name=f"tumble{dt}.toml")
        result = run(path, model, tmp_path / f"{model}{dt}")
        t = result.history[:, 0]
        H = np.column_stack([col(result, f"system.H{k}") for k in (1, 2, 3)])
        assert np.abs(col(result, "wing.tip.u3")).max() > 1e-4, "the wing does not deflect"
        record = result.summary["angular_momentum"]
        assert t[record["from_row"]] == pytest.approx(0.11, abs=0.011)
        drifts.append(record["max_relative_change"])
        # the energy to the models' order in q (their inertia is second order in q, their
        # carrier's equations first: 1.6e-8 measured)
        assert result.summary["energy"]["max_relative_change"] < 1e-7
        pulse = t <= 0.1 + 1e-9
        R = rotations(result, "bus")[pulse]
        impulse = np.trapz(R[:, :, 0] * 2.0, t[pulse], axis=0)      # T = (2, 0, 0) body
        np.testing.assert_allclose(H[record["from_row"]] - H[0], impulse,
                                   atol=2e-3 * np.linalg.norm(impulse))
    assert drifts[0] < 5e-7, drifts
    assert drifts[1] < 0.35 * drifts[0], drifts


def test_tumble_reduced_against_full(tmp_path):
    """kg against the full model on the same tumble and mesh: the body rates within 1e-4 of
    their peak, the tip deflection within 1 %."""
    path = write_scene(tmp_path, TUMBLE.format(t_end=0.4, dt=2e-3))
    kg, full = (run(path, m, tmp_path / m) for m in ("kg", "full"))
    for k in (1, 2, 3):
        a, b = col(kg, f"bus.omega{k}"), col(full, f"bus.omega{k}")
        assert np.abs(a - b).max() < 1e-4 * np.abs(b).max(), k
    a, b = col(kg, "wing.tip.u3"), col(full, "wing.tip.u3")
    assert np.abs(a - b).max() < 1e-2 * np.abs(b).max()
