"""Mesh convergence (``flexdyn converge``, FORMULATION.md section 11): the Richardson
arithmetic against sequences of known order and limit, and the command end to end."""

import json

import numpy as np
import pytest

from conftest import beam_scene, run_cli, write_scene
from flexdyn.reports.convergence import estimate, l2_norm, observed_order, richardson


@pytest.mark.parametrize("order", [2, 3])
@pytest.mark.parametrize("C", [0.7, -2.5])
def test_synthetic_sequence_recovers_order_and_limit(order, C):
    v0 = 1.2345
    h = np.array([1.0, 0.5, 0.25])
    est = estimate(v0 + C * h ** order)
    assert est.asymptotic and est.reason == ""
    assert est.order == pytest.approx(order, abs=1e-10)
    assert est.extrapolated == pytest.approx(v0, abs=1e-10)
    expected = np.abs(C * h ** order) / abs(v0)
    np.testing.assert_allclose(est.errors, expected, atol=1e-10)


def test_more_levels_use_the_finest_three():
    h = 0.1 / 2.0 ** np.arange(5)
    values = 3.0 + 4.0 * h ** 2
    est = estimate(values)
    assert est.order == pytest.approx(2, abs=1e-10)
    assert est.extrapolated == pytest.approx(3.0, abs=1e-12)
    assert observed_order(*values[:3]) == pytest.approx(2, abs=1e-10)
    assert richardson(values[-2], values[-1], 2.0) == pytest.approx(3.0, abs=1e-12)


@pytest.mark.parametrize("values, reason", [
    ([1.0, 1.1, 1.05], "not monotone"),
    ([1.0, 1.1, 1.3], "do not shrink"),
    ([1.0, 1.0, 1.0], "no change"),
    ([1.0, float("nan"), 1.2], "finite"),
])
def test_sequence_out_of_the_asymptotic_range_has_no_extrapolation(values, reason):
    est = estimate(values)
    assert not est.asymptotic and reason in est.reason
    assert est.order is None and est.extrapolated is None and est.errors is None


def test_two_levels_give_a_difference_and_no_order():
    est = estimate([2.0, 2.25])
    assert est.differences == (0.25,)
    assert est.order is None and est.extrapolated is None
    with pytest.raises(ValueError):
        estimate([2.0])


def test_l2_norm_of_a_sine():
    t = np.linspace(0.0, 2 * np.pi, 20001)
    assert l2_norm(t, np.sin(t)) == pytest.approx(np.sqrt(np.pi), rel=1e-8)


def _scene(tmp_path, rate="spinup(4, 0.2)"):
    return write_scene(tmp_path, beam_scene(nx=2, ny=1, n_modes=4, t_end=0.2, rate=rate,
                                            extra="dt = 0.004"))


def test_converge_end_to_end(tmp_path, cache_env):
    path = _scene(tmp_path)
    out = tmp_path / "conv"
    result = run_cli(["converge", path, "--model", "kg", "--levels", "3", "--out", out,
                      "--json"], cache_env, cwd=tmp_path, timeout=120)
    assert result.returncode == 0, result.stderr
    for name in ("converge.json", "converge.md", "converge.png"):
        assert (out / name).is_file()
    report = json.loads((out / "converge.json").read_text())
    assert json.loads(result.stdout) == report
    assert [lv["level"] for lv in report["levels"]] == [0, 1, 2]
    assert [lv["mesh"]["beam"]["nx"] for lv in report["levels"]] == [2, 4, 8]
    assert [lv["mesh"]["beam"]["ny"] for lv in report["levels"]] == [1, 2, 4]
    assert all(lv["mesh"]["beam"]["layers"] == 1 and lv["mesh"]["beam"]["order"] == 2
               for lv in report["levels"])
    for k in range(3):
        assert (out / f"level-{k}" / "history.csv").is_file()
    tip = report["panels"]["beam"]["monitors"]["tip"]
    assert set(tip) == {"u1", "u2", "u3"}
    assert not tip["u1"]["represented"]           # kg has no axial shortening
    for comp in tip.values():
        for q in ("peak", "l2"):
            assert len(comp[q]["values"]) == 3 and comp[q]["estimate"] is not None
    # the spin-up bends the beam in its plane: u2 moves and its peak converges
    u2 = tip["u2"]["peak"]["estimate"]
    assert u2["values"][0] > 0
    if u2["asymptotic"]:
        assert u2["order"] > 0 and u2["extrapolated"] > 0 and len(u2["errors"]) == 3
    else:
        assert u2["extrapolated"] is None
    assert "tip.u2" in (out / "converge.md").read_text()


def test_one_level_is_bad_input(tmp_path, cache_env):
    path = _scene(tmp_path)
    before = sorted(p.name for p in tmp_path.iterdir())
    result = run_cli(["converge", path, "--levels", "1", "--out", tmp_path / "conv"],
                     cache_env, cwd=tmp_path)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "--levels" in lines[0] and "Traceback" not in result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_failing_level_stops_with_status_3_and_keeps_output(tmp_path, cache_env):
    # linear spun at 300 rad/s, beyond the in-plane frequency (~105 rad/s): it diverges
    path = _scene(tmp_path, rate="300")
    out = tmp_path / "conv"
    result = run_cli(["converge", path, "--model", "linear", "--levels", "2", "--out", out],
                     cache_env, cwd=tmp_path, timeout=120)
    assert result.returncode == 3, result.stderr
    assert "level 0" in result.stderr and "Traceback" not in result.stderr
    report = json.loads((out / "converge.json").read_text())
    assert report["status"] == 3 and report["levels_completed"] == 0
    assert len(report["levels"]) == 1 and not report["levels"][0]["stable"]
    assert (out / "level-0" / "summary.json").is_file() and (out / "converge.md").is_file()
