"""The full model under a torque-driven hinge (FORMULATION.md section 10): the hinge's
acceleration bordered onto the finite-element system. Against the modal model on the same
mesh (a hub set turning by a torque pulse, its beam vibrating), against mechanics (the
angular momentum about the axis equals the pulse's impulse and then stays, the energy
stays), serial against ``mpirun -n 2``, and what it refuses (exit 2)."""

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


def test_full_refuses_what_it_cannot_do(runs, cache_env, tmp_path):
    path, _ = runs
    r = run_cli(["run", path, "--model", "full", "--rtol", "1e-4", "--out", tmp_path / "r"],
                cache_env)
    assert r.returncode == 2 and "fixed steps only" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
