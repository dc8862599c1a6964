"""Self-checks of the hub-beam reference model (``hub_beam``): its exact frequency
equation in the clamped (I_hub -> inf) and pinned-free (I_hub = 0, r0 = 0) limits, and
against its own Lagrange assumed-mode model, written from the energies instead."""

import numpy as np
import pytest

import hub_beam as hb

EI, RHOA, L = 2.1e3, 3.7, 1.8  # not 1, so that the scalings are exercised
UNIT = np.sqrt(EI / (RHOA * L**4))
CLAMPED_FREE = np.array([1.87510407, 4.69409113, 7.85475744])  # cos s cosh s = -1
PINNED_FREE = np.array([3.9266023, 7.0685827, 10.2101761])  # tan s = tanh s


def test_clamped_free_roots():
    s = hb.clamped_free_roots(8)
    np.testing.assert_allclose(s[:3], CLAMPED_FREE, rtol=1e-8)
    np.testing.assert_allclose(np.cos(s) + 1 / np.cosh(s), 0.0, atol=1e-14)


def test_modes_orthonormal():
    """int phi_i phi_j = L delta_ij and int phi_i'' phi_j'' = beta_i^4 L delta_ij, phi(L) = +-2,
    also for high modes (where the textbook form cancels)."""
    t, w = np.polynomial.legendre.leggauss(200)
    phi, phi2 = hb.clamped_free_modes(L * (t + 1) / 2, L, 20)
    beta4 = (hb.clamped_free_roots(20) / L) ** 4
    np.testing.assert_allclose((phi * w * L / 2) @ phi.T / L, np.eye(20), atol=1e-12)
    np.testing.assert_allclose((phi2 * w * L / 2) @ phi2.T / (L * beta4[:, None]), np.eye(20), atol=1e-10)
    np.testing.assert_allclose(np.abs(hb.clamped_free_modes(np.array([L]), L, 20)[0]), 2.0, rtol=1e-12)


@pytest.mark.parametrize("rho", [0.0, 0.1, 1.0])
def test_stiff_hub_gives_clamped_free(rho):
    """I_hub -> inf: the hub stops and the beam is clamped, whatever r0."""
    r0 = rho * L
    np.testing.assert_allclose(hb.coupled_frequencies(EI, RHOA, L, np.inf, r0),
                               CLAMPED_FREE**2 * UNIT, rtol=1e-8)
    I_hub = 1e8 * hb.beam_inertia(RHOA, L, r0)
    np.testing.assert_allclose(hb.coupled_frequencies(EI, RHOA, L, I_hub, r0),
                               CLAMPED_FREE**2 * UNIT, rtol=1e-6)


def test_free_hub_gives_pinned_free():
    """I_hub = 0, r0 = 0: the root carries no moment, a hinged-free beam."""
    omega = hb.coupled_frequencies(EI, RHOA, L, 0.0, count=3)
    np.testing.assert_allclose(omega, PINNED_FREE**2 * UNIT, rtol=1e-7)
    s = np.sqrt(omega / UNIT)
    np.testing.assert_allclose(np.tan(s), np.tanh(s), atol=1e-6)


@pytest.mark.parametrize("rho", [0.0, 0.1, 1.0])
@pytest.mark.parametrize("ratio", [0.1, 1.0, 10.0, 100.0])
def test_exact_and_assumed_modes_agree(ratio, rho):
    """The exact frequency equation and the 8-mode Lagrange model within 0.1 % for I_hub
    from 0.1 to 100 times the beam's inertia about the axis (r0 = L: the root shear's
    moment r0 EI y'''(0) at its largest); Rayleigh-Ritz bounds the exact values from above."""
    r0 = rho * L
    I_hub = ratio * hb.beam_inertia(RHOA, L, r0)
    exact = hb.coupled_frequencies(EI, RHOA, L, I_hub, r0, count=3)
    ritz = hb.assumed_mode_frequencies(EI, RHOA, L, I_hub, r0, n_modes=8, count=3)
    np.testing.assert_allclose(ritz, exact, rtol=1e-3)
    assert np.all(ritz >= exact * (1 - 1e-12)), ritz / exact - 1


def test_interlacing_and_monotone_in_hub_inertia():
    """Freeing the hub adds one degree of freedom: s_n lies between the n-th and (n+1)-th
    clamped-free roots; more hub inertia lowers every frequency."""
    r0 = 0.1 * L
    ratios = [0.0, 0.1, 1.0, 10.0, 100.0]
    s = np.array([np.sqrt(hb.coupled_frequencies(EI, RHOA, L, q * hb.beam_inertia(RHOA, L, r0),
                                                 r0, count=4) / UNIT) for q in ratios])
    cf = hb.clamped_free_roots(5)
    assert np.all((s > cf[:4]) & (s < cf[1:])), s
    assert np.all(np.diff(s, axis=0) < 0), s
