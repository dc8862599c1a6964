"""Faults provoked for real: a NaN injected through a scene's motion, for both kinds of
model. The run stops with one line naming panel, time and cause (exit 3) and keeps the
output written up to then."""

import json

import numpy as np
import pytest

from conftest import beam_scene, run_cli, write_scene

# sqrt(1 - t) is real until t = 1 s, then NaN: the motion itself goes bad mid-run
NAN_RATE = "2*sqrt(1 - t)"


@pytest.mark.parametrize("model", ["kg", "linear"])
def test_nan_in_motion_reduced(model, tmp_path, cache_env):
    path = write_scene(tmp_path, beam_scene(length=0.5, width=0.04, thickness=0.02, nx=6,
                                            rate=NAN_RATE, t_end=2.0, n_modes=4,
                                            extra="dt = 0.001\noutput_dt = 0.01"))
    out = tmp_path / "out"
    r = run_cli(["run", path, "--model", model, "--out", out], cache_env)
    assert r.returncode == 3, r.stdout + r.stderr
    assert "Traceback" not in r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stable"] is False
    assert "panel beam" in summary["reason"] and "not finite" in summary["reason"]
    data = np.loadtxt(out / "history.csv", delimiter=",", skiprows=1)
    assert np.isfinite(data).all()
    assert 0.9 <= data[-1, 0] <= 1.0 + 1e-9      # kept up to the failure


def test_nan_in_motion_full(tmp_path, cache_env):
    path = write_scene(tmp_path, beam_scene(length=0.5, width=0.04, thickness=0.02, nx=4,
                                            rate=NAN_RATE, t_end=1.2, n_modes=4,
                                            extra="dt = 0.02\noutput_dt = 0.02"))
    out = tmp_path / "out"
    r = run_cli(["run", path, "--model", "full", "--out", out, "--no-plots"], cache_env)
    assert r.returncode == 3, r.stdout + r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("flexdyn: error")]
    assert len(lines) == 1 and "panel beam" in lines[0] and "t = 1" in lines[0]
    assert "Traceback" not in r.stderr
    data = np.loadtxt(out / "history.csv", delimiter=",", skiprows=1)
    assert np.isfinite(data).all() and 0.9 <= data[-1, 0] <= 1.0 + 1e-9
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stable"] is False
