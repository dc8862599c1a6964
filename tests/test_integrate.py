"""Generalized-alpha integration (flexdyn.timestep.integrate) against closed forms and solve_ivp."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from flexdyn.timestep.integrate import integrate
from flexdyn.timestep.alpha import GeneralizedAlpha
from flexdyn.timestep.grid import State


class ConstantSystem:
    """M q'' + C q' + K q = f(t), constant matrices (f vectorized: (nt,) -> (nt, n))."""

    def __init__(self, M, C, K, force=None):
        self.mass, self.C, self.K = (np.atleast_2d(np.asarray(X, float)) for X in (M, C, K))
        self.n = self.mass.shape[0]
        self.force = force

    def evaluate(self, t):
        nt = t.size
        Q = np.zeros((nt, self.n)) if self.force is None else self.force(t)
        return (np.broadcast_to(self.C, (nt, self.n, self.n)),
                np.broadcast_to(self.K, (nt, self.n, self.n)), Q)


class TimeVaryingSystem:
    """A 2-DOF system with time-varying damping, gyroscopic coupling, stiffness and load."""

    n = 2
    mass = np.array([[2.0, 0.3], [0.3, 1.0]])

    def parts(self, t):
        t = np.asarray(t, float)
        s, c = np.sin(1.3 * t), np.cos(0.7 * t)
        C = np.empty(t.shape + (2, 2))
        C[..., 0, 0], C[..., 1, 1] = 0.1 + 0.05 * s, 0.2
        C[..., 0, 1], C[..., 1, 0] = 0.8 * c, -0.8 * c
        K = np.empty(t.shape + (2, 2))
        K[..., 0, 0], K[..., 1, 1] = 4.0 + s, 9.0 - 2.0 * c
        K[..., 0, 1], K[..., 1, 0] = 0.5 * s, 0.5 * s + 0.3
        Q = np.stack([np.sin(2.1 * t), np.cos(t) * t], axis=-1)
        return C, K, Q

    def evaluate(self, t):
        return self.parts(t)

    def rhs(self, t, y):
        C, K, Q = self.parts(t)
        d, v = y[:2], y[2:]
        return np.concatenate([v, np.linalg.solve(self.mass, Q - C @ v - K @ d)])


def observed_order(errors, dts):
    return np.polyfit(np.log(dts), np.log(errors), 1)[0]


RHOS = [1.0, 0.8, 0.5, 0.0]


def test_coefficients_known_sets():
    trap = GeneralizedAlpha.from_rho_inf(1.0)
    assert (trap.alpha_m, trap.alpha_f, trap.gamma, trap.beta) == (0.5, 0.5, 0.5, 0.25)
    zero = GeneralizedAlpha.from_rho_inf(0.0)
    assert (zero.alpha_m, zero.alpha_f, zero.gamma, zero.beta) == (-1.0, 0.0, 1.5, 1.0)
    with pytest.raises(ValueError):
        GeneralizedAlpha.from_rho_inf(1.5)


@pytest.mark.parametrize("rho_inf", RHOS)
def test_second_order_forced_oscillator(rho_inf):
    """q'' + w^2 q = sin(W t), q(0) = q'(0) = 0: q = (sin W t - (W/w) sin w t)/(w^2 - W^2)."""
    w, W = 2.0, 3.0
    system = ConstantSystem(1.0, 0.0, w * w, lambda t: np.sin(W * t)[:, None])
    dts = np.array([0.02, 0.01, 0.005, 0.0025])
    errors = []
    for dt in dts:
        tr = integrate(system, 10.0, dt, rho_inf=rho_inf)
        exact = (np.sin(W * tr.t) - W / w * np.sin(w * tr.t)) / (w * w - W * W)
        errors.append(np.abs(tr.d[:, 0] - exact).max())
    assert 1.8 < observed_order(errors, dts) < 2.2
    assert errors[-1] < 1e-4


@pytest.mark.parametrize("rho_inf", RHOS)
def test_second_order_time_varying(rho_inf):
    """Time-varying C(t), K(t), Q(t) and a full mass matrix, against solve_ivp."""
    system = TimeVaryingSystem()
    q0, v0, T = np.array([0.1, -0.2]), np.array([0.3, 0.0]), 4.0
    ref = solve_ivp(system.rhs, (0.0, T), np.concatenate([q0, v0]), method="DOP853",
                    rtol=1e-11, atol=1e-13, dense_output=True)
    dts = np.array([0.04, 0.02, 0.01, 0.005])
    errors = []
    for dt in dts:
        tr = integrate(system, T, dt, rho_inf=rho_inf, q0=q0, v0=v0)
        y = ref.sol(tr.t).T
        errors.append(max(np.abs(tr.d - y[:, :2]).max(), np.abs(tr.v - y[:, 2:]).max()))
    assert 1.8 < observed_order(errors, dts) < 2.2


def test_trapezoidal_conserves_energy():
    """rho_inf = 1, free vibration: 0.5 v.Mv + 0.5 d.Kd is an exact invariant of the scheme."""
    rng = np.random.default_rng(1)
    B = rng.standard_normal((4, 4))
    M = B @ B.T + 4 * np.eye(4)
    B = rng.standard_normal((4, 4))
    K = B @ B.T + np.eye(4)
    system = ConstantSystem(M, np.zeros((4, 4)), K)
    tr = integrate(system, 100.0, 0.01, rho_inf=1.0, q0=rng.standard_normal(4),
                   v0=rng.standard_normal(4), chunk=512)
    assert tr.step[-1] == 10_000
    energy = 0.5 * np.einsum("ki,ij,kj->k", tr.v, M, tr.v) \
        + 0.5 * np.einsum("ki,ij,kj->k", tr.d, K, tr.d)
    assert np.abs(energy / energy[0] - 1).max() < 1e-11


def test_dissipation_high_frequency_only():
    """rho_inf = 0.5: a mode with omega dt = 100 decays ~ rho_inf per step, one with
    omega dt = 0.01 keeps its amplitude over 10,000 steps."""
    dt, rho = 0.01, 0.5
    w_low, w_high = 0.01 / dt, 100.0 / dt
    system = ConstantSystem(np.eye(2), np.zeros((2, 2)), np.diag([w_low ** 2, w_high ** 2]))
    tr = integrate(system, 10_000 * dt, dt, rho_inf=rho, q0=[1.0, 1.0])
    # high mode: amplitude (energy norm) per step
    e_high = np.hypot(w_high * tr.d[:, 1], tr.v[:, 1])
    factor = (e_high[60] / e_high[30]) ** (1 / 30)
    assert 0.8 * rho < factor < 1.1 * rho
    # low mode: amplitude after 10,000 steps (about 16 periods)
    e_low = np.hypot(w_low * tr.d[:, 0], tr.v[:, 0])
    assert abs(e_low[-1] / e_low[0] - 1) < 1e-4  # numerical damping is O(omega^3 dt^3)
    # the same with rho_inf = 1 leaves the high mode undamped
    tr1 = integrate(system, 100 * dt, dt, rho_inf=1.0, q0=[1.0, 1.0])
    e1 = np.hypot(w_high * tr1.d[:, 1], tr1.v[:, 1])
    assert abs(e1[-1] / e1[0] - 1) < 1e-9


def test_consistent_initial_acceleration():
    system = TimeVaryingSystem()
    q0, v0, t0 = np.array([0.4, -0.7]), np.array([1.1, 0.2]), 0.6
    tr = integrate(system, 1.0, 0.01, q0=q0, v0=v0, t0=t0)
    C, K, Q = system.parts(t0)
    expected = np.linalg.solve(system.mass, Q - C @ v0 - K @ q0)
    assert tr.t[0] == t0
    np.testing.assert_allclose(tr.a[0], expected, rtol=1e-13)
    np.testing.assert_array_equal(tr.d[0], q0)


def test_step_adjusted_to_end_time_and_output_grid():
    system = ConstantSystem(1.0, 0.1, 4.0, lambda t: np.cos(t)[:, None])
    tr = integrate(system, 1.0, 0.03, output_every=7)
    assert tr.dt == pytest.approx(1.0 / 34) and tr.dt <= 0.03
    assert tr.t[-1] == 1.0 and tr.completed and tr.reason == ""
    assert list(tr.step) == [0, 7, 14, 21, 28, 34]
    np.testing.assert_allclose(tr.t[:-1], tr.step[:-1] * tr.dt, rtol=1e-15)
    full = integrate(system, 1.0, 0.03)
    np.testing.assert_array_equal(tr.d, full.d[tr.step])


@pytest.mark.parametrize("split_step", [512, 700])
def test_resume_equals_uninterrupted(split_step):
    """0..T in one go equals 0..T_split then resume; bit for bit at a chunk boundary."""
    system = TimeVaryingSystem()
    dt, chunk, n_steps = 0.002, 128, 1024
    T, T_split = n_steps * dt, split_step * dt
    kw = dict(rho_inf=0.8, q0=[0.1, 0.2], chunk=chunk)
    whole = integrate(system, T, dt, **kw)
    first = integrate(system, T_split, dt, **kw)
    second = integrate(system, T, dt, start=first.final, rho_inf=0.8, chunk=chunk)
    assert first.final.step == split_step and second.final.step == n_steps
    for name in ("d", "v", "a"):
        joined = np.concatenate([getattr(first, name), getattr(second, name)[1:]])
        ref = getattr(whole, name)
        if split_step % chunk == 0:
            np.testing.assert_array_equal(joined, ref)
        else:
            np.testing.assert_allclose(joined, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())
    np.testing.assert_allclose(np.concatenate([first.t, second.t[1:]]), whole.t, rtol=1e-14)


def test_resume_from_hand_made_state():
    system = TimeVaryingSystem()
    whole = integrate(system, 2.0, 0.01, q0=[0.3, 0.0])
    k = 100
    state = State(t=1.0, step=0, d=whole.d[k], v=whole.v[k], a=whole.a[k])
    rest = integrate(system, 2.0, 0.01, start=state)
    np.testing.assert_allclose(rest.d, whole.d[k:], rtol=1e-12, atol=1e-14)


def test_stops_on_bound_keeping_outputs():
    """q'' - q = 0, q(0) = 1: q = cosh t crosses 10 at t = arccosh 10 = 2.993."""
    system = ConstantSystem(1.0, 0.0, -1.0)
    calls = []
    tr = integrate(system, 10.0, 0.001, q0=[1.0], bound=10.0, chunk=256, output_every=50,
                   on_output=lambda t, d: calls.append((t, d)))
    assert not tr.completed
    assert "exceeded bound 10" in tr.reason
    t_cross = np.arccosh(10.0)
    assert abs(tr.t[-1] - t_cross) < 2e-3 and "t = 2.99" in tr.reason
    assert abs(tr.d[-1, 0]) > 10 and np.abs(tr.d[:-1]).max() <= 10
    assert tr.final.step == tr.step[-1] and tr.final.t == tr.t[-1]
    np.testing.assert_allclose(tr.d[:, 0], np.cosh(tr.t), rtol=1e-5)
    # on_output saw exactly the returned rows, in several blocks
    assert len(calls) > 2
    np.testing.assert_array_equal(np.concatenate([c[0] for c in calls]), tr.t)
    np.testing.assert_array_equal(np.concatenate([c[1] for c in calls]), tr.d)


def test_stops_on_non_finite_state():
    def force(t):
        return np.where(t < 1.0, 1.0, np.nan)[:, None]

    system = ConstantSystem(1.0, 0.0, 1.0, force)
    tr = integrate(system, 3.0, 0.01, chunk=64)
    assert not tr.completed and tr.reason.startswith("non-finite state at t = ")
    assert np.isfinite(tr.d).all() and np.isfinite(tr.final.a).all()
    assert 0.98 < tr.t[-1] < 1.01
    t_bad = float(tr.reason.split("t = ")[1].split()[0])
    assert t_bad == pytest.approx(tr.t[-1] + tr.dt)


@pytest.mark.parametrize("rho_inf", [1.0, 0.5])
def test_gyroscopic_frequencies(rho_inf):
    """q'' + 2 Omega J q' + k q = 0 (J skew): with z = q1 + i q2 the modes are
    z = e^{i w t}, w = -Omega +- sqrt(Omega^2 + k)."""
    Om, k = 0.7, 3.0
    J = np.array([[0.0, -1.0], [1.0, 0.0]])
    system = ConstantSystem(np.eye(2), 2 * Om * J, k * np.eye(2))
    w = -Om + np.array([1.0, -1.0]) * np.sqrt(Om ** 2 + k)
    z0, zd0 = 1.0 + 0.0j, 0.3 - 0.5j
    amp = np.linalg.solve(np.array([[1, 1], [1j * w[0], 1j * w[1]]]), [z0, zd0])
    errors, dts = [], np.array([0.02, 0.01, 0.005])
    for dt in dts:
        tr = integrate(system, 20.0, dt, rho_inf=rho_inf, q0=[z0.real, z0.imag],
                       v0=[zd0.real, zd0.imag])
        z = np.exp(1j * np.outer(tr.t, w)) @ amp
        errors.append(np.abs(tr.d[:, 0] + 1j * tr.d[:, 1] - z).max())
    assert errors[-1] < 2e-3
    assert 1.8 < observed_order(errors, dts) < 2.2
