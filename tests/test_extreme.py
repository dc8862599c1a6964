"""Extreme cases (demos/extreme/): the reduced models at coarse resolution, each against
what the physics allows -- bounded where it is bounded, reported unstable (exit 3, naming
the panel) where the conventional model really fails, high-frequency content damped as
rho_inf says, exact zeros where nothing moves, secular (linear) growth at resonance.

Runs go through ``flexdyn.cli.main`` in this process (the same code path as the command,
without paying the DOLFINx import per run); the full-order model is not used yet.
TODO(full): where a scene says "bounded", also compare the kg history with --model full
(relative L2 error per FORMULATION.md section 6) once it lands.
"""

from __future__ import annotations

import csv
import json
import math
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import DEMOS
from flexdyn import cli
from flexdyn.timestep.integrate import integrate
from flexdyn.kinematics.motion import active_scalars
from flexdyn.models.modal_operators import SCALARS, reduced_operators
from flexdyn.models.modal_system import ReducedSystem
from flexdyn.input.scene import load_scene

EXTREME = DEMOS / "extreme"


def scene_path(name: str) -> Path:
    return EXTREME / f"{name}.toml"


def run(scene, out: Path, *args) -> tuple[int, dict, dict]:
    """``flexdyn run SCENE --out OUT --no-plots ARGS`` in-process: status, summary, history."""
    status = cli.main(["--quiet", "run", str(scene), "--out", str(out), "--no-plots",
                       *map(str, args)])
    summary = json.loads((out / "summary.json").read_text())
    with open(out / "history.csv") as fh:
        rows = list(csv.reader(fh))
    history = {name: np.array([float(r[i]) for r in rows[1:]]) for i, name in enumerate(rows[0])}
    return status, summary, history


def largest_peak(summary: dict) -> float:
    return max(p["value"] for p in summary["peaks"].values())


def assert_linear_reported_unstable(status: int, summary: dict, panel: str) -> None:
    assert status == 3
    assert summary["stable"] is False
    assert f"panel {panel}" in summary["reason"]
    assert "definiteness" in summary["reason"]
    assert summary["t_reached"] < summary["t_end"]


def assert_bounded(status: int, summary: dict, history: dict, limit: float) -> None:
    assert status == 0, summary["reason"]
    assert summary["stable"] is True and summary["reason"] == ""
    assert summary["t_reached"] == pytest.approx(summary["t_end"])
    assert all(np.isfinite(v).all() for v in history.values())
    assert largest_peak(summary) < limit


# --- supercritical spin -------------------------------------------------------------------


def test_supercritical_beam_kg_bounded_linear_reported(tmp_path):
    path = scene_path("supercritical_beam")
    assert "spinup(10, 15)" in path.read_text()
    status, s, h = run(path, tmp_path / "kg", "--model", "kg")
    assert_bounded(status, s, h, limit=0.15 * 10.0)   # tenths of a metre, < 15 % of L
    after = h["t"] > 20.0                              # 5 s after the spin-up: settled
    assert np.abs(h["beam.tip.u2"][after]).max() < 0.5 * s["peaks"]["beam.tip.u2"]["value"]
    status, s, _ = run(path, tmp_path / "linear", "--model", "linear")
    assert_linear_reported_unstable(status, s, "beam")


def test_supercritical_plate_ten_times_first_frequency(tmp_path):
    path = scene_path("supercritical_plate")
    status, s, h = run(path, tmp_path / "kg", "--model", "kg")
    f1 = s["frequencies_hz"]["plate"][0]
    assert f1 == pytest.approx(0.42, rel=0.02)             # the paper plate's first mode
    assert "spinup(26.5, 60)" in path.read_text()
    assert 26.5 == pytest.approx(10 * 2 * math.pi * f1, rel=0.02)
    assert s["load_cases"]["plate"] == ["alpha2", "w22"]    # spin about the panel's x2
    assert_bounded(status, s, h, limit=0.15 * 2.0)
    status, s, _ = run(path, tmp_path / "linear", "--model", "linear")
    assert_linear_reported_unstable(status, s, "plate")
    # the conventional model fails once the spin passes omega1, early in the spin-up
    assert s["t_reached"] < 30.0


# --- violent spin-up ------------------------------------------------------------------


def test_violent_spinup(tmp_path):
    path = scene_path("violent_spinup")
    status, s, h = run(path, tmp_path / "kg", "--model", "kg")
    # bounded (no runaway), though far outside the linearized range: it must say so
    assert_bounded(status, s, h, limit=2 * 10.0)
    assert any("outside its range" in w for w in s["warnings"])
    late, early = h["t"] > 5.0, (h["t"] > 0.5) & (h["t"] <= 5.0)
    u2 = np.abs(h["beam.tip.u2"])                 # the oscillation is held: it does not grow
    assert u2[late].max() <= 1.001 * u2[early].max()
    assert u2.max() == pytest.approx(s["peaks"]["beam.tip.u2"]["value"], rel=1e-10)
    status, s, _ = run(path, tmp_path / "linear", "--model", "linear")
    assert_linear_reported_unstable(status, s, "beam")


# --- very thin panel ------------------------------------------------------------------

def euler_bernoulli(panel, count=2) -> np.ndarray:
    """Cantilever bending frequencies (rad/s) through the thickness (nu = 0 in the scene)."""
    E, rho = panel.material.E, panel.material.rho
    bl2 = np.array([3.5160, 22.0345, 61.6972, 120.902])[:count]
    return bl2 * math.sqrt(E * panel.thickness ** 2 / (12 * rho * panel.length ** 4))


def _thin_variant(tmp_path, thickness: float) -> Path:
    text = scene_path("thin_panel").read_text()
    assert "thickness = 1.0e-4" in text
    path = tmp_path / "thin.toml"
    ratio = thickness / 1e-4                    # keep the spin at ten times omega1 (~ h)
    assert 'rate = "spinup(5, 10)"' in text
    path.write_text(text.replace("thickness = 1.0e-4", f"thickness = {thickness!r}")
                    .replace('rate = "spinup(5, 10)"', f'rate = "spinup({5 * ratio:g}, 10)"'))
    return path


def test_very_thin_panel_modes_and_kg_spinup(tmp_path):
    """thickness/length = 1e-4: Euler-Bernoulli frequencies (thickness coordinates,
    flexdyn/fem/thickness.py; tests/test_thin.py), kg stable through the spin-up, linear
    reported."""
    path = scene_path("thin_panel")
    scene = load_scene(path)
    panel = scene.panels["strip"]
    assert panel.thickness / panel.length == pytest.approx(1e-4)
    red = reduced_operators(panel, 4, ())
    np.testing.assert_allclose(np.sqrt(red.eigenvalues), euler_bernoulli(panel, 4), rtol=5e-3)
    status, s, h = run(path, tmp_path / "kg", "--model", "kg")
    # the strip's bending stiffness is 1000 times the 1e-3 variant's: before the spin
    # stiffens it, the spin-up's angular acceleration bends it by metres (static estimate
    # 11 alpha rho A L^5 / (120 E I) ~ 3 m), far outside a model linearized in q, and said so
    assert_bounded(status, s, h, limit=5 * panel.length)
    assert any("outside its range" in w for w in s["warnings"])
    status, s, _ = run(path, tmp_path / "linear", "--model", "linear")
    assert_linear_reported_unstable(status, s, "strip")


def test_thin_panel_at_the_resolvable_limit(tmp_path):
    """thickness/length = 1e-3 (ten times the scene's): Euler-Bernoulli frequencies, kg
    bounded and linear (ten times past the first frequency) reported."""
    path = _thin_variant(tmp_path, 1e-3)
    panel = load_scene(path).panels["strip"]
    red = reduced_operators(panel, 2, ())
    np.testing.assert_allclose(np.sqrt(red.eigenvalues), euler_bernoulli(panel), rtol=5e-3)
    status, s, h = run(path, tmp_path / "kg", "--model", "kg")
    # a string-like strip lags a fifth of its length behind a 10 rad/s^2 spin-up: bounded,
    # outside the linearized range, and said so
    assert_bounded(status, s, h, limit=0.3 * panel.length)
    late = h["t"] > 12.0
    assert np.abs(h["strip.tip.u3"][late]).max() < 0.05 * panel.length
    status, s, _ = run(path, tmp_path / "linear", "--model", "linear")
    assert_linear_reported_unstable(status, s, "strip")


# --- many stiff modes, a long step --------------------------------------------------------


@pytest.fixture(scope="module")
def stiff_system():
    scene = load_scene(scene_path("stiff_modes"))
    panel = scene.panels["plate"]
    red = reduced_operators(panel, panel.n_modes, active_scalars(scene, panel, scene.t_end))
    return scene, red, ReducedSystem(red, scene, panel, with_kg=True)


def test_stiff_modes_cli_bounded_at_long_step(tmp_path):
    path = scene_path("stiff_modes")
    status, s, h = run(path, tmp_path / "long", "--dt", "0.01")
    assert s["n_modes"]["plate"] == 60 and s["rho_inf"] == 0.5 and s["dt"] == 0.01
    w_max = 2 * math.pi * s["frequencies_hz"]["plate"][-1]
    assert w_max * s["dt"] > 100                    # the step is far above the top periods
    assert_bounded(status, s, h, limit=0.01)
    # the resolved (low-mode) answer is still right: against a step 4 times smaller
    status, fine, _ = run(path, tmp_path / "fine", "--dt", "0.0025")
    assert status == 0
    ref = fine["peaks"]["plate.tip.u3"]["value"]
    assert s["peaks"]["plate.tip.u3"]["value"] == pytest.approx(ref, rel=0.03)


def test_stiff_modes_high_modal_amplitudes_tiny(stiff_system):
    scene, red, system = stiff_system
    traj = integrate(system, scene.t_end, scene.dt, rho_inf=scene.rho_inf)
    assert traj.completed
    w_dt = np.sqrt(red.eigenvalues) * traj.dt
    high = w_dt > 20
    assert high.sum() >= 20
    q = np.abs(traj.d)
    # the high modes follow only their quasi-static share |Q_i| / lambda_i (no transient
    # left in them), orders of magnitude below the first mode
    _, _, Q = system.evaluate(traj.t)
    quasi_static = np.abs(Q).max(axis=0) / red.eigenvalues
    assert (q[:, high].max(axis=0) <= 1.5 * quasi_static[high] + 1e-15).all()
    assert q[:, high].max() < 1e-3 * q[:, 0].max()


def amplification_radius(rho_inf: float, w_dt: float) -> float:
    """Spectral radius of generalized-alpha (Chung & Hulbert 1993) for q'' + w^2 q = 0 at
    w dt, from the method's definition (written out here independently of integrate.py)."""
    am = (2 * rho_inf - 1) / (rho_inf + 1)
    af = rho_inf / (rho_inf + 1)
    g = 0.5 - am + af
    b = 0.25 * (1 - am + af) ** 2
    w2, h = w_dt ** 2, 1.0                        # time in units of dt
    # unknowns x1 = (d1, v1, a1), known x0 = (d0, v0, a0):  A x1 = B x0
    A = np.array([[1, 0, -b * h * h], [0, 1, -g * h], [(1 - af) * w2, 0, 1 - am]])
    B = np.array([[1, h, (0.5 - b) * h * h], [0, 1, (1 - g) * h], [-af * w2, 0, -am]])
    return float(np.abs(np.linalg.eigvals(np.linalg.solve(A, B))).max())


@pytest.mark.parametrize("rho_inf", [0.0, 0.5, 0.8])
def test_stiff_modes_transient_decays_as_rho_inf(stiff_system, rho_inf):
    """A unit transient put into the modes with omega*dt >> 1 decays like rho_inf**k.

    The system is linear, so the difference of the runs from q0 and from 0 is the free
    response to q0 alone (the forcing cancels)."""
    scene, red, system = stiff_system
    w_dt = np.sqrt(red.eigenvalues) * scene.dt
    high = w_dt > 50
    q0 = np.where(high, 1.0, 0.0)
    t_end = 40 * scene.dt
    a = integrate(system, t_end, scene.dt, rho_inf=rho_inf, q0=q0)
    b = integrate(system, t_end, scene.dt, rho_inf=rho_inf)
    free = np.abs(a.d - b.d)[:, high].max(axis=1)       # per step k = 0..40
    k = np.arange(len(free))
    # the slowest of the high modes decays per step by the method's spectral radius at
    # its omega*dt, which tends to rho_inf as omega*dt -> infinity
    radius = amplification_radius(rho_inf, w_dt[high].min())
    assert radius == pytest.approx(rho_inf, abs=0.1)
    # (near-)repeated roots allow a polynomial factor; 1e-9: round-off floor
    envelope = 10 * (k + 1) ** 2 * radius ** k + 1e-9
    assert (free[3:] <= envelope[3:]).all(), free
    if free[20] > 1e-8:
        assert (free[40] / free[20]) ** (1 / 20) <= 1.1 * radius
    # and the low modes are not swamped by it
    assert np.abs(a.d - b.d)[:, ~high].max() < 1e-3


def test_stiff_modes_undamped_when_rho_inf_is_one(stiff_system):
    scene, red, system = stiff_system
    high = np.sqrt(red.eigenvalues) * scene.dt > 50
    q0 = np.where(high, 1.0, 0.0)
    a = integrate(system, 40 * scene.dt, scene.dt, rho_inf=1.0, q0=q0)
    b = integrate(system, 40 * scene.dt, scene.dt, rho_inf=1.0)
    assert np.abs(a.d - b.d)[-1, high].max() > 0.5       # the trapezoidal rule keeps it


def test_rho_inf_cli_option_overrides_scene(tmp_path):
    status, s, _ = run(scene_path("stiff_modes"), tmp_path / "r", "--rho-inf", "0.2",
                       "--t-end", "0.5")
    assert status == 0 and s["rho_inf"] == 0.2


# --- long run -------------------------------------------------------------------------


@pytest.mark.parametrize("model", ["kg", "linear"])
def test_long_run_1e5_steps_bounded(tmp_path, model):
    path = scene_path("long_run")
    t0 = time.perf_counter()
    status, s, h = run(path, tmp_path / model, "--model", model)
    wall = time.perf_counter() - t0
    steps = round(s["t_end"] / s["dt"])
    assert steps == 100_000
    print(f"\nlong run ({model}): {steps} steps, wall {wall:.2f} s "
          f"(offline {s['wall_time_s']['offline']:.2f} s, online {s['wall_time_s']['online']:.2f} s)")
    assert_bounded(status, s, h, limit=0.1)
    u = np.abs(h["strip.tip.u3"])
    n = len(u) // 10
    assert u.max() > 1e-3                            # something happens
    # and it never grows: the low modes beat (barely damped), so compare windows' maxima
    # to 1 %; a growth of 1e-7 per step would already show as 1 % over the run
    assert u[-n:].max() <= u[:n].max() * 1.01
    assert u[-n:].max() >= u[:n].max() * (0.5 if model == "kg" else 0.9)


# --- tumbling -------------------------------------------------------------------------


def test_tumbling_all_twelve_load_cases(tmp_path):
    path = scene_path("tumbling")
    status, s, h = run(path, tmp_path / "kg", "--model", "kg")
    assert s["load_cases"]["plate"] == list(SCALARS)
    assert len(s["load_cases"]["plate"]) == 12
    assert_bounded(status, s, h, limit=0.05 * 0.5)
    kg_peak = s["peaks"]["plate.tip.u3"]["value"]
    status, s, h = run(path, tmp_path / "linear", "--model", "linear")
    assert s["load_cases"]["plate"] == []
    assert_bounded(status, s, h, limit=0.05 * 0.5)
    # slow tumbling: the geometric stiffness is a small correction here
    assert s["peaks"]["plate.tip.u3"]["value"] == pytest.approx(kg_peak, rel=0.1)


# --- no motion ------------------------------------------------------------------------


NO_MOTION_VARIANTS = {
    "fixed frame": None,
    "hinge rate 0": ('origin = [1.0, 2.0, 3.0]',
                     'origin = [1.0, 2.0, 3.0]\nhinge = {axis = [1, 1, 0], rate = "0*t"}'),
    "omega zero": ('origin = [1.0, 2.0, 3.0]',
                   'origin = [1.0, 2.0, 3.0]\nomega = [0, "0*sin(t)", 0]\nvelocity = [5, 0, 0]'),
}


@pytest.mark.parametrize("variant", sorted(NO_MOTION_VARIANTS))
@pytest.mark.parametrize("model", ["kg", "linear"])
def test_no_motion_exactly_zero(tmp_path, variant, model):
    path = scene_path("no_motion")
    change = NO_MOTION_VARIANTS[variant]
    if change is not None:
        text = path.read_text()
        assert change[0] in text
        path = tmp_path / "scene.toml"
        path.write_text(text.replace(change[0], change[1]))
    status, s, h = run(path, tmp_path / "out", "--model", model)
    assert status == 0 and s["stable"] is True and s["warnings"] == []
    assert s["load_cases"]["plate"] == []
    assert len(h["t"]) > 10
    for name, values in h.items():
        if name != "t":
            assert (values == 0.0).all(), name
    assert all(p["value"] == 0.0 for p in s["peaks"].values())


# --- resonant forcing -----------------------------------------------------------------


def cantilever_mode_factor(n: int = 4001) -> float:
    """psi(L) int_0^L x psi dx / int_0^L psi^2 dx for the first Euler-Bernoulli cantilever
    mode psi, with L = 1: the tip's secular slope is a/2 times it (see the test)."""
    bl = 1.8751040687119611
    sigma = (math.cosh(bl) + math.cos(bl)) / (math.sinh(bl) + math.sin(bl))
    x = np.linspace(0.0, 1.0, n)
    psi = np.cosh(bl * x) - np.cos(bl * x) - sigma * (np.sinh(bl * x) - np.sin(bl * x))
    return float(psi[-1] * np.trapz(x * psi, x) / np.trapz(psi * psi, x))


def test_resonant_forcing_grows_linearly(tmp_path):
    """theta_dot = a sin(w1 t): the modal force F cos(w1 t), F = a w1 int rho A x phi dx,
    gives q = F t sin(w1 t) / (2 w1), so the tip envelope grows at a/2 psi(L) int x psi /
    int psi^2 (w1 cancels): a secular, linear growth, not an exponential one."""
    path = scene_path("resonant")
    scene = load_scene(path)
    panel = scene.panels["strip"]
    red = reduced_operators(panel, panel.n_modes, active_scalars(scene, panel, scene.t_end))
    w1 = math.sqrt(red.eigenvalues[0])
    assert w1 == pytest.approx(euler_bernoulli(panel, 1)[0], rel=0.01)
    assert "0.01*sin(51.75*t)" in path.read_text()
    assert w1 == pytest.approx(51.75, rel=2e-3)      # the scene's w1 is this mesh's
    exact = tmp_path / "resonant.toml"                # at the computed w1 exactly
    exact.write_text(path.read_text().replace("51.75*t", f"{w1!r}*t"))
    status, s, h = run(exact, tmp_path / "kg", "--model", "kg")
    assert_bounded(status, s, h, limit=0.1)

    t, u = h["t"], h["strip.tip.u3"]
    period = 2 * math.pi / w1
    edges = np.arange(0.0, t[-1] + 1e-12, period)
    mids, env = [], []
    for lo, hi in zip(edges[:-1], edges[1:]):
        inside = (t >= lo) & (t < hi)
        mids.append(0.5 * (lo + hi))
        env.append(np.abs(u[inside]).max())
    mids, env = np.array(mids), np.array(env)
    slope, intercept = np.polyfit(mids, env, 1)
    fit = slope * mids + intercept
    r2 = 1 - np.sum((env - fit) ** 2) / np.sum((env - env.mean()) ** 2)
    assert r2 > 0.995, r2                            # linear in time
    theory = 0.01 / 2 * cantilever_mode_factor()     # a = 0.01 rad/s, L = 1 m
    assert slope == pytest.approx(theory, rel=0.05)
    half = len(env) // 2
    # not exponential: doubling the time doubles the envelope (e^{...} would square it)
    assert env[-1] / env[half - 1] == pytest.approx(mids[-1] / mids[half - 1], rel=0.1)
