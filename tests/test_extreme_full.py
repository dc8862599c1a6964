"""Extreme cases where the full-order model is affordable: the reduced ``kg`` model
against it (FORMULATION.md section 6)."""

import json

from conftest import DEMOS, run_cli


def test_tumbling_all_load_cases_kg_matches_full(tmp_path, cache_env):
    """Three-axis tumbling with a translational acceleration (all 12 motion scalars): the
    reduced model with its 12 load cases follows the nonlinear model."""
    out = tmp_path / "cmp"
    r = run_cli(["compare", DEMOS / "extreme" / "tumbling.toml", "--models", "kg,full",
                 "--modes", "8", "--t-end", "1", "--out", out], cache_env)
    assert r.returncode == 0, r.stderr
    report = json.loads((out / "report.json").read_text())
    (entry,) = report["entries"]
    assert entry["stable"]
    kg = json.loads((out / "kg-n8" / "summary.json").read_text())
    assert len(kg["load_cases"]["plate"]) == 12
    for name in ("plate.tip.u3", "plate.corner.u3"):
        assert entry["errors"][name]["rel_l2"] < 5e-3, entry["errors"][name]


def test_no_motion_full_model_stays_at_rest(tmp_path, cache_env):
    out = tmp_path / "full"
    r = run_cli(["run", DEMOS / "extreme" / "no_motion.toml", "--model", "full", "--t-end", "0.2",
                 "--out", out, "--no-plots", "--json"], cache_env)
    assert r.returncode == 0, r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert all(p["value"] == 0.0 for p in summary["peaks"].values())
