"""The full-order nonlinear model against the reduced model, a static analytic limit, and
itself (resume after a kill; mpirun against serial). Coarse meshes: each test < ~60 s."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
BEAM = ROOT / "demos" / "spinup_beam" / "scene.toml"


@pytest.fixture
def env(tmp_path, monkeypatch):
    """Private mesh and operator caches; the same variables for child processes."""
    monkeypatch.setenv("FLEXDYN_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("FLEXDYN_MESH_DIR", str(tmp_path / "meshes"))
    monkeypatch.setenv("OMPI_ALLOW_RUN_AS_ROOT", "1")
    monkeypatch.setenv("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
    return dict(os.environ)


def coarse_beam(tmp_path: Path, nx: int = 10) -> Path:
    """The spin-up beam scene with ``nx`` elements along its length."""
    text = BEAM.read_text().replace("nx = 20", f"nx = {nx}")
    path = tmp_path / "beam.toml"
    path.write_text(text)
    return path


def cli(*args, env=None, check=True, **kw):
    return subprocess.run([sys.executable, "-m", "flexdyn.cli", "--quiet", *map(str, args)],
                          cwd=ROOT, env=env, check=check, capture_output=True, text=True, **kw)


def history(directory: Path) -> tuple[list[str], np.ndarray]:
    from flexdyn.output import read_history

    return read_history(Path(directory) / "history.csv")


def column(directory: Path, name: str) -> tuple[np.ndarray, np.ndarray]:
    cols, data = history(directory)
    return data[:, 0], data[:, 1 + cols.index(name)]


def test_full_matches_kg_and_shows_axial_shortening(tmp_path, env):
    """Kane-Ryan-Banerjee spin-up through the peak deflection (t ~ 7 s): the full-order
    model and the reduced kg model agree on the in-plane tip deflection; only the full
    model shortens the tip axially, by about u2^2 / L (the cantilever's foreshortening)."""
    scene = coarse_beam(tmp_path)
    cli("run", scene, "--model", "full", "--t-end", 7.5, "--out", tmp_path / "full", "--no-plots",
        env=env)
    cli("run", scene, "--model", "kg", "--t-end", 7.5, "--out", tmp_path / "kg", "--no-plots",
        env=env)
    t_f, u2_f = column(tmp_path / "full", "beam.tip.u2")
    _, u1_f = column(tmp_path / "full", "beam.tip.u1")
    _, u2_r = column(tmp_path / "kg", "beam.tip.u2")
    _, u1_r = column(tmp_path / "kg", "beam.tip.u1")
    peak_f, peak_r = np.abs(u2_f).max(), np.abs(u2_r).max()
    assert peak_r > 0.2  # tenths of a metre during spin-up
    assert abs(peak_f - peak_r) / peak_r < 0.03
    i = np.argmax(np.abs(u2_f))
    L = 10.0
    assert u1_f[i] < 0
    shortening = -u1_f[i] * L / u2_f[i] ** 2  # 0.6 for the first cantilever mode shape
    assert 0.4 < shortening < 0.8, shortening
    assert np.abs(u1_r).max() < 1e-3 * np.abs(u1_f).max()


def test_slow_spinup_approaches_static_centrifugal_stretch(tmp_path, env):
    """A 1 m bar spun up smoothly to Omega = 50 rad/s over T = 1 s (slow against its
    in-plane bending and axial periods): afterwards the tip's axial stretch is the static
    centrifugal solution of a bar with hub radius 0, u1 = rho Omega^2 L^3 / (3 E)."""
    rho, E, Omega, L = 2700.0, 7.0e10, 50.0, 1.0
    scene = tmp_path / "bar.toml"
    scene.write_text(f"""
name = "spun_bar"
t_end = 1.2
dt = 0.002
output_dt = 0.01

[materials.al]
E = {E}
nu = 0.3
rho = {rho}

[frames.hub]
parent = "ground"
hinge = {{axis = [0, 0, 1], rate = "spinup({Omega}, 1)"}}

[panels.bar]
frame = "hub"
length = {L}
width = 0.05
thickness = 0.01
material = "al"
mesh = {{nx = 10, ny = 1, layers = 1, order = 2}}
monitors = {{tip = [{L}, 0.0, 0.0]}}
n_modes = 6
""")
    cli("run", scene, "--model", "full", "--out", tmp_path / "bar", "--no-plots", env=env)
    t, u1 = column(tmp_path / "bar", "bar.tip.u1")
    expected = rho * Omega ** 2 * L ** 3 / (3 * E)
    after = t >= 1.05
    assert np.all(np.abs(u1[after] - expected) < 0.03 * expected), (u1[after].min(),
                                                                     u1[after].max(), expected)


def _rows(path: Path) -> int:
    try:
        return max(0, len(path.read_text().splitlines()) - 1)
    except OSError:
        return 0


def test_resume_after_kill_reproduces_history(tmp_path, env):
    """SIGKILL a run once it has written rows and a checkpoint; --resume continues it to the
    very history of an uninterrupted run."""
    scene = coarse_beam(tmp_path)
    env = {**env, "FLEXDYN_CHECKPOINT_SECONDS": "0.3"}
    args = ["run", scene, "--model", "full", "--t-end", 6, "--dt", 0.005, "--no-plots"]
    cli(*args, "--out", tmp_path / "whole", env=env)
    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "flexdyn.cli", "--quiet", *map(str, args),
                             "--out", str(out)], cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 60
    try:
        while time.time() < deadline and proc.poll() is None:
            if (out / "checkpoint.npz").exists() and _rows(out / "history.csv") > 20:
                break
            time.sleep(0.05)
        assert proc.poll() is None, "the run ended before it could be killed"
        time.sleep(0.5)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait()
    _, partial = history(out)
    _, whole = history(tmp_path / "whole")
    assert len(partial) < len(whole)
    cli("run", scene, "--resume", out, "--no-plots", env=env)
    _, resumed = history(out)
    assert resumed.shape == whole.shape
    assert np.allclose(resumed, whole, rtol=1e-8, atol=1e-14)


@pytest.mark.mpi
def test_mpirun_matches_serial(tmp_path, env):
    """Two processes give the serial history (relative to the panel's displacement scale:
    the out-of-plane u3 is zero by symmetry, so only rounding noise lives there)."""
    scene = coarse_beam(tmp_path)
    args = ["run", scene, "--model", "full", "--t-end", 3, "--no-plots"]
    cli(*args, "--out", tmp_path / "serial", env=env)
    subprocess.run(["mpirun", "-n", "2", "--oversubscribe", sys.executable, "-m", "flexdyn.cli",
                    "--quiet", *map(str, args), "--out", str(tmp_path / "mpi")], cwd=ROOT,
                   env=env, check=True, capture_output=True, text=True, timeout=300)
    cols, serial = history(tmp_path / "serial")
    cols2, parallel = history(tmp_path / "mpi")
    assert cols == cols2 and serial.shape == parallel.shape
    assert np.allclose(parallel[:, 0], serial[:, 0], rtol=1e-12)
    # each quantity against its own scale; the clamp loads (N, N m) are stiffness forces at
    # the clamp: they carry Newton's tolerance on u (1e-8) amplified, ~2e-7 of their scale
    # in the components that are zero by symmetry, and up to ~6e-6 with the summation order
    from flexdyn.columns import UNITS, column_quantity
    for unit, tol in (("m", 1e-8), ("N", 2e-5), ("N m", 2e-5)):
        j = [1 + i for i, c in enumerate(cols) if UNITS[column_quantity(c)] == unit]
        scale = np.abs(serial[:, j]).max()
        assert np.allclose(parallel[:, j], serial[:, j], rtol=1e-8, atol=tol * scale), unit


def test_ctrl_c_keeps_history_summary_and_a_resumable_checkpoint(tmp_path, env):
    """SIGINT (Ctrl-C) mid-run: exit 130, the history and an atomic summary saying so, and
    a checkpoint from which --resume finishes the run."""
    import json

    scene = coarse_beam(tmp_path, nx=6)
    env = {**env, "FLEXDYN_CHECKPOINT_SECONDS": "0.2"}
    out = tmp_path / "interrupted"
    args = ["run", scene, "--model", "full", "--t-end", 4, "--dt", 0.005, "--no-plots"]
    proc = subprocess.Popen([sys.executable, "-m", "flexdyn.cli", "--quiet", *map(str, args),
                             "--out", str(out)], cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 60
    try:
        while time.time() < deadline and proc.poll() is None:
            if (out / "checkpoint.npz").exists() and _rows(out / "history.csv") > 10:
                break
            time.sleep(0.05)
        assert proc.poll() is None, "the run ended before it could be interrupted"
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stable"] is False and "interrupted" in summary["reason"]
    _, partial = history(out)
    assert 0 < partial[-1, 0] < 4.0
    assert not list(out.glob(".*.tmp"))         # nothing half-written left behind
    cli("run", scene, "--resume", out, "--no-plots", env=env)
    _, resumed = history(out)
    assert resumed[-1, 0] == pytest.approx(4.0)
    assert np.all(np.diff(resumed[:, 0]) > 0)


def test_field_steps_are_thinned_unless_asked_for(tmp_path, env):
    """Without --fields a full run writes at most full.FIELD_FRAMES field steps (every
    field_every-th history row and the last), each equal to the history's monitor there;
    with --fields, one per row."""
    import json

    import meshio

    from flexdyn.models.full import FIELD_FRAMES

    scene = coarse_beam(tmp_path, nx=6)
    args = ["run", scene, "--model", "full", "--t-end", 0.451, "--dt", 1e-3, "--output-dt",
            1e-3, "--no-plots"]
    steps = {}
    for label, extra in (("thin", []), ("all", ["--fields"])):
        cli(*args, *extra, "--out", tmp_path / label, env=env)
        summary = json.loads((tmp_path / label / "summary.json").read_text())
        with meshio.xdmf.TimeSeriesReader(str(tmp_path / label / "fields_beam.xdmf")) as r:
            r.read_points_cells()
            steps[label] = [r.read_data(k) for k in range(r.num_steps)]
        steps[label + "_every"] = summary["field_every"]
    t_hist, _ = column(tmp_path / "thin", "beam.tip.u2")
    assert len(t_hist) == 452 and steps["all_every"] == 1 and len(steps["all"]) == 452
    every = steps["thin_every"]
    assert every == 5 and len(steps["thin"]) <= FIELD_FRAMES
    times = [s[0] for s in steps["thin"]]
    rows = sorted(set(range(0, len(t_hist), every)) | {len(t_hist) - 1})
    np.testing.assert_allclose(times, t_hist[rows], atol=1e-12)
    # a thinned field step is the same field as the every-row run's at that time
    for k, step in enumerate(steps["thin"][::20]):
        np.testing.assert_allclose(step[1]["u"], steps["all"][every * 20 * k][1]["u"],
                                   rtol=1e-12)
