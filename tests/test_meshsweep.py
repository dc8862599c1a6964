"""``flexdyn compare --meshes`` (FORMULATION.md sections 6 and 11): the mesh sequence's
text, the extrapolated histories against a sequence of known limit, and the command end
to end (every error recomputed from the histories it names)."""

import json
from types import SimpleNamespace

import numpy as np
import pytest

from conftest import beam_scene, run_cli, write_scene
from flexdyn.reports.compare import history_errors
from flexdyn.errors import InputError
from flexdyn.reports.mesh_sweep import common_ratio, full_convergence, parse_meshes


def test_mesh_text_and_ratio():
    assert parse_meshes("10x6, 20X12,40x24") == [(10, 6), (20, 12), (40, 24)]
    assert common_ratio([(10, 6), (20, 12), (40, 24)]) == 2
    assert common_ratio([(2, 1), (4, 1), (8, 1)]) == 2          # ny kept: nx's ratio
    assert common_ratio([(10, 6), (16, 8), (20, 12)]) is None
    for bad in ("10x6", "10x6,20", "10x6,axb", "10x6,0x3", "20x12,10x6", "10x6,10x6"):
        with pytest.raises(InputError, match="--meshes"):
            parse_meshes(bad)


def _run(t, u):
    return SimpleNamespace(columns=["p.m.u3"], history=np.column_stack([t, u]))


def test_extrapolated_history_recovers_the_limit():
    # u_h(t) = sin(t) (1 + 0.3 h^2): order 2, limit sin(t), on h = 1, 1/2, 1/4
    t = np.linspace(0.0, 3.0, 301)
    runs = [_run(t, np.sin(t) * (1 + 0.3 * h ** 2)) for h in (1.0, 0.5, 0.25)]
    columns, ext_columns, ext = full_convergence(runs, 2.0)
    c = columns["p.m.u3"]
    assert c["status"] == "richardson" and c["order"] == pytest.approx(2, abs=1e-9)
    assert ext_columns == ["p.m.u3"]
    np.testing.assert_allclose(ext[:, 1], np.sin(t), atol=1e-12)
    err = history_errors(runs[0].columns, runs[0].history, ext_columns, ext)["p.m.u3"]["rel_l2"]
    assert err == pytest.approx(0.3, rel=1e-6)
    # not monotone: no extrapolated value
    runs[1] = _run(t, np.sin(t) * 1.5)
    columns, ext_columns, _ = full_convergence(runs, 2.0)
    assert columns["p.m.u3"]["status"] == "not asymptotic" and ext_columns == []


def _scene(tmp_path):
    return write_scene(tmp_path, beam_scene(nx=2, ny=1, n_modes=4, t_end=0.2,
                                            rate="spinup(4, 0.2)", extra="dt = 0.004"))


def test_compare_over_meshes(tmp_path, cache_env):
    out = tmp_path / "cmp"
    r = run_cli(["compare", _scene(tmp_path), "--meshes", "2x1,4x1,8x1", "--models", "kg",
                 "--modes", "4", "--out", out, "--json", "--solver", "direct"],
                cache_env, cwd=tmp_path, timeout=180)
    assert r.returncode == 0, r.stderr
    report = json.loads((out / "report.json").read_text())
    assert json.loads(r.stdout) == report
    assert [m["mesh"] for m in report["meshes"]] == ["2x1", "4x1", "8x1"]
    assert report["ratio"] == 2 and report["method"] in ("richardson", "not asymptotic")
    tip = report["columns"]["beam.tip.u2"]   # the spin-up bends the beam in its plane
    assert tip["status"] in ("richardson", "not asymptotic")
    assert (tip["estimate"]["extrapolated"] is not None) == (tip["status"] == "richardson")
    kg = [e for e in report["entries"] if e["model"] == "kg"]
    assert [e["mesh"] for e in kg] == ["2x1", "4x1", "8x1"]
    for e, level in zip(kg, report["meshes"]):
        mesh_report = json.loads((out / level["report"]).read_text())
        same = mesh_report["entries"][0]
        assert e["model_error"] == same["monitors"]["beam.tip"]["rel_l2"]   # against full there
        assert e["discretization_error"] == level["discretization_error"]
        if tip["status"] == "richardson":
            assert e["discretization_error"] > 0 and e["total_error"] > 0
    # the error against full on the finest mesh, recomputed from the two histories
    finest = out / report["meshes"][-1]["out"] / "full" / "history.csv"
    coarse = out / report["meshes"][0]["out"] / "kg-n4" / "history.csv"
    from flexdyn.output import read_history
    err = history_errors(*read_history(coarse), *read_history(finest))["beam.tip.u2"]
    assert kg[0]["error_vs_finest_full"] == pytest.approx(err["rel_l2"], rel=1e-12)
    assert kg[-1]["error_vs_finest_full"] == pytest.approx(kg[-1]["model_error"], rel=1e-12)
    # coarser meshes are further from converged
    assert report["meshes"][0]["difference_to_finest"] > report["meshes"][1]["difference_to_finest"]
    assert (out / "error_vs_runtime.png").stat().st_size > 1000
    text = (out / "report.md").read_text()
    assert "| kg | n=4 | 2x1 |" in text and "## On mesh 8x1" in text


@pytest.mark.parametrize("text", ["10x6", "4x1,2x1", "2x1,4"])
def test_bad_meshes_exit_2_with_one_line(text, tmp_path, cache_env):
    path = _scene(tmp_path)
    before = sorted(p.name for p in tmp_path.iterdir())
    r = run_cli(["compare", path, "--meshes", text, "--models", "kg", "--out", tmp_path / "c"],
                cache_env, cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "--meshes" in lines[0] and "Traceback" not in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == before
