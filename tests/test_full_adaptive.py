"""Error-controlled steps of the full-order model (``rtol``; FORMULATION.md section 9)
against tightly resolved fixed-step runs of the same model; resume of such a run.
Coarse meshes, short horizons: the whole file takes well under a minute."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flexdyn.models import checkpoint
from flexdyn.models.full import run_full
from flexdyn.models.driver import RunOptions
from flexdyn.input.scene import load_scene

ROOT = Path(__file__).resolve().parent.parent
BEAM = ROOT / "demos" / "spinup_beam" / "scene.toml"

# A 1 m aluminium bar spun up to 20 rad/s in 0.1 s: the start excites its bending modes,
# which mass-proportional damping removes within a few tenths of a second; afterwards the
# response (centrifugal stretch, steady lag) is quiet.
KICKED_BAR = """
name = "kicked_bar"
t_end = 2.0
dt = 0.002
output_dt = 0.01

[materials.al]
E = 7.0e10
nu = 0.3
rho = 2700.0

[frames.hub]
parent = "ground"
hinge = {axis = [0, 0, 1], rate = "spinup(20.0, 0.1)"}

[panels.bar]
frame = "hub"
length = 1.0
width = 0.05
thickness = 0.01
material = "al"
mesh = {nx = 6, ny = 1, layers = 1, order = 2}
monitors = {tip = [1.0, 0.0, 0.0]}
n_modes = 6
damping = {alpha = 26.0}
"""


@pytest.fixture
def env(tmp_path, monkeypatch):
    monkeypatch.setenv("FLEXDYN_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("FLEXDYN_MESH_DIR", str(tmp_path / "meshes"))


def run(scene, out: Path, dt: float, rtol: float | None = None, t_end: float | None = None):
    opts = RunOptions(model="full", dt=dt, rtol=rtol, t_end=t_end, out=out, quiet=True,
                      plots=False)
    return run_full(scene, opts)


def error(result, reference, column: str) -> float:
    """Relative L2 error of one column over the reference's output times."""
    t, ref = reference.history[:, 0], reference.history[:, 1 + reference.columns.index(column)]
    assert np.allclose(result.history[:, 0], t)
    x = result.history[:, 1 + result.columns.index(column)]
    return float(np.linalg.norm(x - ref) / np.linalg.norm(ref))


def trials(result) -> int:
    s = result.summary["time_steps"]
    return sum(p["steps"] + p["rejected_steps"] for p in s.values())


def test_global_error_falls_with_the_tolerance(tmp_path, env):
    """Spin-up beam (coarse), 2 s: against a fixed-step run at dt = 1.25e-3 (its own
    error is ~ 1e-6), the error of the in-plane tip deflection falls with rtol, and the
    step count rises."""
    text = BEAM.read_text().replace("nx = 20", "nx = 6")
    (tmp_path / "beam.toml").write_text(text)
    scene = load_scene(tmp_path / "beam.toml")
    ref = run(scene, tmp_path / "ref", dt=1.25e-3, t_end=2.0)
    loose = run(scene, tmp_path / "loose", dt=0.005, rtol=1e-2, t_end=2.0)
    tight = run(scene, tmp_path / "tight", dt=0.005, rtol=1e-4, t_end=2.0)
    e_loose, e_tight = (error(r, ref, "beam.tip.u2") for r in (loose, tight))
    assert e_tight < e_loose / 5, (e_loose, e_tight)
    assert e_loose < 3e-2 and e_tight < 3e-4, (e_loose, e_tight)
    assert trials(tight) > trials(loose)
    steps = tight.summary["time_steps"]["beam"]
    assert steps["smallest_step"] <= steps["largest_step"]
    assert steps["steps"] == tight.summary["newton"]["steps"]


def test_kicked_bar_needs_far_fewer_steps_than_fixed_at_the_same_error(tmp_path, env):
    """The step grows once the start's vibrations have died out: at rtol = 1e-2 the run
    is more accurate than a fixed-step run with twice as many steps (trials included).
    (The reference at dt = 2.5e-4 is itself ~1e-4 from converged, which is why the
    comparison is made where both errors are well above that: 4e-4 against 1.7e-3.)"""
    (tmp_path / "bar.toml").write_text(KICKED_BAR)
    scene = load_scene(tmp_path / "bar.toml")
    ref = run(scene, tmp_path / "ref", dt=2.5e-4)
    adaptive = run(scene, tmp_path / "adaptive", dt=0.002, rtol=1e-2)
    n = trials(adaptive)
    fixed = run(scene, tmp_path / "fixed", dt=0.01 / -(-2 * n // 200))  # >= 2n steps
    e_adaptive, e_fixed = (error(r, ref, "bar.tip.u2") for r in (adaptive, fixed))
    assert e_adaptive < e_fixed, (n, e_adaptive, e_fixed)
    steps = adaptive.summary["time_steps"]["bar"]
    assert steps["largest_step"] >= 8 * steps["smallest_step"]


def test_resume_of_an_error_controlled_run(tmp_path, env, monkeypatch):
    """Stopped (as by Ctrl-C) at an output time, then resumed: the same history as an
    uninterrupted run (the controller's step and scale are in the checkpoint)."""
    (tmp_path / "bar.toml").write_text(KICKED_BAR)
    scene = load_scene(tmp_path / "bar.toml")
    whole = run(scene, tmp_path / "whole", dt=0.002, rtol=1e-2, t_end=0.4)
    calls = {"n": 0}

    def requested(self):
        calls["n"] += 1
        return calls["n"] == 12

    with monkeypatch.context() as m, pytest.raises(KeyboardInterrupt):
        m.setattr(checkpoint.InterruptFlag, "requested", requested)
        run(scene, tmp_path / "stopped", dt=0.002, rtol=1e-2, t_end=0.4)
    resumed = run_full(scene, RunOptions(quiet=True, plots=False), resume=tmp_path / "stopped")
    assert resumed.summary["resumed"] and resumed.history.shape == whole.history.shape
    assert np.allclose(resumed.history, whole.history, rtol=1e-8, atol=1e-14)
    assert (resumed.summary["time_steps"]["bar"]["steps"]
            == whole.summary["time_steps"]["bar"]["steps"])
