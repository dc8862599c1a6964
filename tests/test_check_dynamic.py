"""``flexdyn check`` on a dynamic frame: over the motion a run recorded (``--run DIR``) and
over a bound on its rates (``--omega-max``, ``--alpha-max``), against what the test
computes itself: the time the recorded hub rate passes the beam's lowest in-plane
frequency (where the model without K_G loses definiteness), the spin-softened eigenvalue
omega_1^2 - Omega^2 of that in-plane mode, and the Euler-Bernoulli frequency of the
cantilever; a directory that is not a run of the scene exits 2 with one line."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from conftest import run_stable, write_scene
from flexdyn import cli
from flexdyn.output import read_history

# A steel bar (1 m, 5.8 x 10 mm, the 5.8 mm in the plane of rotation) on a hub that a
# constant torque spins up from rest to 45 rad/s in 1.5 s: it passes the bar's lowest
# (in-plane) bending frequency, 30 rad/s, near t = 1 s.
HUB = """
name = "hub"
t_end = 1.5
dt = 4.0e-3
output_dt = 0.01
[materials.steel]
E = 2.0e11
nu = 0.3
rho = 7800.0
[frames.hub]
{frame}
mass = 5.0
inertia = [[1.0, 0, 0], [0, 1.0, 0], [0, 0, 0.05]]
[panels.beam]
frame = "hub"
origin = [{r0}, 0, 0]
length = 1.0
width = 0.0058
thickness = 0.01
material = "steel"
mesh = {{nx = 10, ny = 1, layers = 1, order = 2}}
monitors = {{tip = [1.0, 0.0, 0.0]}}
n_modes = 2
"""
TORQUE = 'parent = "ground"\nhinge = {axis = [0, 0, 1], torque = "6"}'
FREE = "free = {omega0 = [0, 0, 1]}"
E, RHO, L, B, H = 2.0e11, 7800.0, 1.0, 0.0058, 0.01


def euler_bernoulli_in_plane() -> float:
    """The lowest in-plane bending frequency (rad/s) of the clamped bar:
    1.8751^2 sqrt(E I / (rho A L^4)), I = H B^3 / 12."""
    return 1.875104 ** 2 * np.sqrt(E * H * B ** 3 / 12 / (RHO * B * H * L ** 4))


def check(args, capsys) -> tuple[int, dict | str, str]:
    """``flexdyn check ARGS --json`` in-process: status, the report (or stdout), stderr."""
    status = cli.main(["check", *map(str, args), "--json"])
    out, err = capsys.readouterr()
    return status, (json.loads(out) if status == 0 else out), err


@pytest.fixture(scope="module")
def hub(tmp_path_factory, cache_env):
    """The torque-driven hub's scene and its kg run (1.5 s, about a second online)."""
    tmp = tmp_path_factory.mktemp("check_hub")
    with pytest.MonkeyPatch.context() as mp:
        for key in ("FLEXDYN_MESH_DIR", "FLEXDYN_CACHE_DIR"):
            mp.setenv(key, cache_env[key])
        path = write_scene(tmp, HUB.format(frame=TORQUE, r0=0.0))
        run_stable(path, "kg", tmp / "kg")
    return path, tmp / "kg"


def test_check_run_warns_where_the_initial_state_does_not(hub, capsys):
    """At rest the hub's initial state passes; over the recorded spin-up the model without
    K_G loses definiteness when the recorded rate reaches the in-plane frequency omega_1,
    its lowest eigenvalue omega_1^2 - Omega_max^2; with K_G it stays definite."""
    path, run = hub
    status, initial, _ = check([path], capsys)
    assert status == 0
    e0 = initial["panels"]["beam"]
    assert e0["min_eigenvalue_linear"] > 0 and e0["first_negative_linear"] is None
    assert initial["motion"]["hub"]["source"] == "initial state"
    assert any("initial state" in w and "--run DIR" in w for w in initial["warnings"])
    assert not any("definiteness" in w for w in initial["warnings"])

    status, report, _ = check([path, "--run", run], capsys)
    assert status == 0
    e = report["panels"]["beam"]
    assert report["motion"]["hub"]["source"] == "run"
    assert report["motion"]["hub"]["model"] == "kg"
    assert report["t_end"] == pytest.approx(1.5)
    assert not any("initial state" in w for w in report["warnings"])
    w1 = 2 * np.pi * e["frequencies_hz"][0]
    assert w1 == pytest.approx(euler_bernoulli_in_plane(), rel=0.015)
    columns, data = read_history(run / "history.csv")
    t, rate = data[:, 0], data[:, 1 + columns.index("hub.theta_dot")]
    assert rate[-1] > 1.4 * w1                      # the run spins past the frequency
    j = int(np.argmax(rate >= w1))                  # the first row past omega_1
    t_cross = t[j - 1] + (w1 - rate[j - 1]) / (rate[j] - rate[j - 1]) * (t[j] - t[j - 1])
    assert e["first_negative_linear"] == pytest.approx(t_cross, abs=4e-3)
    assert e["min_eigenvalue_linear"] == pytest.approx(w1 ** 2 - np.abs(rate).max() ** 2,
                                                       rel=2e-3)
    assert e["critical_spin_linear_rad_s"] == pytest.approx(w1, rel=1e-3)
    assert e["first_negative_kg"] is None and e["min_eigenvalue_kg"] > 0.99 * w1 ** 2
    assert any("no geometric stiffness" in w and "use --model kg" in w
               for w in e["warnings"])


def test_check_bound_on_a_torque_driven_hinge(hub, capsys):
    """--omega-max below omega_1 passes, above it the model without K_G is indefinite at the
    bound's rate (lowest eigenvalue omega_1^2 - W^2) and loses definiteness at omega_1
    about the hinge's axis; K_G keeps it definite."""
    path, _ = hub
    status, low, _ = check([path, "--omega-max", 20, "--alpha-max", 30], capsys)
    assert status == 0
    b = low["panels"]["beam"]["bound"]
    assert b["kg"]["definite"] and b["linear"]["definite"]
    assert not any("initial state" in w or "indefinite" in w for w in low["warnings"])
    status, high, _ = check([path, "--omega-max", 40], capsys)
    e = high["panels"]["beam"]
    b, w1 = e["bound"], 2 * np.pi * e["frequencies_hz"][0]
    assert b["kg"]["definite"] and not b["linear"]["definite"]
    assert b["linear"]["min_eigenvalue"] == pytest.approx(w1 ** 2 - 40 ** 2, rel=1e-3)
    assert abs(b["linear"]["state"]["theta_dot"]) == pytest.approx(40)
    assert b["critical_spin_linear_rad_s"] == pytest.approx(w1, rel=1e-3)
    assert np.allclose(np.abs(b["critical_axis_panel"]), [0, 0, 1])
    assert any("without K_G is indefinite" in w for w in e["warnings"])


def test_check_bound_on_a_free_body(tmp_path, capsys):
    """A free body may spin about the bar's own axis, where the centrifugal load puts no
    tension in it: above omega_1 even the stiffness with K_G is indefinite, there."""
    path = write_scene(tmp_path, HUB.format(frame=FREE, r0=0.1))
    status, report, _ = check([path, "--omega-max", 40], capsys)
    assert status == 0
    e = report["panels"]["beam"]
    b, w1 = e["bound"], 2 * np.pi * e["frequencies_hz"][0]
    assert not b["kg"]["definite"] and not b["linear"]["definite"]
    assert np.allclose(np.abs(b["kg"]["state"]["omega"]), [40, 0, 0])
    assert b["kg"]["min_eigenvalue"] == pytest.approx(w1 ** 2 - 40 ** 2, rel=1e-2)
    assert b["critical_spin_linear_rad_s"] == pytest.approx(w1, rel=1e-3)
    assert any("with K_G is indefinite" in w for w in e["warnings"])
    status, slow, _ = check([path, "--omega-max", 25], capsys)
    assert slow["panels"]["beam"]["bound"]["kg"]["definite"]


def _copy(run, tmp_path, edit=None, drop=None):
    out = tmp_path / "copy"
    shutil.copytree(run, out)
    if edit:
        summary = json.loads((out / "summary.json").read_text())
        summary.update(edit)
        (out / "summary.json").write_text(json.dumps(summary))
    if drop:
        (out / drop).unlink()
    return out


def _history(run, tmp_path, keep_rows=None, drop_column=None):
    out = _copy(run, tmp_path)
    lines = (out / "history.csv").read_text().splitlines()
    if keep_rows is not None:
        lines = lines[:1 + keep_rows]
    if drop_column:
        j = lines[0].split(",").index(drop_column)
        lines = [",".join(c for i, c in enumerate(x.split(",")) if i != j) for x in lines]
    (out / "history.csv").write_text("\n".join(lines) + "\n")
    return out


BAD = {
    "no directory": (lambda run, tmp: tmp / "nowhere", "not a run directory"),
    "no summary": (lambda run, tmp: _copy(run, tmp, drop="summary.json"), "not a run"),
    "another scene": (lambda run, tmp: _copy(run, tmp, edit={"scene_path": str(tmp / "x.toml")}),
                      "scene_path"),
    "unknown model": (lambda run, tmp: _copy(run, tmp, edit={"model": "rigid"}), "model"),
    "other panels": (lambda run, tmp: _copy(run, tmp, edit={"panels": {"wing": {}}}), "panels"),
    "other load cases": (lambda run, tmp: _copy(run, tmp, edit={"load_cases": {"beam": ["a1"]}}),
                         "load_cases"),
    "no history": (lambda run, tmp: _copy(run, tmp, drop="history.csv"), "history"),
    "no motion columns": (lambda run, tmp: _history(run, tmp, drop_column="hub.theta_dot"),
                          "hub.theta_dot"),
    "one row": (lambda run, tmp: _history(run, tmp, keep_rows=1), "row"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_check_run_refuses_a_directory_that_is_not_a_run_of_the_scene(case, hub, tmp_path,
                                                                      capsys):
    path, run = hub
    make, fragment = BAD[case]
    status, out, err = check([path, "--run", make(run, tmp_path)], capsys)
    lines = err.strip().splitlines()
    assert status == 2 and len(lines) == 1 and out == "", err
    assert fragment in lines[0] and "Traceback" not in err


def test_check_options_need_a_dynamic_frame(tmp_path, hub, capsys):
    path = write_scene(tmp_path, HUB.format(frame='hinge = {axis = [0, 0, 1], rate = "1"}',
                                            r0=0.0))
    for extra, key in ((["--run", hub[1]], "--run"), (["--omega-max", 5], "--omega-max")):
        status, _, err = check([path, *extra], capsys)
        assert status == 2 and len(err.strip().splitlines()) == 1
        assert key in err and "no dynamic frame" in err
