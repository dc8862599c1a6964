"""The iterative linear solver (Krylov + BoomerAMG, ``compat.linear_solver``) against the
direct one (MUMPS): the full model's Newton steps, static and modal solves agree to the
solvers' tolerances, serially and under ``mpirun -n 2``; a solve that does not converge
says so instead of returning a wrong answer.

Run under MPI directly: ``mpirun -n 2 python tests/test_solvers.py`` prints the largest
differences as JSON.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI
from petsc4py import PETSc

sys.path.insert(0, str(Path(__file__).resolve().parent))
from conftest import beam_scene, write_scene  # noqa: E402

from flexdyn.fem import compat  # noqa: E402
from flexdyn.kinematics.motion import motion_at  # noqa: E402
from flexdyn.timestep.alpha import GeneralizedAlpha  # noqa: E402
from flexdyn.fem.modes import build_panel_model, solve_modes  # noqa: E402
from flexdyn.input.scene import load_scene  # noqa: E402
from flexdyn.models.full_steps import PanelStepper  # noqa: E402

# a chunky block (thickness / length = 0.1), on which CG + BoomerAMG converges on K_e
BLOCK = dict(length=1.0, width=0.2, thickness=0.1, nx=8, ny=2, layers=2)
# a thin plate like the paper's (2 mm), coarse; spun at 4 rad/s from rest
PLATE = dict(length=2.0, width=1.2, thickness=0.002, nx=6, ny=4, layers=1, E=7e10,
             rho=2766.0, rate="4", axis=(0, 1, 0))


def _model(directory, solver="auto", **panel):
    """The panel as a one-panel scene (written by rank 0) and its model on all ranks."""
    comm = MPI.COMM_WORLD
    path = Path(directory) / "scene.toml"
    if comm.rank == 0:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_scene(path.parent, beam_scene(**panel))
    comm.Barrier()
    scene = load_scene(path)
    return scene, build_panel_model(scene.panels["beam"], comm, solver)


def _max_rel_diff(a: np.ndarray, b: np.ndarray, comm) -> float:
    """max |a - b| / max |b| over all ranks."""
    num = comm.allreduce(float(np.abs(a - b).max(initial=0.0)), op=MPI.MAX)
    den = comm.allreduce(float(np.abs(b).max(initial=0.0)), op=MPI.MAX)
    return num / den


def _solve(A, V, b, method, kind):
    ksp = compat.linear_solver(A, V, method, kind)
    x = b.duplicate()
    ksp.solve(b, x)
    its = ksp.getIterationNumber()
    ksp.destroy()
    return x, its


def static_differences(directory) -> dict:
    """K_e u = M g and M a = M g (a uniform acceleration g), direct against iterative."""
    _, model = _model(directory, **BLOCK)
    g, b = model.M.createVecRight(), model.M.createVecRight()
    g.array.reshape(-1, 3)[:] = [0.3, 0.2, 1.0]
    model.M.mult(g, b)
    compat.zero_constrained(b, model.bcs)
    # the mass matrix the full model's initial acceleration solves (1 on clamped rows)
    mass = compat.assemble_matrix(compat.compile_form(model.forms.mass()), model.bcs, 1.0)
    out = {}
    for kind, A in (("stiffness", model.K), ("mass", mass)):
        ref, _ = _solve(A, model.V, b, "direct", kind)
        x, its = _solve(A, model.V, b, "iterative", kind)
        out[kind] = _max_rel_diff(x.array, ref.array, model.comm)
        out[f"{kind}_iterations"] = its
    return out


def _steps(scene, model, n: int) -> tuple:
    """n full-model steps (dt = 1e-3) with the Newton and mass solves of ``model.solver``."""
    st = PanelStepper(model, GeneralizedAlpha.from_rho_inf(scene.rho_inf))
    st.initial_acceleration(motion_at(scene, st.panel, 0.0)[0])
    for k in range(n):
        st.advance(k * 1e-3, 1e-3, None, scene)
    return (st.u.x.array.copy(), st.v.x.array.copy(), st.a.x.array.copy(),
            st.newton.method, st.stats.krylov_iterations)


def newton_differences(directory, n: int = 4) -> dict:
    scene, direct = _model(Path(directory) / "direct", "direct", **PLATE)
    _, iterative = _model(Path(directory) / "iterative", "iterative", **PLATE)
    ref = _steps(scene, direct, n)
    it = _steps(scene, iterative, n)
    out = {name: _max_rel_diff(it[i], ref[i], direct.comm) for i, name in enumerate("uva")}
    out.update(methods=[ref[3], it[3]], krylov_iterations=[ref[4], it[4]])
    return out


def test_static_and_mass_solves_agree(tmp_path):
    d = static_differences(tmp_path)
    assert d["stiffness_iterations"] > 1 and d["mass_iterations"] > 1  # really iterative
    assert d["stiffness"] < 1e-8
    assert d["mass"] < 1e-10


def test_newton_steps_agree(tmp_path):
    d = newton_differences(tmp_path)
    assert d["methods"] == ["direct", "iterative"]
    assert d["krylov_iterations"][0] == 0 and d["krylov_iterations"][1] > 4  # really iterative
    # Newton stops at |du| <= 1e-8 |u|; v and a carry it divided by dt and dt^2
    assert d["u"] < 1e-6
    assert d["v"] < 1e-5
    assert d["a"] < 1e-5


def test_modal_solve_agrees(tmp_path):
    """modes.solve_modes with the shift-invert solve of either method (``model.solver``)."""
    lam, vecs = {}, {}
    for method in ("direct", "iterative"):
        _, model = _model(tmp_path / method, method, **BLOCK)
        modes = solve_modes(model, 4)
        assert compat.choose_solver(model.V, model.solver, "stiffness") == method
        lam[method], vecs[method] = modes.eigenvalues, modes.vectors
    np.testing.assert_allclose(lam["iterative"], lam["direct"], rtol=1e-8)
    for a, b in zip(vecs["iterative"], vecs["direct"]):   # signs fixed by modes.fix_sign
        assert _max_rel_diff(a.array, b.array, MPI.COMM_WORLD) < 1e-5


def test_full_runs_agree(tmp_path):
    """A coarse full-model run of the thin plate through the run driver: --solver iterative
    gives the direct run's history to the Newton tolerance, and says which it used."""
    from flexdyn import models
    from flexdyn.models.driver import RunOptions

    scene, _ = _model(tmp_path, **PLATE)
    runs = {}
    for method in ("direct", "iterative"):
        opts = RunOptions(model="full", dt=2e-3, t_end=0.02, out=tmp_path / method,
                          plots=False, quiet=True, solver=method)
        runs[method] = models.run(scene, opts)
        assert runs[method].status == 0
        assert runs[method].summary["linear_solver"] == {"beam": method}
    it, ref = runs["iterative"].history, runs["direct"].history
    assert np.isfinite(ref).all() and np.abs(ref[-1, 1:]).max() > 0
    assert _max_rel_diff(it, ref, MPI.COMM_WORLD) < 1e-6
    assert runs["iterative"].summary["newton"]["per_panel"]["beam"]["krylov_iterations"] > 10


def test_thin_panel_modal_solve_fails_clearly(tmp_path):
    """The iterative shift-invert solve of a 2 mm plate's K_e does not converge: a
    NumericalError naming the panel and the way out, not a wrong spectrum."""
    from flexdyn.errors import NumericalError

    _, model = _model(tmp_path, "iterative", **PLATE)
    opts = PETSc.Options()
    opts.setValue("flexdyn_modes_ksp_max_it", 100)
    try:
        with pytest.raises(NumericalError, match="--solver direct") as exc:
            solve_modes(model, 2)
    finally:
        opts.delValue("flexdyn_modes_ksp_max_it")
    assert "beam" in str(exc.value)


def test_thin_panel_stiffness_solve_reports_non_convergence(tmp_path):
    """K_e of a 2 mm plate (condition number ~1e12) defeats the multigrid: the iterative
    solve raises (PETSc error 91, not converged) instead of returning a wrong field."""
    _, model = _model(tmp_path, **PLATE)
    b = model.M.createVecRight()
    b.set(1.0)
    compat.zero_constrained(b, model.bcs)
    opts = PETSc.Options()
    opts.setValue("flexdyn_stiffness_ksp_max_it", 100)
    try:
        with pytest.raises(PETSc.Error) as exc:
            _solve(model.K, model.V, b, "iterative", "stiffness")
    finally:
        opts.delValue("flexdyn_stiffness_ksp_max_it")
    assert exc.value.ierr == 91


def test_auto_factorizes_what_fits(tmp_path, monkeypatch):
    _, model = _model(tmp_path, **BLOCK)
    factor = compat.DIRECT_BYTES_PER_DOF * model.n_dofs / compat.DIRECT_MEMORY_FRACTION
    monkeypatch.setattr(compat, "available_memory", lambda: 1.01 * factor)
    assert compat.choose_solver(model.V, "auto", "newton") == "direct"
    monkeypatch.setattr(compat, "available_memory", lambda: 0.99 * factor)
    assert compat.choose_solver(model.V, "auto", "newton") == "iterative"
    assert compat.choose_solver(model.V, "direct", "stiffness") == "direct"
    with pytest.raises(ValueError, match="unknown linear solver"):
        compat.choose_solver(model.V, "cholesky")


def test_agreement_under_mpirun(cache_env):
    out = subprocess.run(["mpirun", "-n", "2", "--oversubscribe", sys.executable, __file__],
                         env=cache_env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    d = json.loads(out.stdout.strip().splitlines()[-1])
    assert d["static"]["stiffness"] < 1e-8 and d["static"]["mass"] < 1e-10
    assert d["newton"]["methods"] == ["direct", "iterative"]
    assert d["newton"]["u"] < 1e-6 and d["newton"]["v"] < 1e-5 and d["newton"]["a"] < 1e-5


def test_iterative_run_under_mpirun_matches_serial_direct(tmp_path, cache_env):
    """``mpirun -n 2 flexdyn run --model full --solver iterative`` against the serial direct
    run: the same history (each unit against its own scale) and summary.json says so."""
    from conftest import run_cli

    from flexdyn.columns import UNITS, column_quantity
    from flexdyn.output import read_history

    path = write_scene(tmp_path, beam_scene(**PLATE))
    args = ["--quiet", "run", path, "--model", "full", "--dt", "2e-3", "--t-end", "0.02",
            "--no-plots"]
    serial = run_cli([*args, "--solver", "direct", "--out", tmp_path / "direct"], cache_env)
    parallel = run_cli([*args, "--solver", "iterative", "--out", tmp_path / "mpi"], cache_env,
                       mpi=2, timeout=300)
    assert serial.returncode == 0 and parallel.returncode == 0, parallel.stderr[-2000:]
    summary = json.loads((tmp_path / "mpi" / "summary.json").read_text())
    assert summary["linear_solver"] == {"beam": "iterative"} and summary["mpi_processes"] == 2
    cols, ref = read_history(tmp_path / "direct" / "history.csv")
    cols2, it = read_history(tmp_path / "mpi" / "history.csv")
    assert cols == cols2 and ref.shape == it.shape
    # the clamp loads are stiffness forces at the clamp: they carry Newton's tolerance on
    # u (1e-8) amplified, and the summation order of two ranks (as in test_full's mpirun test)
    for unit, tol in (("m", 1e-6), ("N", 1e-4), ("N m", 1e-4)):
        j = [1 + i for i, c in enumerate(cols) if UNITS[column_quantity(c)] == unit]
        scale = np.abs(ref[:, j]).max()
        assert scale > 0 and np.abs(it[:, j] - ref[:, j]).max() < tol * scale, unit


if __name__ == "__main__":
    comm = MPI.COMM_WORLD
    tmp = comm.bcast(tempfile.mkdtemp() if comm.rank == 0 else None, root=0)
    result = {"ranks": comm.size, "static": static_differences(Path(tmp) / "block"),
              "newton": newton_differences(Path(tmp) / "plate")}
    comm.Barrier()
    if comm.rank == 0:
        __import__("shutil").rmtree(tmp, ignore_errors=True)
        print(json.dumps(result))
