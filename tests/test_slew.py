"""A torque-driven slew of the spin-up beam (FORMULATION.md section 10): the reduced models
kg and nl against the full-order model on one mesh.

The panel is the spin-up beam's (demos/spinup_beam/scene.toml: 10 m, the 3D-stable square
section, EI = 14000 N m^2, rho A = 1.2 kg/m), its mesh coarsened to 10 quadratic elements,
the same for the three models. It is clamped on the axis of a hub with I_hub = half the
beam's rigid inertia (rho A L^3 / 3 = 400 kg m^2), turned by a torque-driven hinge from rest
by a rest-to-rest sin^2 bang-bang torque,

    tau(t) = A sin(2 pi t / T) |sin(2 pi t / T)|  for t < T = 8 s,   0 afterwards,

smooth (tau and its rate continuous), A = a I_total with a = 8 theta_f / T^2 so that a rigid
beam turns by theta_f = 1 rad; then 4 s of coast. The rigid answer in closed form (alpha =
a sin^2(2 pi t / T) on the first half, antisymmetric about T/2):

    theta_rigid = (a/2) (t^2/2 + (cos(4 pi t/T) - 1) / (4 w^2)),  w = 2 pi / T,  t <= T/2,
    theta_rigid(t) = theta_f - theta_rigid(T - t)  on the second half, theta_f after T.

Compared with full: theta - theta_rigid (the flexible part of the hub's motion, a few mrad),
theta_dot and the tip's in-plane deflection u2 (about 0.1 m): the largest difference of
each, over the rows, within 2 % of full's peak of that quantity, nl's within 1e-4. Measured:
kg 6.2e-4, 9.7e-6, 9.8e-5; nl 1.6e-6, 2.8e-7, 1.7e-6 (peaks 5.97 mrad, 0.250 rad/s,
0.105 m); at dt = 5 ms kg the same, nl 5.3e-7, 8.4e-8, 5.0e-7; with theta_f = 2 rad kg
grows 4x (2.5e-3 on theta - theta_rigid), nl does not (1.0e-6, 1.7e-7, 1.0e-6). kg's
carrier equations are first order in q and leave out the clamp moment's terms of second
order (the moment arm u times u's own acceleration); nl's hold them (the mode-pair
inertia of its basis, ``kinematics.pair_inertia``). With its clamp loads first order in
q like kg's, nl had 3.4e-3, 4.9e-5, 2.9e-4 (1.4e-2 at theta_f = 2 rad): its basis
carries the axial shortening, whose share of those terms a model linear in q then keeps
without the bending's."""

from __future__ import annotations

import json
import tomllib

import numpy as np
import pytest

from conftest import DEMOS, run_cli
from flexdyn.input.scene import dump_toml
from flexdyn.output import read_history

SPINUP = DEMOS / "spinup_beam" / "scene.toml"
T_SLEW, THETA_F, T_END = 8.0, 1.0, 12.0       # s, rad, s
HUB_RATIO = 0.5                                # I_hub / the beam's rigid inertia
DT = 0.01                                      # s: 100 steps per coupled period (~1.1 s)
MESH = {"nx": 10, "ny": 1, "layers": 1, "order": 2}
N_MODES = 8                                    # 4 in-plane, 4 out-of-plane (square section)
TOLERANCE = {"kg": 0.02, "nl": 1e-4}


def beam_inertia(data: dict) -> float:
    """int rho (x1^2 + x2^2) dV of the beam clamped on the axis (its box)."""
    beam = data["panels"]["beam"]
    rho = data["materials"][beam["material"]]["rho"]
    L, b, h = beam["length"], beam["width"], beam["thickness"]
    return rho * b * h * L ** 3 / 3 + rho * L * h * b ** 3 / 12


def slew_scene(directory) -> tuple:
    """The spin-up beam's panel and material on a torque-driven hub; (path, I_total, a)."""
    data = tomllib.loads(SPINUP.read_text())
    I_beam = beam_inertia(data)
    I_hub = HUB_RATIO * I_beam
    I_total = I_hub + I_beam
    a = 8 * THETA_F / T_SLEW ** 2
    s = f"sin(2*pi*t/{T_SLEW!r})"
    data.update(name="slew_beam", description="torque-driven sin^2 slew of the spin-up beam",
                t_end=T_END, dt=DT, output_dt=2 * DT)
    data["frames"]["hub"] = {
        "parent": "ground", "mass": 50.0,
        "inertia": [[I_hub, 0.0, 0.0], [0.0, I_hub, 0.0], [0.0, 0.0, I_hub]],
        "hinge": {"axis": [0, 0, 1],
                  "torque": f"{a * I_total!r}*where(t < {T_SLEW!r}, {s}*abs({s}), 0)"}}
    data["panels"]["beam"].update(mesh=MESH, n_modes=N_MODES)
    path = directory / "slew_beam.toml"
    path.write_text(dump_toml(data))
    return path, I_total, a


def rigid(t: np.ndarray, a: float) -> tuple[np.ndarray, np.ndarray]:
    """theta_rigid, theta_dot_rigid of the sin^2 bang-bang (module docstring)."""
    w = 2 * np.pi / T_SLEW

    def first_half(s):
        return ((a / 2) * (s ** 2 / 2 + (np.cos(2 * w * s) - 1) / (4 * w ** 2)),
                (a / 2) * (s - np.sin(2 * w * s) / (2 * w)))

    theta1, rate1 = first_half(np.minimum(t, T_SLEW / 2))
    theta2, rate2 = first_half(np.clip(T_SLEW - t, 0.0, T_SLEW / 2))
    theta_f = a * T_SLEW ** 2 / 8
    theta = np.where(t <= T_SLEW / 2, theta1, np.where(t < T_SLEW, theta_f - theta2, theta_f))
    rate = np.where(t <= T_SLEW / 2, rate1, np.where(t < T_SLEW, rate2, 0.0))
    return theta, rate


@pytest.fixture(scope="module")
def slew_runs(tmp_path_factory, cache_env):
    """kg, nl and full on the slew scene: per model its quantities on the rows."""
    out = tmp_path_factory.mktemp("slew")
    path, I_total, a = slew_scene(out)
    runs = {}
    for model in ("full", "kg", "nl"):
        r = run_cli(["run", path, "--model", model, "--out", out / model, "--no-plots"],
                    cache_env)
        assert r.returncode == 0, r.stdout + r.stderr
        summary = json.loads((out / model / "summary.json").read_text())
        columns, data = read_history(out / model / "history.csv")
        t = data[:, 0]

        def col(name):
            return data[:, 1 + columns.index(name)]

        theta_r, rate_r = rigid(t, a)
        runs[model] = {"t": t, "error": col("hub.theta") - theta_r, "rate": col("hub.theta_dot"),
                       "rate_error": col("hub.theta_dot") - rate_r, "tip": col("beam.tip.u2"),
                       "torque": col("hub.torque"), "summary": summary}
    return runs, I_total, a


def relative_difference(model: dict, full: dict, key: str) -> float:
    """max |x_model - x_full| / max |x_full| over the rows."""
    return float(np.abs(model[key] - full[key]).max() / np.abs(full[key]).max())


def test_full_slew_is_the_rigid_one_plus_a_flexible_part(slew_runs):
    """The reference itself: it reaches t_end stably on the reduced models' rows; the
    torque it applied is the law's; the beam bends by about 1 % of its length; theta -
    theta_rigid is small against theta_f yet well resolved (mrad), and after the torque the
    hub coasts about the rigid final angle (the rest-to-rest impulse is zero)."""
    runs, I_total, a = slew_runs
    full = runs["full"]
    t = full["t"]
    assert full["summary"]["stable"] and t[-1] == pytest.approx(T_END)
    for model in ("kg", "nl"):
        np.testing.assert_allclose(runs[model]["t"], t, rtol=0, atol=1e-9)
    s = np.sin(2 * np.pi * t / T_SLEW)
    np.testing.assert_allclose(full["torque"], np.where(t < T_SLEW, a * I_total * s * np.abs(s), 0),
                               rtol=0, atol=1e-9 * a * I_total)
    e, tip = np.abs(full["error"]).max(), np.abs(full["tip"]).max()
    assert 1e-3 < e < 2e-2 * THETA_F, e
    assert 0.05 < tip < 0.2, tip
    coast = t > T_SLEW
    assert np.abs(full["error"][coast]).max() < 2 * e


@pytest.mark.parametrize("model", ["kg", "nl"])
def test_reduced_slew_follows_full(slew_runs, model):
    """kg and nl against full on one mesh: theta - theta_rigid, theta_dot and the tip's
    in-plane deflection within 2 % of full's peaks, nl's within 1e-4 (module docstring)."""
    runs, _, _ = slew_runs
    full, reduced = runs["full"], runs[model]
    assert reduced["summary"]["stable"], reduced["summary"]["reason"]
    d = {key: relative_difference(reduced, full, key)
         for key in ("error", "rate", "rate_error", "tip")}
    message = (f"{model} vs full: theta - theta_rigid {d['error']:.2e} (full's peak "
               f"{np.abs(full['error']).max():.4g} rad), theta_dot {d['rate']:.2e} (peak "
               f"{np.abs(full['rate']).max():.4g} rad/s), theta_dot - theta_dot_rigid "
               f"{d['rate_error']:.2e} (peak {np.abs(full['rate_error']).max():.4g} rad/s), "
               f"tip u2 {d['tip']:.2e} (peak {np.abs(full['tip']).max():.4g} m); online "
               f"{reduced['summary']['wall_time_s']['online']:.3g} s, full "
               f"{full['summary']['wall_time_s']['online']:.3g} s")
    print(message)
    for key in ("error", "rate", "tip"):
        assert d[key] <= TOLERANCE[model], message


def test_slew_demo_runs_coarse(tmp_path, cache_env):
    """demos/slew/run_demo.py --coarse (4 x 2 elements, 6 modes, 16 s) runs both scenes and
    every model, prints the table and writes the figures, so the demo does not rot."""
    import subprocess
    import sys

    r = subprocess.run([sys.executable, str(DEMOS / "slew" / "run_demo.py"), "--coarse",
                        "--out", str(tmp_path)], env=cache_env, capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    for name in ("bangbang", "pd"):
        assert f"## {name}:" in r.stdout
        for model in ("rigid", "kg", "nl", "full"):
            assert f"| {model} |" in r.stdout
        assert (tmp_path / f"fig_{name}.png").stat().st_size > 10_000
        for model in ("kg", "nl", "full"):
            summary = json.loads((tmp_path / name / model / "summary.json").read_text())
            assert summary["stable"] and summary["t_reached"] == pytest.approx(16.0)
    assert (tmp_path / "table.md").read_text().count("| full |") == 2
