"""``flexdyn check`` on a stable and an unstable scene."""

import json

import pytest

from conftest import DEMOS, beam_scene, run_cli, write_scene


def test_check_spinup_beam_flags_the_linear_model(cache_env):
    r = run_cli(["check", DEMOS / "spinup_beam" / "scene.toml", "--json"], cache_env)
    assert r.returncode == 0, r.stderr
    e = json.loads(r.stdout)["panels"]["beam"]
    assert e["min_eigenvalue_kg"] > 0 > e["min_eigenvalue_linear"]
    # the lowest in-plane bending frequency of the reference beam: 3.798 rad/s
    assert e["critical_spin_linear_rad_s"] == pytest.approx(3.798, rel=0.01)
    assert any("no geometric stiffness" in w for w in e["warnings"])


def test_check_slow_spin_is_clean(tmp_path, cache_env):
    path = write_scene(tmp_path, beam_scene(length=1.0, width=0.05, thickness=0.02, nx=20, ny=2,
                                            layers=2, rate="spinup(5, 2)", t_end=3.0))
    r = run_cli(["check", path, "--json"], cache_env)
    assert r.returncode == 0, r.stderr
    report = json.loads(r.stdout)
    e = report["panels"]["beam"]
    assert e["min_eigenvalue_kg"] > 0 and e["min_eigenvalue_linear"] > 0
    assert report["warnings"] == []
    assert e["critical_spin_linear_rad_s"] > 5


def test_check_warns_of_a_coarse_or_locking_mesh(tmp_path, cache_env):
    """The paper's plate on 3 x 2 fully integrated elements (aspect 300+): its lowest
    frequencies move by more than 1 % when the mesh is refined once, and the element locks."""
    text = (DEMOS / "paper_two_plates" / "plate2.toml").read_text()
    mesh = 'mesh = {nx = 3, ny = 2, layers = 1, order = 2, element = "solid", grading = 1}'
    text = "\n".join(mesh if line.startswith("mesh =") else line for line in text.splitlines())
    path = tmp_path / "plate2.toml"
    path.write_text(text)
    r = run_cli(["check", path, "--json", "--n", "4"], cache_env)
    assert r.returncode == 0, r.stderr
    e = json.loads(r.stdout)["panels"]["plate2"]
    assert e["mesh_error"]["refined_mesh"] == [6, 4] and e["mesh_error"]["estimate"] > 1e-2
    assert any("far from converged" in w for w in e["warnings"])
    assert any("shear locks" in w for w in e["warnings"])
