"""The spin-up beam in 3D (demos/spinup_beam/): the 3D-stable equivalent section against
the planar benchmark (../shared/reference/README.md), the full-order model against kg at
the hardest published spin, and what ``check`` sees of the thin strip's lateral-torsional
buckling (demos/extreme/thin_strip_spinup.toml)."""

import json

import numpy as np
import pytest

from conftest import DEMOS, run_cli

SPINUP = DEMOS / "spinup_beam"
STRIP = DEMOS / "extreme" / "thin_strip_spinup.toml"


def test_equivalent_section_has_the_benchmark_properties_and_frequencies(cache_env):
    """Square section, E = 4.66667e9, rho = 200: the benchmark's EA, EI, rho A, and its
    lowest cantilever frequencies (Euler-Bernoulli) in both bending directions."""
    from flexdyn.input.scene import load_scene

    for name in ("scene.toml", "omega6.toml", "omega10.toml"):
        beam = load_scene(SPINUP / name).panels["beam"]
        A, E = beam.width * beam.thickness, beam.material.E
        assert E * A == pytest.approx(2.8e7, rel=1e-5)
        for I in (beam.width ** 3 * beam.thickness / 12, beam.thickness ** 3 * beam.width / 12):
            assert E * I == pytest.approx(14000.0, rel=1e-5)
        assert beam.material.rho * A == pytest.approx(1.2, rel=1e-5)
    r = run_cli(["modes", SPINUP / "scene.toml", "--n", 4, "--json"], cache_env)
    assert r.returncode == 0, r.stderr
    w = 2 * np.pi * np.array(json.loads(r.stdout)["panels"]["beam"]["frequencies_hz"])
    scale = np.sqrt(14000.0 / (1.2 * 10.0 ** 4))
    np.testing.assert_allclose(w, scale * np.array([3.5160, 3.5160, 22.0345, 22.0345]),
                               rtol=5e-3)


def test_full_model_follows_kg_at_10_rad_s_without_buckling(tmp_path, cache_env):
    """Omega = 10 rad/s, through the peak lag (t ~ 6.5 s), 10 elements: the nonlinear model
    stays in the plane of rotation (no lateral-torsional buckling with this section) and
    its in-plane tip deflection is kg's; it also shortens axially, which kg cannot."""
    scene = tmp_path / "beam.toml"
    scene.write_text((SPINUP / "omega10.toml").read_text().replace("nx = 20", "nx = 10"))
    runs = {}
    for model in ("full", "kg"):
        out = tmp_path / model
        r = run_cli(["run", scene, "--model", model, "--t-end", 8, "--out", out, "--no-plots",
                     "--json"], cache_env)
        assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
        runs[model] = json.loads(r.stdout)["peaks"]
    u2_full, u2_kg = runs["full"]["beam.tip.u2"]["value"], runs["kg"]["beam.tip.u2"]["value"]
    assert 0.5 < u2_kg < 1.5                                # most of a metre of lag
    assert abs(u2_full - u2_kg) < 0.02 * u2_kg
    assert runs["full"]["beam.tip.u3"]["value"] < 1e-6 * u2_full
    assert runs["full"]["beam.tip.u1"]["value"] > 0.3 * u2_full ** 2 / 10.0


def _check(*args, env):
    r = run_cli(["check", STRIP, "--json", *args], env)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)["panels"]["beam"]


def test_check_sees_the_thin_strips_buckling_only_with_a_torsion_mode(cache_env):
    """With the scene's 16 modes (the first torsion mode is the 12th) kg's stiffness loses
    definiteness during the spin-up (the alpha3 load case's bending stress couples lateral
    bending and torsion): check reports the strip loaded past buckling. With the planar
    benchmark's 8 bending modes it cannot see it."""
    full = _check(env=cache_env)
    assert full["min_eigenvalue_kg"] < 0 and full["time_of_min_kg"] < 15.0
    assert any("past buckling" in w for w in full["warnings"])
    assert "alpha3" in full["load_cases"]
    bending = _check("--n", 8, env=cache_env)
    assert bending["min_eigenvalue_kg"] > 0
    assert not any("past buckling" in w for w in bending["warnings"])
