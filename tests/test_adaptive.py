"""Error-controlled generalized-alpha steps (flexdyn.timestep.integrate, ``rtol``; FORMULATION.md
section 9) against closed forms, solve_ivp, fixed-step runs and a 1D beam model of the
paper's plate 2."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from flexdyn.timestep.integrate import Stacks, evaluate_stacks, integrate
from flexdyn.timestep.grid import State
from flexdyn.timestep.table import coefficient_table


class Stacked:
    """A StackedSystem from fixed stacks and a vectorized coefficient function, with the
    ``evaluate`` of a LinearSystem so that fixed-step runs see the very same system."""

    def __init__(self, mass, stacks, coefficients):
        self.mass, self._stacks, self._coefficients = np.atleast_2d(mass), stacks, coefficients
        self.n = self.mass.shape[0]

    def stacks(self):
        return self._stacks

    def coefficients(self, t):
        return self._coefficients(np.asarray(t, float))

    def evaluate(self, t):
        return evaluate_stacks(self._stacks, *self.coefficients(t))

    def rhs(self, t, y):
        C, K, Q = (X[0] for X in self.evaluate(np.array([t])))
        d, v = y[:self.n], y[self.n:]
        return np.concatenate([v, np.linalg.solve(self.mass, Q - C @ v - K @ d)])


def time_varying():
    """2 DOF, full mass, time-varying damping, gyroscopic coupling, stiffness and load."""
    stacks = Stacks(k0=np.array([[4.0, 0.0], [0.3, 9.0]]),
                    k=np.array([[[1.0, 0.5], [0.5, 0.0]], [[0.0, 0.0], [0.0, -2.0]]]),
                    c=np.array([[[0.1, 0.0], [0.0, 0.2]], [[0.05, 0.0], [0.0, 0.0]],
                                [[0.0, 0.8], [-0.8, 0.0]]]),
                    q=np.eye(2))

    def coefficients(t):
        s, c = np.sin(1.3 * t), np.cos(0.7 * t)
        return (np.stack([s, c], 1), np.stack([np.ones_like(t), s, c], 1),
                np.stack([np.sin(2.1 * t), np.cos(t) * t], 1))

    return Stacked(np.array([[2.0, 0.3], [0.3, 1.0]]), stacks, coefficients)


def slope(x, y):
    return np.polyfit(np.log(x), np.log(y), 1)[0]


def test_forced_oscillator_error_proportional_to_tolerance():
    """q'' + w^2 q = sin(W t) from rest (closed form): the global error is about rtol
    (tolerance proportional) and falls as steps^-2 (the method's order)."""
    w, W, T = 2.0, 3.0, 20.0
    system = Stacked(1.0, Stacks(np.array([[w * w]]), np.zeros((0, 1, 1)), np.zeros((0, 1, 1)),
                                 np.ones((1, 1))), lambda t: (np.zeros((len(t), 0)),
                                                              np.zeros((len(t), 0)),
                                                              np.sin(W * t)[:, None]))
    rtols = np.array([1e-3, 1e-4, 1e-5, 1e-6])
    errors, steps = [], []
    for rtol in rtols:
        tr = integrate(system, T, 0.01, rtol=rtol)
        exact = (np.sin(W * tr.t) - W / w * np.sin(w * tr.t)) / (w * w - W * W)
        errors.append(np.abs(tr.d[:, 0] - exact).max() / np.abs(exact).max())
        steps.append(tr.accepted)
        assert tr.completed and tr.t[-1] == T
    assert 0.85 < slope(rtols, errors) < 1.15
    assert -2.3 < slope(steps, errors) < -1.7
    assert all(0.05 * r < e < 2 * r for r, e in zip(rtols, errors))


@pytest.mark.parametrize("rho_inf", [0.9, 0.5, 1.0])
def test_time_varying_error_against_solve_ivp(rho_inf):
    """Time-varying C(t), K(t), Q(t), a full mass matrix: displacement and velocity error
    against DOP853 at rtol 1e-12 fall with the tolerance, at second order in the steps."""
    system = time_varying()
    q0, v0, T = np.array([0.1, -0.2]), np.array([0.3, 0.0]), 10.0
    ref = solve_ivp(system.rhs, (0.0, T), np.concatenate([q0, v0]), method="DOP853",
                    rtol=1e-12, atol=1e-13, dense_output=True)
    rtols = np.array([1e-3, 1e-4, 1e-5])
    errors, steps = [], []
    for rtol in rtols:
        tr = integrate(system, T, 0.01, rho_inf=rho_inf, q0=q0, v0=v0, rtol=rtol, output_every=5)
        y = ref.sol(tr.t).T
        scale = np.abs(y[:, :2]).max()
        errors.append(max(np.abs(tr.d - y[:, :2]).max(), np.abs(tr.v - y[:, 2:]).max() / 3)
                      / scale)
        steps.append(tr.accepted + tr.rejected)
    assert 0.7 < slope(rtols, errors) < 1.3
    assert -2.4 < slope(steps, errors) < -1.6
    assert errors[-1] < 2 * rtols[-1]


def test_outputs_interpolated_match_fixed_step():
    """The outputs of an error-controlled run, on the output grid of dt, match a fixed-step
    run at that dt within the tolerance, though most fall between steps."""
    system = time_varying()
    kw = dict(q0=[0.1, -0.2], v0=[0.3, 0.0], output_every=1)
    fixed = integrate(system, 10.0, 1e-3, **kw)           # error ~1e-7: the answer here
    rtol = 1e-4
    tr = integrate(system, 10.0, 1e-3, rtol=rtol, **kw)
    np.testing.assert_array_equal(tr.step, fixed.step)
    np.testing.assert_allclose(tr.t, fixed.t, rtol=0, atol=1e-12)
    assert tr.largest_step > 10 * 1e-3                   # outputs between steps
    assert tr.accepted < len(tr.t) / 4
    scale = np.abs(fixed.d).max()
    assert np.abs(tr.d - fixed.d).max() < rtol * scale
    assert np.abs(tr.v - fixed.v).max() < 3 * rtol * np.abs(fixed.v).max()
    assert tr.dt == fixed.dt and tr.final.t == 10.0 and tr.final.step == fixed.final.step


def test_fast_and_quiet_phases():
    """Damped modes at 3 and 60 rad/s ring down from an initial velocity under a slow
    load: the step is short while they ring and long after, so the step count is a
    fraction of that of the fixed step with the same error."""
    w, zeta = np.array([3.0, 60.0]), np.array([0.1, 0.05])
    stacks = Stacks(np.diag(w * w), np.zeros((0, 2, 2)), np.diag(2 * zeta * w)[None],
                    (w * w)[None])
    system = Stacked(np.eye(2), stacks, lambda t: (np.zeros((len(t), 0)), np.ones((len(t), 1)),
                                                   0.1 * (1 - np.cos(0.2 * t))[:, None]))
    T, kw = 40.0, dict(v0=[0.6, 6.0], output_every=10)
    ref = integrate(system, T, 2e-5, v0=[0.6, 6.0], output_every=500)

    def error(tr):
        return np.abs(tr.d - ref.d).max() / np.abs(ref.d).max()

    rtol = 1e-4
    tr = integrate(system, T, 1e-3, rtol=rtol, **kw)
    assert error(tr) < 2 * rtol
    assert tr.largest_step > 300 * tr.smallest_step
    fixed = integrate(system, T, 1e-3, **kw)
    dt_same = 1e-3 * np.sqrt(error(tr) / error(fixed))    # fixed-step error ~ dt^2
    assert T / dt_same > 5 * (tr.accepted + tr.rejected)


# --- a 1D model of the paper's plate 2 ---------------------------------------------------

def cantilever(m, L=2.0, width=1.2, thickness=0.002, E=70e9, rho=2766.0):
    """Euler-Bernoulli cantilever modes (mass-normalized, Gauss quadrature) of a strip of
    the paper's plate, turning about its clamped edge's line (e2): bending u3 lies in the
    plane of rotation, so the spin stiffens it through the centrifugal tension
    N(x) = rho A omega^2 (L^2 - x^2)/2 (K_G) and softens it by -omega^2 (spin softening),
    and the angular acceleration loads it by rho A alpha x."""
    roots = [brentq(lambda b: np.cos(b) * np.cosh(b) + 1, (i + 0.5) * np.pi - 0.6,
                    (i + 0.5) * np.pi + 0.6) for i in range(m)]
    k = np.array(roots) / L
    A, I = width * thickness, width * thickness ** 3 / 12
    s = (np.cosh(k * L) + np.cos(k * L)) / (np.sinh(k * L) + np.sin(k * L))

    def shapes(x):
        X = k * x[:, None]
        return (np.cosh(X) - np.cos(X) - s * (np.sinh(X) - np.sin(X)),
                k * (np.sinh(X) + np.sin(X) - s * (np.cosh(X) - np.cos(X))))

    x, wq = np.polynomial.legendre.leggauss(200)
    x, wq = (x + 1) * L / 2, wq * L / 2
    phi, dphi = shapes(x)
    norm = np.sqrt(np.einsum("q,qi,qi->i", wq * rho * A, phi, phi))
    phi, dphi = phi / norm, dphi / norm
    lam = E * I / (rho * A) * k ** 4
    KG = np.einsum("q,qi,qj->ij", wq * rho * A * (L * L - x * x) / 2, dphi, dphi)
    load = np.einsum("q,qi->i", wq * rho * A * x, phi)
    tip = shapes(np.array([L]))[0][0] / norm
    return lam, KG - np.eye(m), load, tip


def plate2_like(m=4):
    """Plate 2's drive: theta_dot = 0.1 (t - (20/pi) sin(pi t/20)), 80 s (FORMULATION.md)."""
    lam, spin, load, tip = cantilever(m)

    def coefficients(t):
        omega = 0.1 * (t - 20 / np.pi * np.sin(np.pi * t / 20))
        alpha = 0.1 * (1 - np.cos(np.pi * t / 20))
        return (omega ** 2)[:, None], np.zeros((len(t), 0)), alpha[:, None]

    stacks = Stacks(np.diag(lam), spin[None], np.zeros((0, m, m)), load[None])
    return Stacked(np.eye(m), stacks, coefficients), np.sqrt(lam), tip


def test_plate2_like_steps():
    """On plate 2's drive the error-controlled run meets its tolerance with a small
    fraction of the steps of the scene's dt = 1e-3, and is within 1.5x of the step count
    of the best fixed step (the one of equal error): there the response has no quiet
    phase, its first mode keeps ringing at 0.4 % of the deflection, undamped."""
    system, omega, tip = plate2_like()
    assert 2.5 < omega[0] < 2.6 and 40 < omega[2] < 50      # frequencies ~2.6..90 rad/s
    T = 80.0
    ref = integrate(system, T, 2.5e-4, output_every=200)   # error ~1e-8
    y_ref = ref.d @ tip

    def error(tr):
        return np.linalg.norm(tr.d @ tip - y_ref) / np.linalg.norm(y_ref)

    rtol = 1e-4
    tr = integrate(system, T, 1e-3, rtol=rtol, output_every=50)
    fixed = integrate(system, T, 1e-3, output_every=50)
    coarse = integrate(system, T, 0.025, output_every=2)
    assert error(tr) < 2 * rtol
    assert fixed.accepted >= 10 * (tr.accepted + tr.rejected)
    dt_same = 0.025 * np.sqrt(error(tr) / error(coarse))   # error ~ dt^2
    assert tr.accepted + tr.rejected < 1.5 * T / dt_same
    # the spin raises the first frequency (K_G) more than it softens it
    K = system.evaluate(np.array([80.0]))[1][0]
    assert np.sqrt(np.linalg.eigvalsh(K)[0]) > 1.4 * omega[0]


# --- stops, outputs, resume, input --------------------------------------------------------

def test_stops_on_bound_and_non_finite():
    """q'' - q = 0 crosses 10 at arccosh 10; a NaN load from t = 1 stops at 1."""
    unstable = Stacked(1.0, Stacks(-np.eye(1), np.zeros((0, 1, 1)), np.zeros((0, 1, 1)),
                                   np.zeros((0, 1))),
                       lambda t: (np.zeros((len(t), 0)),) * 3)
    calls = []
    tr = integrate(unstable, 10.0, 0.01, q0=[1.0], rtol=1e-6, bound=10.0, chunk=64,
                   on_output=lambda t, d: calls.append((t, d)))
    assert not tr.completed and "exceeded bound 10" in tr.reason
    assert abs(tr.t[-1] - np.arccosh(10.0)) < 0.05 and abs(tr.d[-1, 0]) > 10
    assert np.abs(tr.d[:-1]).max() <= 10 and tr.t_failed == tr.t[-1]
    np.testing.assert_allclose(tr.d[:, 0], np.cosh(tr.t), rtol=1e-4)
    assert len(calls) > 2
    np.testing.assert_array_equal(np.concatenate([c[0] for c in calls]), tr.t)
    np.testing.assert_array_equal(np.concatenate([c[1] for c in calls]), tr.d)
    assert len(np.unique(tr.step)) == len(tr.step)

    nan_load = Stacked(1.0, Stacks(np.eye(1), np.zeros((0, 1, 1)), np.zeros((0, 1, 1)),
                                   np.ones((1, 1))),
                       lambda t: (np.zeros((len(t), 0)), np.zeros((len(t), 0)),
                                  np.where(t < 1.0, 1.0, np.nan)[:, None]))
    tr = integrate(nan_load, 3.0, 0.01, rtol=1e-4)
    assert not tr.completed and tr.reason.startswith("non-finite state at t = ")
    assert np.isfinite(tr.d).all() and 0.9 < tr.t[-1] < 1.0 < tr.t_failed < 1.1


def test_resume_from_adaptive_final_state():
    system = time_varying()
    whole = integrate(system, 10.0, 0.01, q0=[0.1, -0.2], rtol=1e-6)
    first = integrate(system, 5.0, 0.01, q0=[0.1, -0.2], rtol=1e-6)
    assert isinstance(first.final, State) and first.final.t == 5.0
    rest = integrate(system, 10.0, 0.01, start=first.final, rtol=1e-6)
    assert rest.t[0] == 5.0 and rest.final.step == whole.final.step
    np.testing.assert_allclose(rest.d[-1], whole.d[-1], atol=1e-5 * np.abs(whole.d).max())


def test_coefficient_table_accuracy():
    """The sampled table interpolates smooth coefficients to its tolerance, keeps a
    constant exactly, and refines until it does."""
    system = Stacked(1.0, Stacks(np.eye(1), np.zeros((2, 1, 1)), np.zeros((0, 1, 1)),
                                 np.zeros((0, 1))),
                     lambda t: (np.stack([np.sin(3 * t) * np.exp(0.1 * t), 0 * t + 2], 1),
                                np.zeros((len(t), 0)), np.zeros((len(t), 0))))
    table = coefficient_table(system, 0.0, 30.0, 1e-9)
    assert table.error <= 1e-9 and len(table.values) > 1025
    from flexdyn.timestep.table import interpolate_rows
    t = np.linspace(0.0, 30.0, 7777)
    values = interpolate_rows(table.values, table.t0, table.h, t)
    exact = system.coefficients(t)[0]
    assert np.abs(values - exact).max() < 1e-9 * np.exp(3.0)
    assert np.abs(values[:, 1] - 2).max() < 1e-14


def test_rtol_input_errors():
    system = time_varying()
    for kw in (dict(rtol=0.0), dict(rtol=-1e-3), dict(rtol=1e-3, atol=-1.0),
               dict(rtol=1e-3, dt_min=0.1, dt_max=0.01), dict(rtol=1e-3, dt_max=0.0)):
        with pytest.raises(ValueError):
            integrate(system, 1.0, 0.01, **kw)

    class EvaluateOnly:
        n, mass = system.n, system.mass
        evaluate = system.evaluate

    with pytest.raises(ValueError, match="stacks"):
        integrate(EvaluateOnly(), 1.0, 0.01, rtol=1e-3)


# --- real reduced operators -----------------------------------------------------------------

def stacked_reduced(red, scene, panel):
    """The kg ReducedSystem, which is a StackedSystem (reduced.py: K = diag(lambda) + sum
    alpha_k S_k + sum_c s_c (W_c + K_G^c), C = sum omega_k G_k + D, Q = sum s_c Q_c)."""
    from flexdyn.models.modal_system import ReducedSystem

    return ReducedSystem(red, scene, panel, with_kg=True)


def test_spinup_beam_kg_real_operators(tmp_path):
    """kg on FE operators of a beam spun up about an axis through its root (gyroscopic,
    alpha and omega^2 terms, K_G): the stacks reproduce ``evaluate``; the error-controlled
    tip history matches a fixed-step run at dt = 2.5e-5 within the tolerance."""
    from conftest import beam_scene, write_scene
    from flexdyn.kinematics.motion import active_scalars
    from flexdyn.models.modal_operators import reduced_operators
    from flexdyn.models.modal_system import monitor_matrix
    from flexdyn.input.scene import load_scene

    scene = load_scene(write_scene(tmp_path, beam_scene(nx=12, n_modes=6, t_end=3.0,
                                                        rate="spinup(30, 1.5)")))
    panel = scene.panels["beam"]
    red = reduced_operators(panel, 6, active_scalars(scene, panel, scene.t_end))
    system = stacked_reduced(red, scene, panel)
    t = np.linspace(0.0, 3.0, 13)
    for a, b in zip(system.evaluate(t), evaluate_stacks(system.stacks(), *system.coefficients(t))):
        np.testing.assert_allclose(np.broadcast_to(a, b.shape), b, rtol=1e-12,
                                   atol=1e-12 * np.abs(b).max())
    tip = monitor_matrix(red.monitor_modes, panel, red.n)
    fixed = integrate(system, 3.0, 2.5e-5, output_every=40)
    rtol = 1e-4
    tr = integrate(system, 3.0, 1e-3, rtol=rtol)
    y, y_ref = tr.d @ tip.T, fixed.d @ tip.T
    assert tr.completed and np.abs(y_ref).max() > 1e-4
    assert np.linalg.norm(y - y_ref) / np.linalg.norm(y_ref) < 2 * rtol
