"""Every demo script runs on its own at coarse resolution, so demos never rot."""

import subprocess
import sys

import pytest

from conftest import DEMOS


@pytest.mark.parametrize("demo", ["spinup_beam", "paper_two_plates"])
def test_demo_script_runs(demo, tmp_path, cache_env):
    r = subprocess.run([sys.executable, str(DEMOS / demo / "run_demo.py"), "--coarse",
                        "--out", str(tmp_path)], env=cache_env, capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "plots in" in r.stdout
    assert (tmp_path / "kg" / "summary.json").exists()
    if demo == "spinup_beam":
        assert "linear: " in r.stdout and "unstable" in r.stdout.split("kg:")[0]
        assert "stable" in r.stdout.split("kg:")[1]


def test_every_demo_directory_has_a_script_or_scenes():
    for d in DEMOS.iterdir():
        if d.is_dir():
            assert (d / "run_demo.py").exists() or list(d.glob("*.toml")), d
