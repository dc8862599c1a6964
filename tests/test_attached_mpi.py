"""Point masses and applied loads under ``mpirun -n 2`` (issue 19): the shipped plate with a
cutout, spun up about its x2 axis, carrying a point mass bonded over much of its middle
(its region straddles the two ranks' cells), a second one on a bracket beyond the tip, a
point force, a pressure on the drawn `tip` face group and a traction on the `hole`: the
histories of `kg` (modes, each load's static solve and K_G, the projections, all in
parallel) and of `full` (the masses' dense blocks and the loads in the parallel residual
and Jacobian) equal the serial ones to round-off (kg) and to Newton's tolerance (full)."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import ROOT, run_cli, write_scene

PLATE = ROOT / "meshes" / "plate_with_cutout.geo"
SCENE = f"""
name = "attached_mpi"
t_end = 0.1
dt = 0.005
output_dt = 0.005
[materials.al]
E = 7e10
nu = 0.3
rho = 2700.0
[frames.hub]
hinge = {{axis = [0, 1, 0], rate = "spinup(3, 0.1)"}}
[panels.p]
frame = "hub"
geometry = "{PLATE}"
clamp = "root"
thickness = 0.01
material = "al"
mesh = {{size = 0.2, order = 2}}
n_modes = 4
monitors = {{tip = [1.0, 0.25, 0.0], mid = [0.3, -0.2, 0.0]}}
[panels.p.masses.ballast]
at = [0.5, 0.0, 0.005]
mass = 3.0
radius = 0.15
inertia = [[0.02, 0, 0], [0, 0.03, 0], [0, 0, 0.04]]
[panels.p.masses.sensor]
at = [1.05, -0.2, 0.0]
mass = 0.5
radius = 0.12
[panels.p.applied.thruster]
at = [0.9, 0.2, 0.0]
force = ["0", "0.5*ramp(1, 0.05)", "-2*ramp(1, 0.05)"]
radius = 0.1
[panels.p.applied.wind]
on = "tip"
pressure = "300*sin(40*t)"
[panels.p.applied.rim]
on = "hole"
traction = ["0", "0", "50*ramp(1, 0.08)"]
"""


def histories(tmp_path, cache_env, model: str) -> dict:
    path = write_scene(tmp_path, SCENE)
    out = {}
    for label, mpi in (("serial", 0), ("mpi", 2)):
        r = run_cli(["run", path, "--model", model, "--no-cache", "--no-plots", "--out",
                     tmp_path / f"{model}-{label}", "--json"], cache_env, mpi=mpi)
        assert r.returncode == 0, r.stderr
        with open(tmp_path / f"{model}-{label}" / "history.csv") as fh:
            cols = fh.readline().strip().split(",")
        out[label] = (cols, np.loadtxt(tmp_path / f"{model}-{label}" / "history.csv",
                                       delimiter=",", skiprows=1))
    assert out["serial"][0] == out["mpi"][0]
    assert out["serial"][1].shape == out["mpi"][1].shape
    return out


def unit_columns(cols: list, unit: str) -> list:
    from flexdyn.columns import UNITS, column_quantity

    return [i for i, c in enumerate(cols) if i and UNITS[column_quantity(c)] == unit]


@pytest.mark.mpi
def test_kg_with_masses_and_loads_under_mpirun(tmp_path, cache_env):
    runs = histories(tmp_path, cache_env, "kg")
    cols, serial = runs["serial"]
    parallel = runs["mpi"][1]
    for unit in ("m", "N", "N m"):
        j = unit_columns(cols, unit)
        scale = np.abs(serial[:, j]).max()
        assert scale > 0, unit
        np.testing.assert_allclose(parallel[:, j], serial[:, j], rtol=0, atol=1e-8 * scale,
                                   err_msg=unit)


@pytest.mark.mpi
def test_full_with_masses_and_loads_under_mpirun(tmp_path, cache_env):
    """Newton stops at 1e-8 of u: the displacements agree to that, the clamp loads (the
    stiffness forces at the clamp) to its amplification, as in test_full's mpirun test."""
    runs = histories(tmp_path, cache_env, "full")
    cols, serial = runs["serial"]
    parallel = runs["mpi"][1]
    for unit, tol in (("m", 1e-8), ("N", 2e-5), ("N m", 2e-5)):
        j = unit_columns(cols, unit)
        scale = np.abs(serial[:, j]).max()
        assert scale > 0, unit
        np.testing.assert_allclose(parallel[:, j], serial[:, j], rtol=1e-8, atol=tol * scale,
                                   err_msg=unit)
