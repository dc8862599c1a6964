"""Modal analysis against published and textbook values (../shared/reference)."""

import json

import numpy as np
import pytest

from conftest import beam_scene, run_cli, write_scene

BETA_L2 = np.array([3.5160, 22.0345, 61.6972])
FV16_HZ = np.array([0.421, 1.029, 2.582, 3.306, 3.753, 6.555])


def modes_json(path, env, n, mpi=0):
    result = run_cli(["modes", path, "--n", n, "--json"], env, mpi=mpi)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)["panels"]


def test_slender_panel_matches_euler_bernoulli_both_directions(tmp_path, cache_env):
    L, W, H, E, rho = 1.0, 0.02, 0.01, 2e11, 7800.0   # length/width = 50
    path = write_scene(tmp_path, beam_scene(L, W, H, nx=40, E=E, rho=rho))
    f = np.array(modes_json(path, cache_env, 8)["beam"]["frequencies_hz"]) * 2 * np.pi
    rho_a = rho * W * H
    flap = BETA_L2[:2] * np.sqrt(E * W * H ** 3 / 12 / (rho_a * L ** 4))   # bending along x3
    chord = BETA_L2[:2] * np.sqrt(E * H * W ** 3 / 12 / (rho_a * L ** 4))  # bending along x2
    expected = np.sort(np.concatenate([flap, chord]))
    # the first four FE modes are these four bending modes (torsion comes later)
    np.testing.assert_allclose(f[:4], expected, rtol=5e-3)


def fv16_scene(n):
    return f"""
    name = "fv16"
    t_end = 1.0
    [materials.steel]
    E = 2e11
    nu = 0.3
    rho = 8000.0
    [frames.base]
    [panels.plate]
    frame = "base"
    length = 10.0
    width = 10.0
    thickness = 0.05
    material = "steel"
    mesh = {{nx = {n}, ny = {n}, layers = 1, order = 2}}
    """


def test_nafems_fv16_and_mesh_convergence(tmp_path, cache_env):
    """FV16's published targets (converged plate values lie ~0.5 % below them) within
    1.5 % on 13 x 13, and refinement converging to a Kirchhoff plate (Ritz, written in
    the tests; the 3D plate at t / L = 5e-3 equals it to ~(t/L)^2): within 0.5 % on
    13 x 13, and every mode closer there than on 4 x 4."""
    import kirchhoff_ritz

    kirchhoff = kirchhoff_ritz.frequencies(10.0, 10.0, 0.05, 2e11, 0.3, 8000.0, 6) / (2 * np.pi)
    errors, published = [], []
    for n in (4, 8, 13):
        path = write_scene(tmp_path, fv16_scene(n), f"fv16_{n}.toml")
        f = np.array(modes_json(path, cache_env, 6)["plate"]["frequencies_hz"])
        errors.append(np.abs(f / kirchhoff - 1))
        published.append(np.abs(f / FV16_HZ - 1))
    assert np.all(published[-1] < 0.015), published[-1]
    assert np.all(errors[-1] < 5e-3), errors
    assert np.all(errors[-1] < errors[0]), errors


@pytest.mark.mpi
def test_modes_under_mpirun_match_serial(tmp_path, cache_env):
    # a well-conditioned panel: for thin plates (K's condition number ~ 1e12) the round-off
    # of a different summation order alone moves the eigenvalues by ~1e-7
    path = write_scene(tmp_path, beam_scene(length=0.5, width=0.04, thickness=0.02, nx=12, ny=2, layers=2))
    serial = modes_json(path, cache_env, 6)["beam"]
    parallel = modes_json(path, cache_env, 6, mpi=2)["beam"]
    assert parallel["n_dofs"] == serial["n_dofs"]
    np.testing.assert_allclose(parallel["frequencies_hz"], serial["frequencies_hz"], rtol=1e-8)
