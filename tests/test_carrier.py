"""A carrier that answers back (FORMULATION.md section 10): a torque-driven hinge in the
modal models against rigid-body mechanics (theta = tau t^2 / (2 I_total)), against the
exact frequency equation of a cantilever on a free hub (tests/hub_beam.py), and the
failure policy (status 3) when the applied torque stops being finite."""

from __future__ import annotations

import json

import numpy as np
import pytest

import hub_beam
from conftest import run_cli, write_scene
from flexdyn import models
from flexdyn.input.scene import load_scene
from flexdyn.models.driver import RunOptions


def run(scene_path, model, out, **kw):
    """Run ``model`` in-process (no plots); returns (columns, data, summary)."""
    opts = RunOptions(model=model, out=out, plots=False, quiet=True, **kw)
    result = models.run(load_scene(scene_path), opts)
    assert result.status == 0 and result.summary["stable"], result.summary["reason"]
    return result.columns, result.history, result.summary


def col(columns, data, name):
    """A history column by name (``columns`` has no "t": data's column 0 is the time)."""
    return data[:, 1 + columns.index(name)]


# --- rigid limit -----------------------------------------------------------------------------

RIGID = """
name = "rigid_hub"
t_end = 2.0
dt = 1.0e-3
output_dt = 0.01
[materials.stiff]
E = 2.0e14
nu = 0.3
rho = {rho}
[frames.hub]
parent = "ground"
mass = 5.0
inertia = [[1.0, 0, 0], [0, 1.0, 0], [0, 0, {I_hub}]]
hinge = {{axis = [0, 0, 1], torque = "{torque}"}}
[panels.beam]
frame = "hub"
origin = [{r0}, 0, 0]
length = {L}
width = {b}
thickness = {h}
material = "stiff"
mesh = {{nx = 8, ny = 1, layers = 1, order = 2}}
monitors = {{tip = [{L}, 0.0, 0.0]}}
n_modes = 4
"""
BOX = dict(rho=2700.0, I_hub=0.2, r0=0.1, L=1.0, b=0.05, h=0.02)


def box_inertia(rho, r0, L, b, h):
    """int rho (x1^2 + x2^2) dV of the box r0 <= x1 <= r0 + L, |x2| <= b/2, |x3| <= h/2."""
    return rho * (b * h * ((r0 + L) ** 3 - r0 ** 3) / 3 + L * h * b ** 3 / 12)


@pytest.mark.parametrize("model", ["linear", "kg"])
def test_stiff_beam_on_a_hub_turns_like_a_rigid_body(model, tmp_path):
    """A constant torque on a hub carrying a very stiff beam: theta = tau t^2 / (2 I), with
    I the hub's I_33 plus the box's own inertia about the axis, and the drive torque that the
    recorded motion requires is the applied one."""
    tau = 0.5
    path = write_scene(tmp_path, RIGID.format(torque=tau, **BOX))
    columns, data, _ = run(path, model, tmp_path / model)
    I = BOX["I_hub"] + box_inertia(*(BOX[k] for k in ("rho", "r0", "L", "b", "h")))
    t, theta = data[:, 0], col(columns, data, "hub.theta")
    assert t[-1] == pytest.approx(2.0)
    assert theta[-1] == pytest.approx(tau * t[-1] ** 2 / (2 * I), rel=1e-4)
    assert col(columns, data, "hub.theta_dot")[-1] == pytest.approx(tau * t[-1] / I, rel=1e-4)
    # the step torque rings the stiff beam's (unresolved, numerically damped) modes at first,
    # in theta_ddot; the drive torque is compared once they have died out
    torque = col(columns, data, "hub.torque")[t > 0.1]
    np.testing.assert_allclose(torque, tau, rtol=1e-6)


def test_nl_error_controlled_steps_balance_the_torque(tmp_path):
    """nl on error-controlled steps (``rtol``) under a torque-driven hinge, the first 0.5 s
    of tests/test_slew.py's sin^2 slew of the spin-up beam: H3 (from the momenta) follows
    the torque's impulse A int sin^2(w t) dt = A (t/2 - sin(2 w t) / (4 w)) to a few
    times rtol (4.6e-4, 4.5e-5 of its peak at rtol = 1e-4, 1e-5), and summary.json gives
    the tolerance the steps were taken at (the coupled steps' statistics carry it; the
    summary failed without)."""
    import test_slew

    path, I_total, a = test_slew.slew_scene(tmp_path)
    w = 2 * np.pi / test_slew.T_SLEW
    errors = []
    for rtol in (1e-4, 1e-5):
        columns, data, summary = run(path, "nl", tmp_path / f"nl{rtol}", rtol=rtol,
                                     t_end=0.5, model_options={"modal_derivatives": 2})
        assert summary["rtol"] == rtol and summary["integration"]["beam"]["steps"] > 10
        t, H3 = data[:, 0], col(columns, data, "system.H3")
        impulse = a * I_total * (t / 2 - np.sin(2 * w * t) / (4 * w))
        errors.append(float(np.abs(H3 - impulse).max() / np.abs(impulse).max()))
    assert errors[0] < 1e-3 and errors[1] < 0.2 * errors[0], errors


# --- coupled frequencies of a cantilever on a free hub ---------------------------------------

HUB_BEAM = """
name = "hub_beam"
t_end = {t_end}
dt = {dt}
output_dt = {output_dt}
rho_inf = 1.0
[materials.al]
E = {E}
nu = 0.0
rho = {rho}
[frames.hub]
mass = 1.0
inertia = [[{I_hub}, 0, 0], [0, {I_hub}, 0], [0, 0, {I_hub}]]
hinge = {{axis = [0, 0, 1], torque = "{A}*where(t < {T}, sin(pi*t/{T})**2, 0)"}}
[panels.beam]
frame = "hub"
length = {L}
width = {b}
thickness = {h}
material = "al"
mesh = {{nx = 20, ny = 1, layers = 1, order = 2}}
monitors = {{tip = [{L}, 0, 0]}}
n_modes = 8
"""
# width b along x2 (the plane of the hinge's rotation), thickness h along x3
BEAM = dict(E=70e9, rho=2700.0, L=1.0, b=0.02, h=0.01)
STEPS_PER_PERIOD = 50
PERIODS = 6           # measured after the pulse


def zero_crossing_frequency(t, y):
    """Circular frequency of y(t) from its zero crossings (linear interpolation between
    samples; crossing times fitted by a straight line, half a period apart)."""
    s = np.signbit(y)
    i = np.nonzero(s[:-1] != s[1:])[0]
    tz = t[i] - y[i] * (t[i + 1] - t[i]) / (y[i + 1] - y[i])
    half_period = np.polyfit(np.arange(len(tz)), tz, 1)[0]
    return np.pi / half_period, len(tz)


@pytest.mark.parametrize("ratio", [0.1, 1.0, 10.0, 100.0])
def test_first_coupled_frequency_of_a_cantilever_on_a_free_hub(ratio, tmp_path):
    """A slender cantilever (L/b = 50, nu = 0) clamped at the axis to a hub with I_hub =
    ratio x the beam's own inertia; a short smooth torque pulse (one period of the first
    coupled mode, which keeps the higher modes small) sets it ringing, undamped with
    rho_inf = 1 (the trapezoidal rule). The tip's in-plane deflection after the pulse rings at
    the first root of the exact frequency equation (hub_beam.coupled_frequencies)."""
    E, rho, L, b, h = (BEAM[k] for k in ("E", "rho", "L", "b", "h"))
    EI, rhoA = E * h * b ** 3 / 12, rho * b * h          # bending in the x1-x2 plane
    I_hub = ratio * hub_beam.beam_inertia(rhoA, L)
    w_exact = hub_beam.coupled_frequencies(EI, rhoA, L, I_hub)[0]
    P = 2 * np.pi / w_exact
    dt = P / STEPS_PER_PERIOD
    A = 1e-3                                              # N m: the hub's rate stays ~1e-4 rad/s
    path = write_scene(tmp_path, HUB_BEAM.format(t_end=(1 + PERIODS) * P, dt=dt,
                                                 output_dt=2 * dt, I_hub=I_hub, A=A, T=P,
                                                 **BEAM))
    columns, data, summary = run(path, "kg", tmp_path / "out")
    t, u2 = data[:, 0], col(columns, data, "beam.tip.u2")
    after = t > P * (1 + 1e-9)
    w, crossings = zero_crossing_frequency(t[after], u2[after])
    assert crossings >= 2 * PERIODS - 1
    # the trapezoidal rule's own dispersion: omega_h = (2 / dt) arctan(omega dt / 2)
    # (0.13 % at 50 steps per period), against which the rest of the error is measured
    w_discrete = 2 / dt * np.arctan(w_exact * dt / 2)
    # the model's clamped beam: frequencies_hz[0] is the out-of-plane (x3) bending mode here
    # (h < b), which does not couple to a hinge about x3; the in-plane one is the next
    w_eb = hub_beam.clamped_free_roots(1)[0] ** 2 * np.sqrt(EI / (rhoA * L ** 4))
    f_model = np.array(summary["frequencies_hz"]["beam"])
    w_clamped = 2 * np.pi * f_model[np.argmin(np.abs(2 * np.pi * f_model - w_eb))]
    rate = float(np.abs(col(columns, data, "hub.theta_dot")).max())
    message = (f"I_hub/I_beam = {ratio}: omega = {w:.6f} rad/s, exact {w_exact:.6f} "
               f"({w / w_exact - 1:+.2e}), trapezoidal {w_discrete:.6f} "
               f"({w / w_discrete - 1:+.2e}); clamped beam: model {w_clamped:.6f}, "
               f"Euler-Bernoulli {w_eb:.6f} ({w_clamped / w_eb - 1:+.2e}); "
               f"omega/omega_clamped {w / w_clamped:.6f} (model), {w_exact / w_eb:.6f} "
               f"(exact); peak hub rate {rate:.2e} rad/s")
    # the 3D beam's clamped frequency is Euler-Bernoulli's to ~5e-5 on this mesh (shear and
    # rotary inertia at b/L = 0.02 and the mesh error nearly cancel), far below the
    # tolerances, so the coupled frequency is compared directly, not as omega/omega_clamped
    assert abs(w_clamped / w_eb - 1) < 2e-3, message
    # spin stiffening ~ (Omega / omega)^2 stays negligible
    assert (rate / w_exact) ** 2 < 1e-8, message
    assert abs(w / w_exact - 1) < 5e-3, message
    # tighter than the clamped limit (omega/omega_clamped - 1 = 0.48 % at ratio 100)
    assert abs(w / w_discrete - 1) < 5e-4, message


# --- a torque that stops being finite --------------------------------------------------------


def singular_run(tmp_path, env, torque):
    """``flexdyn run`` of the rigid hub under ``torque`` to t = 2 s (kg)."""
    path = write_scene(tmp_path, RIGID.format(torque=torque, **BOX))
    out = tmp_path / "out"
    r = run_cli(["run", path, "--model", "kg", "--out", out, "--no-plots"], env)
    return r, out


def check_stopped_at_one_second(r, out):
    """Status 3, one line naming the panel and the time, the rows before it kept."""
    assert r.returncode == 3, r.stdout + r.stderr
    assert "Traceback" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("flexdyn: error")]
    assert len(lines) == 1 and "panel beam" in lines[0] and "t = 1" in lines[0], r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stable"] is False and "panel beam" in summary["reason"]
    data = np.loadtxt(out / "history.csv", delimiter=",", skiprows=1)
    assert np.isfinite(data).all() and 0.99 - 1e-9 <= data[-1, 0] <= 1.0 + 1e-9


def test_torque_turning_nan_within_a_step_stops_with_status_3(tmp_path, cache_env):
    """sqrt(1 - t) is NaN past t = 1: the step across it fails (at its alpha-level time
    1.0005 s) and the rows up to t = 1 are kept."""
    check_stopped_at_one_second(*singular_run(tmp_path, cache_env, "sqrt(1 - t)"))


def test_torque_infinite_at_an_output_time_stops_with_status_3(tmp_path, cache_env):
    """1/(1 - t) is infinite at t = 1, an output time: the run stops there with status 3 and
    keeps the rows before it (an infinity between the times the stepper evaluates goes
    unseen: with output_dt = 0.03 this run ends at t = 2 with status 0). Before d947e8c the
    failure surfaced only after the whole run, in the recorded motion's consistent
    accelerations, and no history.csv was written at all."""
    check_stopped_at_one_second(*singular_run(tmp_path, cache_env, "1/(1 - t)"))
