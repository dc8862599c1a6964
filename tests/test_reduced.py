"""Reduced model: operators, Campbell diagram and the spin-up beam, each against an
independent reference (mass, a 1D rotating-beam Ritz model, the published behaviour)."""

import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.linalg import eigh

from conftest import DEMOS, beam_scene, run_cli, write_scene
from flexdyn.models.modal_operators import SCALARS, reduced_operators
from flexdyn.input.scene import load_scene


def test_modal_mass_participation_approaches_panel_mass(tmp_path):
    scene = load_scene(write_scene(tmp_path, beam_scene(length=0.5, width=0.1, thickness=0.01,
                                                        nx=10, ny=2)))
    panel = scene.panels["beam"]
    mass = panel.material.rho * panel.length * panel.width * panel.thickness
    red = reduced_operators(panel, 24, ())
    totals = []
    for n in (2, 6, 12, 24):
        q = red.load[SCALARS.index("a3"), :n]      # -Phi^T M r_3 for a unit a_O,3
        totals.append(float(np.sum(q ** 2)))
    assert all(b >= a for a, b in zip(totals, totals[1:]))
    assert totals[0] > 0.55 * mass                 # first bending mode: ~61 % of the mass
    assert 0.9 * mass < totals[-1] <= mass * (1 + 1e-9)


def rotating_beam_ritz(EI, rho_a, L, Omega, n_terms=10):
    """Independent 1D Rayleigh-Ritz model of a cantilever spinning about an axis through its
    root (hub radius 0), bending out of the plane of rotation: w = sum c_j (x/L)^(j+1),
    centrifugal tension T(x) = rho A Omega^2 (L^2 - x^2) / 2."""
    x, w = np.polynomial.legendre.leggauss(40)
    x, w = 0.5 * L * (x + 1), 0.5 * L * w
    j = np.arange(2, n_terms + 2)
    s = x[:, None] / L
    f, df = s ** j, j * s ** (j - 1) / L
    d2f = j * (j - 1) * s ** (j - 2) / L ** 2
    T = rho_a * Omega ** 2 * (L ** 2 - x ** 2) / 2
    K = EI * (d2f * w[:, None]).T @ d2f + (df * (T * w)[:, None]).T @ df
    M = rho_a * (f * w[:, None]).T @ f
    return np.sqrt(eigh(K, M, eigvals_only=True))


def test_campbell_flapwise_and_chordwise_against_rotating_beam(tmp_path, cache_env):
    L, W, H, E, rho = 1.0, 0.02, 0.01, 2e11, 7800.0
    path = write_scene(tmp_path, beam_scene(L, W, H, nx=40, E=E, rho=rho))
    speeds = [0.0, 40.0, 80.0]
    result = run_cli(["campbell", path, "--panel", "beam", "--axis", "0,0,1",
                      "--speeds", "0:80:3", "--n", "12", "--json"], cache_env)
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert data["speeds"] == speeds and data["panel"] == "beam"
    rho_a = rho * W * H
    for Om, freqs in zip(speeds, data["frequencies_hz"]):
        fe = np.array(freqs) * 2 * np.pi
        flap = rotating_beam_ritz(E * W * H ** 3 / 12, rho_a, L, Om)[:2]
        # chordwise (in the plane of rotation): the flapwise law with the chordwise EI,
        # softened by Omega^2
        chord = np.sqrt(rotating_beam_ritz(E * H * W ** 3 / 12, rho_a, L, Om)[:2] ** 2 - Om ** 2)
        np.testing.assert_allclose(fe[:4], np.sort(np.concatenate([flap, chord])), rtol=6e-3)


def test_campbell_without_geometric_stiffness_diverges(tmp_path, cache_env):
    path = write_scene(tmp_path, beam_scene(1.0, 0.02, 0.01, nx=20))
    result = run_cli(["campbell", path, "--panel", "beam", "--axis", "0,0,1", "--speeds",
                      "0:150:4", "--n", "6", "--linear", "--json", "--plot", tmp_path / "c.png"],
                     cache_env)
    assert result.returncode == 0, result.stderr
    low = np.array(json.loads(result.stdout)["frequencies_hz"])[:, 0]
    assert low[0] > 0 and low[-1] < 0   # chordwise mode (103 rad/s) lost past Omega = 103
    assert (tmp_path / "c.png").stat().st_size > 1000


@pytest.fixture(scope="module")
def spinup_runs(tmp_path_factory, cache_env):
    out = tmp_path_factory.mktemp("spinup")
    scene = DEMOS / "spinup_beam" / "scene.toml"
    runs = {}
    for model in ("linear", "kg"):
        r = run_cli(["run", scene, "--model", model, "--out", out / model, "--json"], cache_env)
        runs[model] = (r, out / model)
    return runs


def test_spinup_beam_linear_model_is_reported_unstable(spinup_runs):
    result, out = spinup_runs["linear"]
    assert result.returncode == 3, result.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stable"] is False
    assert "no geometric stiffness" in summary["reason"] and "beam" in summary["reason"]
    assert summary["load_cases"] == {"beam": []}
    history = np.loadtxt(out / "history.csv", delimiter=",", skiprows=1)
    assert 11.0 < history[-1, 0] < 30.0          # kept up to the divergence
    assert np.isfinite(history).all()


def test_spinup_beam_kg_model_stays_bounded(spinup_runs):
    result, out = spinup_runs["kg"]
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["stable"] is True and summary["t_reached"] == pytest.approx(30.0)
    # only the scalars this motion excites: spin about x3 and its rate
    assert summary["load_cases"] == {"beam": ["alpha3", "w33"]}
    t, u2 = np.loadtxt(out / "history.csv", delimiter=",", skiprows=1, usecols=(0, 2)).T
    during = np.abs(u2[t <= 15]).max()
    after = np.abs(u2[t >= 17]).max()
    assert 0.1 < during < 1.0      # tenths of a metre during the spin-up
    assert 1e-4 < after < 2e-2     # millimetres after it
    assert (out / "plots" / "beam.png").exists()


def test_operators_are_cached(tmp_path, cache_env):
    path = write_scene(tmp_path, beam_scene(nx=8, rate="spinup(4, 1)", t_end=0.5))
    first = json.loads(run_cli(["run", path, "--out", tmp_path / "a", "--json"], cache_env).stdout)
    second = json.loads(run_cli(["run", path, "--out", tmp_path / "b", "--json"], cache_env).stdout)
    third = json.loads(run_cli(["run", path, "--out", tmp_path / "c", "--json", "--no-cache"],
                               cache_env).stdout)
    assert first["operators_from_cache"] == {"beam": False}
    assert second["operators_from_cache"] == {"beam": True}
    assert third["operators_from_cache"] == {"beam": False}
    assert first["peaks"] == second["peaks"]


def test_paper_demo_runs_end_to_end_coarse(tmp_path, cache_env):
    result = subprocess.run([sys.executable, str(DEMOS / "paper_two_plates" / "run_demo.py"),
                             "--coarse", "--out", str(tmp_path)], env=cache_env,
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout + result.stderr
    for model in ("linear", "kg"):
        summary = json.loads((tmp_path / model / "summary.json").read_text())
        assert set(summary["n_modes"]) == {"plate1", "plate2"}
        assert (tmp_path / model / "plots" / "plate1.png").exists()
    # plate 1 spins at 4 rad/s about an in-plane axis, above its first bending frequency
    # (2.65 rad/s): the conventional model must lose it, the K_G model must not
    linear = json.loads((tmp_path / "linear" / "summary.json").read_text())
    assert linear["stable"] is False and "plate1" in linear["reason"]
    assert "plots" in result.stdout


@pytest.mark.mpi
def test_reduced_offline_stage_under_mpirun_matches_serial(tmp_path, cache_env):
    """Modes, static solves and projections in parallel give the serial history; --json
    prints summary.json and nothing else (no terminal codes from numba at exit)."""
    text = beam_scene(length=0.5, width=0.04, thickness=0.02, nx=12, ny=2, layers=2,
                      rate="spinup(60, 0.4)", axis=(0, 0.3, 1), t_end=0.5, n_modes=6,
                      extra="output_dt = 0.01")
    path = write_scene(tmp_path, text.replace('frame = "hub"', 'frame = "hub"\norigin = [0.05, 0, 0]'))
    runs = {}
    for label, mpi in (("serial", 0), ("mpi", 2)):
        r = run_cli(["run", path, "--model", "kg", "--no-cache", "--out", tmp_path / label,
                     "--json"], cache_env, mpi=mpi)
        assert r.returncode == 0, r.stderr
        assert json.loads(r.stdout)["model"] == "kg"   # the whole of stdout is the JSON
        runs[label] = np.loadtxt(tmp_path / label / "history.csv", delimiter=",", skiprows=1)
    scale = np.abs(runs["serial"][:, 1:]).max()
    assert scale > 1e-5
    np.testing.assert_allclose(runs["mpi"], runs["serial"], rtol=0, atol=1e-8 * scale)


def test_campbell_gyroscopic_against_independent_quadratic_eigenproblem(tmp_path, cache_env):
    """--gyroscopic: at zero spin it equals the plain diagram; at spin it equals the
    frequencies of (lambda^2 + lambda Omega G + K) x = 0 solved here by scipy's
    generalized eigensolver on the same operators."""
    from scipy.linalg import eig

    path = write_scene(tmp_path, beam_scene(1.0, 0.02, 0.01, nx=20))
    args = ["campbell", path, "--panel", "beam", "--axis", "0,0,1", "--speeds", "0:90:3",
            "--n", "6", "--json"]
    plain = json.loads(run_cli(args, cache_env).stdout)["frequencies_hz"]
    gyro = json.loads(run_cli(args + ["--gyroscopic"], cache_env).stdout)["frequencies_hz"]
    np.testing.assert_allclose(gyro[0], plain[0], rtol=1e-9)
    panel = load_scene(path).panels["beam"]
    red = reduced_operators(panel, 6, ("w33",))
    n = red.n
    for Om, row in zip((45.0, 90.0), gyro[1:]):
        K = np.diag(red.eigenvalues) + Om ** 2 * (red.spin[2] + red.geometric[SCALARS.index("w33")])
        G = Om * red.gyroscopic[2]
        A = np.block([[np.zeros((n, n)), np.eye(n)], [-0.5 * (K + K.T), -G]])
        w = np.sort(np.abs(eig(A, right=False).imag))[::2][:n] / (2 * np.pi)
        np.testing.assert_allclose(row, w, rtol=1e-6)
        # Coriolis couples the in-plane modes only: flapwise (u3) frequencies are unchanged
        flap = [f for f in plain[1 + (Om == 90.0)] if any(abs(f - g) < 1e-9 * f for g in row)]
        assert len(flap) >= 2


def test_campbell_includes_hub_radius_stiffening(tmp_path, cache_env):
    """A panel off the spin axis (hub radius R) is stiffened by the extra tension
    rho A Omega^2 R (L - x): the 1D rotating-beam model with that tension predicts it."""
    L, W, H, E, rho, R = 1.0, 0.02, 0.01, 2e11, 7800.0, 1.0
    text = beam_scene(L, W, H, nx=30, E=E, rho=rho)
    path = write_scene(tmp_path, text.replace('frame = "hub"', f'frame = "hub"\norigin = [{R}, 0, 0]'))
    r = run_cli(["campbell", path, "--panel", "beam", "--axis", "0,0,1", "--speeds", "0:40:2",
                 "--n", "10", "--json"], cache_env)
    assert r.returncode == 0, r.stderr
    fe = np.array(json.loads(r.stdout)["frequencies_hz"][1]) * 2 * np.pi

    x, w = np.polynomial.legendre.leggauss(40)
    x, w = 0.5 * L * (x + 1), 0.5 * L * w
    j = np.arange(2, 12)
    s_ = x[:, None] / L
    f, df, d2f = s_ ** j, j * s_ ** (j - 1) / L, j * (j - 1) * s_ ** (j - 2) / L ** 2
    rho_a, Om = rho * W * H, 40.0
    T = rho_a * Om ** 2 * ((L ** 2 - x ** 2) / 2 + R * (L - x))
    M = rho_a * (f * w[:, None]).T @ f
    Kg = (df * (T * w)[:, None]).T @ df
    flap = np.sqrt(eigh(E * W * H ** 3 / 12 * (d2f * w[:, None]).T @ d2f + Kg, M, eigvals_only=True))
    np.testing.assert_allclose(fe[0], flap[0], rtol=6e-3)


FE_STACK = ("dolfinx", "petsc4py.PETSc", "slepc4py.SLEPc", "mpi4py.MPI", "gmsh", "ufl",
            "flexdyn.fem.compat", "flexdyn.fem.forms")


def test_cached_operator_load_imports_no_finite_element_stack(tmp_path, cache_env):
    """A cache hit of the kg and nl operators (reduce.reduced_operators,
    nlbasis.nonlinear_operators) in a fresh serial process loads neither DOLFINx, PETSc,
    gmsh nor mpi4py, and gives the operators the finite-element stage wrote."""
    from flexdyn.models.nl_basis import BasisOptions, nonlinear_operators

    path = write_scene(tmp_path, beam_scene(nx=6, rate="spinup(4, 1)", t_end=0.5, n_modes=4))
    panel = load_scene(path).panels["beam"]
    options = BasisOptions(modal_derivatives=2)
    red = reduced_operators(panel, 4, ("w33",), cache_dir=tmp_path / "ops")
    basis = nonlinear_operators(panel, 4, ("w33",), options, cache_dir=tmp_path / "ops")
    assert not red.from_cache and not basis.from_cache
    script = f"""
import sys
import numpy as np
from pathlib import Path
from flexdyn.input.scene import load_scene
from flexdyn.models.modal_operators import reduced_operators
from flexdyn.models.nl_basis import BasisOptions, nonlinear_operators
panel = load_scene({str(path)!r}).panels["beam"]
ops = Path({str(tmp_path / "ops")!r})
red = reduced_operators(panel, 4, ("w33",), cache_dir=ops)
basis = nonlinear_operators(panel, 4, ("w33",), BasisOptions(modal_derivatives=2), cache_dir=ops)
assert red.from_cache and basis.from_cache
np.save(sys.argv[1], np.concatenate([red.eigenvalues, red.geometric[8].ravel(),
                                     basis.cubic.ravel()]))
print(",".join(m for m in {FE_STACK!r} if m in sys.modules))
"""
    env = {k: v for k, v in cache_env.items()
           if k not in ("OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMI_RANK", "PMIX_RANK",
                        "MPI_LOCALNRANKS", "FLEXDYN_MPI")}
    out = subprocess.run([sys.executable, "-c", script, str(tmp_path / "loaded.npy")], env=env,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == ""
    expected = np.concatenate([red.eigenvalues, red.geometric[8].ravel(), basis.cubic.ravel()])
    np.testing.assert_array_equal(np.load(tmp_path / "loaded.npy"), expected)
    assert np.abs(red.geometric[8]).max() > 0            # K_G of w33 was really computed
