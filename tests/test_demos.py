"""Every demo script runs on its own at coarse resolution, so demos never rot; the paper's
demo runs every model (the full one included) over a shortened horizon and its report
says what the full model says."""

import json
import subprocess
import sys

import pytest

from conftest import DEMOS


def _run(demo, out, env, *args):
    return subprocess.run([sys.executable, str(DEMOS / demo / "run_demo.py"), "--coarse",
                           "--out", str(out), *args], env=env, capture_output=True, text=True,
                          timeout=600)


def test_spinup_beam_demo_runs(tmp_path, cache_env):
    r = _run("spinup_beam", tmp_path, cache_env)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "plots in" in r.stdout
    blocks = r.stdout.split("Omega = ")[1:]
    assert [b.split(" ", 1)[0] for b in blocks] == ["4", "6", "10"]
    for omega, block in zip((4, 6, 10), blocks):
        assert (tmp_path / f"omega{omega}" / "kg" / "summary.json").exists()
        linear, kg = block.split("kg:")
        assert "unstable" in linear and "range of a model linearized" in linear
        assert kg.split("\n")[1].strip() == "stable"


@pytest.fixture(scope="module")
def paper_demo(tmp_path_factory, cache_env):
    out = tmp_path_factory.mktemp("paper-demo")
    return _run("paper_two_plates", out, cache_env), out


def test_paper_demo_runs_every_model_and_writes_figures_and_report(paper_demo):
    r, out = paper_demo
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    for model in ("linear", "kg", "full"):
        summary = json.loads((out / model / "summary.json").read_text())
        assert summary["t_end"] == pytest.approx(12.0)
        assert f"| {model} |" in r.stdout          # one table row per model
    assert "nl: skipped" in r.stdout or "| nl |" in r.stdout
    for name in ("fig4_plate1_center.png", "fig5_plate2_center.png", "report.md",
                 "report.json", "error_vs_runtime.png", "table.md"):
        assert (out / name).stat().st_size > 200, name
    assert (out / "table.md").read_text() in r.stdout


def test_paper_demo_kg_follows_full_on_plate2_and_plate1_stays_flat(paper_demo):
    """Against the full model over the shortened horizon: kg's plate 2 centre deflection
    within a few per cent; plate 1 flat in both (at rest: below 1e-4 of its length)."""
    r, out = paper_demo
    report = json.loads((out / "report.json").read_text())
    kg = next(e for e in report["entries"] if e["model"] == "kg")
    plate2 = kg["monitors"]["plate2.center"]
    assert plate2["status"] == "ok" and plate2["component"] == "u3"
    assert plate2["rel_l2"] < 0.05
    assert plate2["ref_peak"] > 1e-3                 # millimetres within 12 s
    assert kg["monitors"]["plate1.center"]["status"] == "at rest"
    # the axial component is named as beyond kg, not averaged in
    assert [c["component"] for c in plate2["not_represented"]] == ["u1"]
    line = next(ln for ln in (out / "report.md").read_text().splitlines()
                if ln.startswith("- u1 (axial"))
    assert "not represented by" in line and "kg" in line
    assert "plate2 vs full" in r.stdout and "u3: " in r.stdout


def test_every_demo_directory_has_a_script_or_scenes():
    for d in DEMOS.iterdir():
        if d.is_dir():
            assert (d / "run_demo.py").exists() or list(d.glob("*.toml")), d


def test_solar_wing_demo_runs_every_model_on_its_drawn_wing(tmp_path, cache_env):
    """The solar-array wing (a drawn yoke and three panels) on a slewing bus, coarse, 6 s:
    every model stable, the reduced ones on full's tip deflection (the slow slew barely
    stiffens the wing: kg and nl within 0.1 %, linear within 1 %), the figure and report."""
    r = _run("solar_wing", tmp_path, cache_env, "--t-end", "6")
    assert r.returncode == 0, r.stdout + r.stderr
    report = json.loads((tmp_path / "report.json").read_text())
    errors = {e["model"]: e["errors"]["wing.tip.u3"]["rel_l2"] for e in report["entries"]}
    assert errors["kg"] < 1e-3 and errors["nl"] < 1e-3 and errors["linear"] < 1e-2, errors
    assert (tmp_path / "fig_wing_tip.png").exists() and (tmp_path / "report.md").exists()
    full = json.loads((tmp_path / "full" / "summary.json").read_text())
    assert full["stable"] and full["peaks"]["wing.tip.u3"]["value"] > 1e-3
