"""The full model under a torque-driven hinge (FORMULATION.md section 10): the hinge's
acceleration bordered onto the finite-element system. Against the modal model on the same
mesh (a hub set turning by a torque pulse, its beam vibrating), against mechanics (the
angular momentum about the axis equals the pulse's impulse and then stays, the energy
stays), serial against ``mpirun -n 2``; with a tip mass and a point force on the beam."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import column as col, run_cli, run_stable as run, write_scene
from flexdyn.output import read_history

PULSE = """
name = "pulse"
t_end = 0.3
dt = 2e-3
output_dt = 0.01
rho_inf = 1.0
[materials.al]
E = 7e10
nu = 0.3
rho = 2700.0
[frames.hub]
mass = 5.0
inertia = [[1.0, 0, 0], [0, 1.0, 0], [0, 0, 0.2]]
hinge = {axis = [0, 0, 1], torque = "where(t < 0.2, 0.5, 0)"}
[panels.beam]
frame = "hub"
origin = [0.1, 0, 0]
length = 1.0
width = 0.05
thickness = 0.02
material = "al"
mesh = {nx = 8, ny = 1, layers = 1, order = 2}
monitors = {tip = [1.0, 0.0, 0.0]}
n_modes = 4
"""




@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("pulse")
    path = write_scene(tmp, PULSE)
    return path, {m: run(path, m, tmp / m) for m in ("kg", "full")}


def test_full_against_kg_and_mechanics(runs):
    """The hub's rate within 0.2 % of its peak of kg's (the pulse ends at 0.2 s, 0.1 N m s),
    the tip's in-plane deflection within 3 %; H3 = 0.1 after the pulse, constant."""
    _, res = runs
    kg, full = res["kg"], res["full"]
    for name, tol in (("hub.theta_dot", 2e-3), ("beam.tip.u2", 3e-2), ("hub.theta", 2e-3)):
        a, b = col(kg, name), col(full, name)
        assert np.abs(a - b).max() < tol * np.abs(b).max(), name
    np.testing.assert_allclose(col(full, "hub.torque")[:20], 0.5, rtol=1e-9)
    t = full.history[:, 0]
    H3 = col(full, "system.H3")[t >= 0.2 + 1e-9]
    np.testing.assert_allclose(H3, 0.1, rtol=1e-8)
    assert full.summary["energy"]["max_relative_change"] < 1e-8
    assert full.summary["newton"]["jacobian_factorizations"] <= 3


def test_full_under_mpirun(runs, cache_env, tmp_path):
    path, res = runs
    r = run_cli(["--quiet", "run", path, "--model", "full", "--out", tmp_path / "mpi"],
                cache_env, mpi=2, timeout=300)
    assert r.returncode == 0, r.stderr
    columns, data = read_history(tmp_path / "mpi" / "history.csv")
    serial = res["full"].history
    for name in ("hub.theta_dot", "beam.tip.u2", "system.H3"):
        j = 1 + columns.index(name)
        assert np.abs(data[:, j] - serial[:, j]).max() <= 1e-8 * np.abs(serial[:, j]).max()


# the pulse's hub with a 0.5 kg tip mass on its beam and a point force (2 N in plane,
# 0.5 N out of it) at 0.9 m for 0.1 s (FORMULATION.md section 12)
ATTACHED = PULSE + """
masses = {tip = {at = [1.0, 0, 0], mass = 0.5, radius = 0.1}}
applied = {push = {at = [0.9, 0, 0], force = ["0", "2*where(t < 0.1, 1, 0)", "0.5*where(t < 0.1, 1, 0)"], radius = 0.1}}
"""


def test_full_against_kg_with_a_tip_mass_and_a_force(tmp_path):
    """Their loads on the hub in full's bordered Newton (``full_loads.AttachedLoad``)
    against kg's (the reduced clamp-load operators with the masses and the loads'
    static corrections): measured rate 1.3e-3, theta 4e-6, tip u2 1.25e-2 of their
    peaks; H3 after the torque = the impulses' moment, 0.1 + 2 N x 1.0 m x 0.1 s (the arm
    deflects by 1e-5), within 1.4e-9 of kg's."""
    path = write_scene(tmp_path, ATTACHED)
    kg, full = (run(path, m, tmp_path / m) for m in ("kg", "full"))
    for name, tol in (("hub.theta_dot", 5e-3), ("hub.theta", 1e-4), ("beam.tip.u2", 3e-2)):
        a, b = col(kg, name), col(full, name)
        assert np.abs(a - b).max() < tol * np.abs(b).max(), name
    after = full.history[:, 0] >= 0.2 + 1e-9
    H3, H3_kg = col(full, "system.H3")[after], col(kg, "system.H3")[after]
    np.testing.assert_allclose(H3, 0.3, rtol=1e-4)
    np.testing.assert_allclose(H3, H3_kg, rtol=1e-8)


def test_attached_load_is_their_clamp_load(tmp_path):
    """``AttachedLoad`` (minus the residual's share in the rigid virtual displacement)
    against the masses' ``RigidBody.clamp_load`` and the loads' rigid and arm terms at a
    deformed, moving state; its gradient against differences."""
    from flexdyn.fem.attachments import motion_of
    from flexdyn.input.scene import load_scene
    from flexdyn.fem.modes import build_panel_model
    from flexdyn.models.full_loads import AttachedLoad
    from flexdyn.models.full_steps import PanelStepper
    from flexdyn.timestep.alpha import GeneralizedAlpha

    scene = load_scene(write_scene(tmp_path, ATTACHED))
    model = build_panel_model(scene.panels["beam"], solver="direct")
    st = PanelStepper(model, GeneralizedAlpha.from_rho_inf(0.9))
    p, rng = st.problem, np.random.default_rng(3)
    n = len(p.um.x.array)
    X = model.V.tabulate_dof_coordinates()[:, :1].repeat(3, axis=1).ravel()[:n]
    fields = [1e-2 * X * rng.standard_normal(n) for _ in range(3)]   # zero at the clamp
    p.set_step(np.concatenate([[0.1, -0.2, 0.3, 0.4, 0.5, -0.6, 0.7, 0.2, 1.1], [2.0, 0.5]]),
               2e-3)
    motion, f = motion_of(p.motion), p.loads_now
    att, load = p.attached.att, AttachedLoad(p)
    body, units = att.bodies[0], att.loads
    y = [body.region.values_of(x) for x in fields]
    vec = p.um.vector.duplicate()
    vec.array[:] = fields[0]
    expected = body.clamp_load(motion, y[0], y[1], y[2])
    for fl, unit in zip(f, units):
        expected = expected + fl * (unit.rigid + unit.arm([vec])[:, 0])
    w = rng.standard_normal(6)
    assert load.value(tuple(fields), w) == pytest.approx(w @ expected, rel=1e-12)
    grad = vec.duplicate()
    grad.set(0.0)
    load.add_gradient(grad, tuple(fields), w, 0.0, 0.0)       # d/du at fixed rates
    du = 1e-3 * X * rng.standard_normal(n)
    plus, minus = ((fields[0] + s * du, fields[1], fields[2]) for s in (1, -1))
    change = 0.5 * (load.value(plus, w) - load.value(minus, w))   # exact: quadratic in u
    assert grad.array @ du == pytest.approx(change, rel=1e-9)
