"""``flexdyn compare``: the report's numbers, recomputed here from its own history files."""

import json

import numpy as np

from conftest import beam_scene, run_cli, write_scene


def _read(path):
    with open(path) as fh:
        header = fh.readline().strip().split(",")
    return header[1:], np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)


def test_compare_report_matches_its_histories(tmp_path, cache_env):
    scene = write_scene(tmp_path, beam_scene(length=10.0, width=0.0775, thickness=0.00516,
                                             nx=8, E=7e10, rho=3000.0, rate="spinup(4, 15)",
                                             t_end=1.5, extra="output_dt = 0.05"))
    out = tmp_path / "report"
    r = run_cli(["compare", scene, "--models", "linear,kg,full", "--modes", "2,4",
                 "--out", out, "--json", "--solver", "direct"], cache_env)
    assert r.returncode == 0, r.stderr
    report = json.loads((out / "report.json").read_text())
    assert report["reference"]["model"] == "full"
    ref_summary = (out / report["reference"]["history"]).parent / "summary.json"
    assert json.loads(ref_summary.read_text())["linear_solver"] == {"beam": "direct"}
    assert {(e["model"], e["n_modes"]) for e in report["entries"]} == {
        ("linear", 2), ("linear", 4), ("kg", 2), ("kg", 4)}
    ref_cols, ref = _read(out / report["reference"]["history"])
    t = ref[:, 0]
    for e in report["entries"]:
        assert e["stable"]
        cols, data = _read(out / e["history"])
        for name, err in e["errors"].items():
            u_ref = ref[:, ref_cols.index(name) + 1]
            u = np.interp(t, data[:, 0], data[:, cols.index(name) + 1])
            diff = u - u_ref
            assert np.isclose(err["peak"], np.abs(diff).max(), rtol=1e-9, atol=1e-15)
            norm = np.sqrt(np.sum((u_ref[1:] ** 2 + u_ref[:-1] ** 2) / 2 * np.diff(t)))
            if norm > 0:
                rel = np.sqrt(np.sum((diff[1:] ** 2 + diff[:-1] ** 2) / 2 * np.diff(t))) / norm
                assert np.isclose(err["rel_l2"], rel, rtol=1e-9)
        online = report["reference"]["wall_time_s"]["online"] / e["wall_time_s"]["online"]
        assert np.isclose(e["speedup"]["online"], online, rtol=1e-9)
    # the in-plane tip deflection during the spin-up: kg with 4 modes is close to full
    kg4 = next(e for e in report["entries"] if e["model"] == "kg" and e["n_modes"] == 4)
    assert kg4["errors"]["beam.tip.u2"]["rel_l2"] < 0.05
    for name in ("report.md", "error_vs_runtime.png"):
        assert (out / name).stat().st_size > 200
    assert "| kg | 4 |" in (out / "report.md").read_text()
