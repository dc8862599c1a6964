"""What the panels do to the carrier (FORMULATION.md sections 7, 8, gravity): clamp loads and
drive torques against rigid-body mechanics and the full model's own field, Rayleigh damping
against the modal damping ratios, gravity against the static cantilever, in every model.
Coarse meshes and short horizons (the whole file is well under two minutes)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import DEMOS, run_cli, write_scene
from flexdyn import models
from flexdyn.models.driver import RunOptions
from flexdyn.input.scene import load_scene

MODELS = ("linear", "kg", "nl", "full")


def run(scene_path, model, out, **kw):
    """Run ``model`` in-process (no plots); returns (columns, data)."""
    scene = load_scene(scene_path)
    opts = RunOptions(model=model, out=out, plots=False, quiet=True, **kw)
    result = models.run(scene, opts)
    assert result.summary["stable"], result.summary["reason"]
    return result.columns, result.history, result.summary


def col(columns, data, name):
    return data[:, 1 + columns.index(name)]


def spinup(t, Omega, T):
    """theta_dot and theta_ddot of spinup(Omega, T) (closed form, t < T)."""
    rate = Omega / T * (t - T / (2 * np.pi) * np.sin(2 * np.pi * t / T))
    acc = Omega / T * (1 - np.cos(2 * np.pi * t / T))
    return np.where(t < T, rate, Omega), np.where(t < T, acc, 0.0)


# --- rigid limit -----------------------------------------------------------------------------

RIGID = """
name = "rigid"
t_end = 1.0
dt = {dt}
output_dt = 0.01
[materials.stiff]
E = 1e13
nu = 0.3
rho = 1000.0
[frames.hub]
hinge = {{axis = [0, 0, 1], rate = "spinup(2, 1)"}}
{hub}
[frames.arm]
parent = "hub"
origin = [{r}, 0, 0]
rotation = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]
[panels.beam]
frame = "arm"
length = 1.0
width = 0.02
thickness = 0.02
material = "stiff"
mesh = {{nx = 6, ny = 1, layers = 1, order = 2}}
n_modes = 4
"""


def rigid_inertia(rho=1000.0, A=4e-4, w=0.02, r=0.3, L=1.0):
    """I_z of a straight prismatic beam from radius r to r + L, square section w x w."""
    return rho * A * ((r + L) ** 3 - r ** 3) / 3 + rho * A * L * w * w / 12


@pytest.mark.parametrize("model", MODELS)
def test_rigid_limit_drive_torque(model, tmp_path):
    """A very stiff beam (first frequency ~7000 rad/s) on an arm at radius 0.3 m of a hub
    spun up in 1 s: the hub's drive torque is I alpha with I the beam's rigid moment of
    inertia about the axis, rho A ((r + L)^3 - r^3) / 3 (+ its section's), within a
    fraction of a percent; a hub inertia I_hub adds I_hub alpha (and its mass, centred on
    the axis, nothing)."""
    I_hub = 0.75
    torques = {}
    for hub in ("", f"mass = 40.0\ninertia = [[0.4, 0, 0], [0, 0.4, 0], [0, 0, {I_hub}]]"):
        if model == "full" and not hub:
            continue
        path = write_scene(tmp_path, RIGID.format(dt=0.01 if model == "full" else 0.002, hub=hub,
                                                  r=0.3), name=f"rigid{len(hub)}.toml")
        cols, data, summary = run(path, model, tmp_path / f"{model}{len(hub)}")
        t = data[:, 0]
        _, alpha = spinup(t, 2.0, 1.0)
        expected = (rigid_inertia() + (I_hub if hub else 0.0)) * alpha
        tau = col(cols, data, "hub.torque")
        assert np.abs(tau - expected).max() < 2e-3 * np.abs(expected).max(), model
        torques[bool(hub)] = tau
        assert summary["peak_drive_torque"]["hub"]["value"] == pytest.approx(
            np.abs(tau).max())
    if len(torques) == 2:
        _, alpha = spinup(data[:, 0], 2.0, 1.0)
        np.testing.assert_allclose(torques[True] - torques[False], I_hub * alpha,
                                   atol=1e-6 * I_hub * alpha.max())


TWO_LINK = """
name = "two_link"
t_end = 1.5
dt = 0.002
output_dt = 0.01
[materials.stiff]
E = 1e13
nu = 0.3
rho = 1000.0
[frames.hub]
hinge = {axis = [0, 0, 1], rate = "t**2*(3 - t)"}
[frames.arm]
parent = "hub"
origin = [0.4, 0, 0]
hinge = {axis = [0, 0, 1], angle = "0.6*(1 - cos(2*t))**2"}
[panels.beam]
frame = "arm"
length = 1.0
width = 0.02
thickness = 0.02
material = "stiff"
mesh = {nx = 6, ny = 1, layers = 1, order = 2}
n_modes = 4
"""


def test_two_link_chain_torques_match_the_planar_manipulator(tmp_path):
    """A stiff beam on an arm hinged at radius r of a hub, both hinges about z (a planar
    two-link manipulator): the hub's and the arm's drive torques against the textbook
    equations of motion (Spong, Hutchinson & Vidyasagar, ch. 7) with link 2 the beam
    (mass m, centre at l = L/2, inertia I_c about it):
    tau2 = (I_c + m l^2)(a1 + a2) + m r l (cos q2 a1 + sin q2 w1^2),
    tau1 = (I_c + m (r^2 + l^2 + 2 r l cos q2)) a1 + (I_c + m l^2 + m r l cos q2) a2
           - m r l sin q2 (2 w1 w2 + w2^2)."""
    cols, data, _ = run(write_scene(tmp_path, TWO_LINK), "kg", tmp_path / "kg")
    t = data[:, 0]
    w1, a1 = t ** 2 * (3 - t), 6 * t - 3 * t ** 2
    c, s2 = np.cos(2 * t), np.sin(2 * t)
    q2, w2 = 0.6 * (1 - c) ** 2, 2.4 * (1 - c) * s2
    a2 = 4.8 * (s2 ** 2 + (1 - c) * c)
    m, r, l, w = 1000.0 * 4e-4, 0.4, 0.5, 0.02
    I_c = m * (4 * l * l + w * w) / 12
    tau2 = (I_c + m * l * l) * (a1 + a2) + m * r * l * (np.cos(q2) * a1 + np.sin(q2) * w1 ** 2)
    tau1 = ((I_c + m * (r * r + l * l + 2 * r * l * np.cos(q2))) * a1
            + (I_c + m * l * l + m * r * l * np.cos(q2)) * a2
            - m * r * l * np.sin(q2) * (2 * w1 * w2 + w2 ** 2))
    for name, expected in (("hub", tau1), ("arm", tau2)):
        got = col(cols, data, f"{name}.torque")
        assert np.abs(got - expected).max() < 2e-3 * np.abs(expected).max(), name


# --- spin-up beam: kg against full, and the reaction against -int rho a dV ------------------

def spinup_scene(directory) -> "Path":
    """The spin-up beam (demos/spinup_beam/scene.toml, 3D-stable section) over its first
    4 s, coarse: 10 elements, 6 modes, a row every 0.02 s."""
    from flexdyn.input.scene import write_scene as derive

    return derive(DEMOS / "spinup_beam" / "scene.toml",
                  {"t_end": 4.0, "output_dt": 0.02, "panels.beam.mesh.nx": 10,
                   "panels.beam.n_modes": 6}, directory / "spinup.toml")


def simpson_weights(points: np.ndarray) -> np.ndarray:
    """int N_i dV of every node of a tensor-product mesh of quadratic boxes: products of
    1D Simpson weights (h/6, 4h/6, h/6) of each axis's node line."""
    w = np.ones(len(points))
    for k in range(3):
        x = np.unique(np.round(points[:, k], 8))
        w1 = np.zeros(len(x))
        for e in range(0, len(x) - 1, 2):
            h = x[e + 2] - x[e]
            w1[e:e + 3] += np.array([1, 4, 1]) * h / 6
        w *= w1[np.searchsorted(x, np.round(points[:, k], 8))]
    return w


def field_loads(xdmf, rho, Omega, T):
    """F and M_O (frame = panel axes) from the full model's written field:
    -int rho a dV and -int (X + u) x rho a dV with a = alpha x (X + u) + omega x (omega x
    (X + u)) + 2 omega x u_t + u_tt, u_t and u_tt by central differences in time, the
    integrals by the Simpson node weights (exact for the quadratic field)."""
    import meshio

    reader = meshio.xdmf.TimeSeriesReader(str(xdmf))
    X, _ = reader.read_points_cells()
    steps = [reader.read_data(k) for k in range(reader.num_steps)]
    t = np.array([s[0] for s in steps])
    u = np.array([s[1]["u"] for s in steps])
    w = rho * simpson_weights(X)
    h = t[1] - t[0]
    u_t = (u[2:] - u[:-2]) / (2 * h)
    u_tt = (u[2:] - 2 * u[1:-1] + u[:-2]) / h ** 2
    rate, acc = spinup(t[1:-1], Omega, T)
    e3 = np.array([0.0, 0.0, 1.0])
    F, M = [], []
    for k in range(len(t) - 2):
        r = X + u[k + 1]
        om, al = rate[k] * e3, acc[k] * e3
        a = (np.cross(al, r) + np.cross(om, np.cross(om, r)) + 2 * np.cross(om, u_t[k])
             + u_tt[k])
        F.append(-(w[:, None] * a).sum(axis=0))
        M.append(-(w[:, None] * np.cross(r, a)).sum(axis=0))
    return t[1:-1], np.array(F), np.array(M)


def rel_l2(a, b):
    return np.linalg.norm(a - b) / np.linalg.norm(b)


def test_spinup_beam_kg_torque_matches_full_and_reaction_matches_field(tmp_path):
    """The 3D-stable spin-up beam during the first 4 s of its spin-up to 4 rad/s: the kg
    drive torque against the full model's (relative L2 within 2 %); the full model's clamp
    force and moment, reactions at the clamped dofs, against -int rho a dV and
    -int (X + u) x rho a dV computed here from its written displacement field."""
    path = spinup_scene(tmp_path)
    cf, full, _ = run(path, "full", tmp_path / "full", dt=0.02)
    ck, kg, _ = run(path, "kg", tmp_path / "kg", dt=0.02)
    tau_f = col(cf, full, "hub.torque")
    tau_k = np.interp(full[:, 0], kg[:, 0], col(ck, kg, "hub.torque"))
    assert np.abs(tau_f).max() > 10.0
    assert rel_l2(tau_k, tau_f) < 0.02
    # the flexible part of the torque (beyond the rigid I alpha) is resolved, not noise
    _, alpha = spinup(full[:, 0], 4.0, 15.0)
    rigid = 1.2 * 10.0 ** 3 / 3 * alpha
    assert np.abs(tau_f - rigid).max() > 0.01 * np.abs(rigid).max()
    t, F, M = field_loads(tmp_path / "full" / "fields_beam.xdmf", 200.0, 4.0, 15.0)
    rows = np.searchsorted(full[:, 0], t - 1e-9)
    F_hist = np.column_stack([col(cf, full, f"beam.clamp.F{k}")[rows] for k in (1, 2)])
    assert rel_l2(F_hist, F[:, :2]) < 0.01
    assert rel_l2(col(cf, full, "beam.clamp.M3")[rows], M[:, 2]) < 0.01


# --- Rayleigh damping -------------------------------------------------------------------------

PULSE = """
name = "pulse"
t_end = 2.0
dt = 0.006
rho_inf = 1.0
[materials.steel]
E = 2e11
nu = 0.0
rho = 7800.0
[frames.hub]
hinge = {axis = [0, 1, 0], rate = "where(t < 0.25, 0.2*(1 - cos(2*pi*t/0.25)), 0)"}
[panels.beam]
frame = "hub"
length = 1.0
width = 0.02
thickness = 0.005
material = "steel"
mesh = {nx = 10, ny = 1, layers = 1, order = 2}
n_modes = 4
damping = {alpha = 0.5, beta = 8e-4}
"""


def fitted_damping_ratio(t, u, after):
    """zeta from the logarithmic decrement of the extrema of u(t) after ``after``: each
    extremum refined by a parabola through its three samples, ln|u| fitted linearly
    against time (slope -zeta w_n), the damped period from the extrema's spacing."""
    i = np.nonzero((t[1:-1] > after) & (np.abs(u[1:-1]) >= np.abs(u[:-2]))
                   & (np.abs(u[1:-1]) > np.abs(u[2:])))[0] + 1
    a, b, c = u[i - 1], u[i], u[i + 1]
    shift = 0.5 * (a - c) / (a - 2 * b + c)
    h = t[1] - t[0]
    times, peaks = t[i] + shift * h, np.abs(b - 0.25 * (a - c) * shift)
    slope = np.polyfit(times, np.log(peaks), 1)[0]
    w_d = np.pi / np.mean(np.diff(times))
    delta = -2 * np.pi * slope / w_d
    return delta / np.sqrt(4 * np.pi ** 2 + delta ** 2), len(times)


@pytest.mark.parametrize("model", ("kg", "nl", "full"))
def test_damped_free_decay_follows_modal_damping_ratio(model, tmp_path, cache_env):
    """A steel cantilever on a hinge turned by a 0.25 s pulse of angular acceleration
    (rate back to 0), then free: the tip's decay gives the first mode's damping ratio
    of ``flexdyn modes --json``, zeta_1 = alpha / (2 w_1) + beta w_1 / 2 (~2 %), within
    2 % (trapezoidal time stepping, rho_inf = 1: no numerical damping)."""
    path = write_scene(tmp_path, PULSE)
    r = run_cli(["modes", path, "--n", 2, "--json"], cache_env)
    assert r.returncode == 0, r.stderr
    zeta = json.loads(r.stdout)["panels"]["beam"]["damping_ratios"][0]
    assert 0.015 < zeta < 0.025
    cols, data, _ = run(path, model, tmp_path / model)
    fitted, count = fitted_damping_ratio(data[:, 0], col(cols, data, "beam.tip.u3"), 0.6)
    assert count >= 10
    assert abs(fitted - zeta) < 0.02 * zeta, (fitted, zeta)


SPIN_PULSE = PULSE.replace('name = "pulse"', 'name = "spin_pulse"').replace(
    't_end = 2.0\ndt = 0.006', 't_end = 4.5\ndt = 0.004').replace(
    '[frames.hub]\nhinge = {axis = [0, 1, 0], rate = "where(t < 0.25, 0.2*(1 - cos(2*pi*t/0.25)), 0)"}',
    '[frames.hub]\nhinge = {axis = [0, 0, 1], rate = "spinup(24, 1.0)"}\n[frames.tilt]\n'
    'parent = "hub"\nhinge = {axis = [0, 1, 0], angle = "where(t < 1.5, 0, where(t < 1.75, '
    '0.002*(1 - cos(2*pi*(t - 1.5)/0.25)), 0))"}').replace(
    'frame = "hub"', 'frame = "tilt"').replace(
    'damping = {alpha = 0.5, beta = 8e-4}', 'damping = {alpha = 0.0, beta = 8e-4}')


def test_spin_stiffened_mode_is_damped_by_its_material_stiffness(tmp_path, cache_env):
    """The same strip spun up to 24 rad/s about x3, then kicked flapwise (a 0.25 s tilt
    pulse of its frame): the centrifugal tension raises the first flapwise frequency from
    w_1 = 25.7 to w = sqrt(w_1^2 + 1.193 W^2) = 36.7 rad/s (Southwell), but Kelvin-Voigt
    damping acts on the strain rate only: zeta = beta w_1^2 / (2 w) = 0.0072, not
    beta w / 2 = 0.0147 (what beta K_t would give: the tension's geometric stiffness
    damping too). nl and full within 3 % of the estimate and 2 % of each other."""
    assert SPIN_PULSE.count("tilt") == 2 and "spinup(24" in SPIN_PULSE
    path = write_scene(tmp_path, SPIN_PULSE)
    w1 = 3.516 * np.sqrt(2e11 * 0.02 * 0.005 ** 3 / 12 / (7800 * 0.02 * 0.005))
    zeta_kv = 8e-4 * w1 ** 2 / (2 * np.sqrt(w1 ** 2 + 1.193 * 24.0 ** 2))
    fitted = {}
    for model in ("nl", "full"):
        cols, data, _ = run(path, model, tmp_path / model)
        t, u = data[:, 0], col(cols, data, "beam.tip.u3")
        fitted[model], count = fitted_damping_ratio(t, u - u[t > 2.0].mean(), 2.0)
        assert count >= 20
        assert abs(fitted[model] / zeta_kv - 1) < 0.03, (model, fitted[model], zeta_kv)
    assert abs(fitted["nl"] / fitted["full"] - 1) < 0.02, fitted


def test_damping_ratios_of_modes_json_are_rayleigh(tmp_path, cache_env):
    """``modes --json``: zeta_i = alpha / (2 w_i) + beta w_i / 2 for each listed mode."""
    path = write_scene(tmp_path, PULSE)
    r = run_cli(["modes", path, "--n", 3, "--json"], cache_env)
    assert r.returncode == 0, r.stderr
    beam = json.loads(r.stdout)["panels"]["beam"]
    w = 2 * np.pi * np.array(beam["frequencies_hz"])
    np.testing.assert_allclose(beam["damping_ratios"], 0.5 / (2 * w) + 8e-4 * w / 2, rtol=1e-12)


# --- gravity ----------------------------------------------------------------------------------

GRAVITY = """
name = "sag"
t_end = 2.0
dt = 0.2
rho_inf = 0.0
gravity = [0.0, -9.81, 0.0]
[materials.steel]
E = 2e11
nu = 0.0
rho = 7800.0
[frames.tilt]
hinge = {axis = [1, 0, 0], angle = "pi/2"}
[panels.beam]
frame = "tilt"
length = 1.0
width = 0.02
thickness = 0.01
material = "steel"
mesh = {nx = 10, ny = 1, layers = 1, order = 2}
n_modes = 6
"""


@pytest.mark.parametrize("model", MODELS)
def test_horizontal_cantilever_sags_statically_under_gravity(model, tmp_path):
    """Gravity along ground -y on a beam whose frame is turned 90 degrees about x (frame y up
    along ground z, frame z along ground -y): the beam sags along its own +x3 by the static
    deflection rho g A L^4 / (8 E I). Steps of 0.2 s, 50 times the first period, with
    rho_inf = 0 give the static response after a few steps. The clamp carries the weight."""
    rho, g, E, L, b, h = 7800.0, 9.81, 2e11, 1.0, 0.02, 0.01
    expected = rho * g * b * h * L ** 4 / (8 * E * b * h ** 3 / 12)
    cols, data, _ = run(write_scene(tmp_path, GRAVITY), model, tmp_path / model)
    u3 = col(cols, data, "beam.tip.u3")
    np.testing.assert_allclose(u3[-3:], expected, rtol=0.015)
    assert np.abs(col(cols, data, "beam.tip.u2")[-1]) < 1e-3 * expected
    weight = rho * g * b * h * L
    np.testing.assert_allclose(col(cols, data, "beam.clamp.F3")[-1], weight, rtol=1e-3)
    np.testing.assert_allclose(col(cols, data, "beam.clamp.M2")[-1], -weight * L / 2,
                               rtol=2e-3)


def test_gravity_in_body_rate_frames_follows_the_attitude(tmp_path):
    """For a root frame given by body rates, g_B = R(t)^T g with R integrated independently
    (RK4, step 1e-3, in test_kinematics), and a_O shifts by exactly -g_B."""
    from test_kinematics import SCENE, _base_pose

    from flexdyn.kinematics.motion import frame_motion

    g = np.array([0.3, -9.81, 1.2])
    plain = load_scene(write_scene(tmp_path, SCENE, name="a.toml"))
    heavy = load_scene(write_scene(tmp_path, f"gravity = {g.tolist()}\n" + SCENE, name="b.toml"))
    t = np.array([0.5, 1.7, 3.3])
    base = _base_pose(t, 1e-3)
    m0, m1 = frame_motion(plain, "base", t), frame_motion(heavy, "base", t)
    for i, ti in enumerate(t):
        R = base[round(float(ti), 12)][:9].reshape(3, 3)
        np.testing.assert_allclose(m1.gravity[i], R.T @ g, atol=1e-9)
        np.testing.assert_allclose(m0.acc_origin[i] - m1.acc_origin[i], R.T @ g, atol=1e-9)
