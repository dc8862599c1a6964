"""Free vibration of a cantilever on a free hub: reference model (numpy/scipy only).

A uniform Euler-Bernoulli beam (EI, rhoA, length L) is clamped at radius r0 to a
rigid hub (own moment of inertia I_hub) that turns freely about a fixed axis normal
to the plane of bending; no torque, no spin, linear vibration about rest.  With hub
angle theta and deflection w(x, t) relative to the clamp (x from the root), a
point's absolute transverse displacement is

    y = (r0 + x) theta + w,        w(0) = w'(0) = 0,   w''(L) = w'''(L) = 0.

Signs: theta, w, y positive the same way (counter-clockwise for a beam along +x).
Beam: EI y'''' + rhoA y_tt = 0 (the rigid part is linear in x, so y'''' = w'''').
Hub: angular momentum I_hub theta_t + int rhoA (r0 + x) y_t dx is conserved, so
with the beam equation and two integrations by parts (free-end terms vanish)

    I_hub theta_tt = int (r0 + x) EI y'''' dx = EI y''(0) - r0 EI y'''(0),

the clamp moment EI y''(0) plus the moment r0 * (-EI y'''(0)) of the root shear.

Exact frequency equation (`coupled_frequencies`): for y = Y(x) e^{i omega t},
theta = Theta e^{i omega t}, Y'''' = beta^4 Y with beta^4 = rhoA omega^2 / EI, so
Y = A cosh + B sinh + C cos + D sin (beta x).  With s = beta L, rho = r0 / L,
J = I_hub / (rhoA L^3) and T = L Theta the five conditions

    Y(0) = r0 Theta:        A + C - rho T = 0
    L Y'(0) = L Theta:      s (B + D) - T = 0
    Y''(L) = 0:             A ch + B sh - C c - D sn = 0          (/ cosh s)
    Y'''(L) = 0:            A sh + B ch + C sn - D c = 0          (/ cosh s)
    hub / (EI beta^2):      (A - C) - rho s (B - D) + J s^2 T = 0  (/ (1 + J s^2))

(ch = cosh s, sn = sin s, ...) have a nonzero solution where their 5 x 5
determinant vanishes; the scalings in brackets keep it O(1) (and J = inf clamps
the hub: T = 0).  Its roots s_n (s = 0 is the rigid rotation) interlace with the
clamped-free beta_n L, which bounds the scan.

Cross-check (`assumed_mode_frequencies`): Lagrange with q = (theta, q_1..q_n),
w = sum phi_i(x) q_i over clamped-free modes (cos s cosh s = -1), T = 1/2 I_hub
theta_t^2 + 1/2 int rhoA ((r0 + x) theta_t + w_t)^2 dx, V = 1/2 int EI w''^2 dx,
Gauss-Legendre integrals.  Rayleigh-Ritz: its frequencies bound the exact ones
from above.  Run this file for the limits and the comparison.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import eigh
from scipy.optimize import brentq


def clamped_free_roots(n: int) -> np.ndarray:
    """First n roots beta_i L of cos s cosh s = -1 (one in each ((i-1) pi, i pi)).

    Parameters
    ----------
    n : int
        Number of roots.

    Returns
    -------
    np.ndarray, shape (n,)
        Ascending beta_i L (1.8751041, 4.6940911, 7.8547574, ...).
    """
    f = lambda s: np.cos(s) + 1.0 / np.cosh(s)
    return np.array([brentq(f, (i - 1) * np.pi, i * np.pi, xtol=1e-15) for i in range(1, n + 1)])


def beam_inertia(rhoA: float, L: float, r0: float = 0.0) -> float:
    """The beam's own moment of inertia about the hub axis, int rhoA (r0 + x)^2 dx."""
    return rhoA * ((r0 + L) ** 3 - r0**3) / 3.0


def _determinant(s: np.ndarray, rho: float, J: float) -> np.ndarray:
    """Scaled determinant of the five conditions (module docstring) at each s = beta L."""
    s = np.asarray(s, dtype=float)
    zero, one = np.zeros_like(s), np.ones_like(s)
    ch, sh, c, sn = one, np.tanh(s), np.cos(s) / np.cosh(s), np.sin(s) / np.cosh(s)
    h = zero if np.isinf(J) else 1 / (1 + J * s**2)  # hub row / (1 + J s^2): h, ..., 1 - h
    rows = [
        [one, zero, one, zero, -rho * one],  # Y(0) = r0 Theta
        [zero, s, zero, s, -one],  # Y'(0) = Theta
        [ch, sh, -c, -sn, zero],  # Y''(L) = 0
        [sh, ch, sn, -c, zero],  # Y'''(L) = 0
        [h, -rho * s * h, -h, rho * s * h, 1 - h],  # hub
    ]
    return np.linalg.det(np.moveaxis(np.array(rows), (0, 1), (-2, -1)))


def coupled_frequencies(EI: float, rhoA: float, L: float, I_hub: float,
                        r0: float = 0.0, count: int = 3) -> np.ndarray:
    """Lowest nonzero natural frequencies from the exact frequency equation.

    The roots s_n = beta_n L of the determinant (module docstring) are found by a
    sign-change scan over [1, beta_{count+1} L of the clamped-free beam] (interlacing
    puts s_n between the n-th and (n+1)-th clamped-free roots) and brentq.

    Parameters
    ----------
    EI, rhoA, L : float
        Bending stiffness, mass per length and length of the beam.
    I_hub : float
        Hub's own moment of inertia about the axis (np.inf: clamped beam).
    r0 : float
        Radius of the clamp (>= 0).
    count : int
        Number of frequencies returned.

    Returns
    -------
    np.ndarray, shape (count,)
        Ascending circular frequencies omega_n = s_n^2 sqrt(EI / (rhoA L^4)) (rad/s).
    """
    rho, J = r0 / L, I_hub / (rhoA * L**3)
    f = lambda s: float(_determinant(np.array([s]), rho, J)[0])
    s = np.arange(1.0, clamped_free_roots(count + 1)[-1] + 0.05, 2e-3)
    d = _determinant(s, rho, J)
    idx = np.nonzero(np.signbit(d[:-1]) != np.signbit(d[1:]))[0]
    roots = np.array([brentq(f, s[i], s[i + 1], xtol=1e-14, rtol=1e-15) for i in idx])
    if roots.size < count:
        raise RuntimeError(f"found {roots.size} of {count} roots below s = {s[-1]:.3f}")
    return roots[:count] ** 2 * np.sqrt(EI / (rhoA * L**4))


def clamped_free_modes(x: np.ndarray, L: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Clamped-free modes phi_i and their second derivatives phi_i'' at points x.

    phi = cosh z - cos z - sigma (sinh z - sin z), z = beta_i x, sigma = (cosh s +
    cos s) / (sinh s + sin s) (int phi^2 dx = L), evaluated as e^-z + eps sinh z -
    cos z + sigma sin z with eps = 1 - sigma, which does not cancel at large s.

    Returns
    -------
    phi, phi2 : np.ndarray, shape (n, len(x))
    """
    s = clamped_free_roots(n)[:, None]
    z = s * np.asarray(x, dtype=float)[None, :] / L
    num, den = np.sin(s) - np.cos(s) - np.exp(-s), 1 - np.exp(-2 * s) + 2 * np.exp(-s) * np.sin(s)
    sigma = 1 - 2 * np.exp(-s) * num / den  # eps = num / (sinh s + sin s)
    eps_sinh = num * (np.exp(z - s) - np.exp(-z - s)) / den  # eps sinh z
    phi = np.exp(-z) + eps_sinh - np.cos(z) + sigma * np.sin(z)
    phi2 = (np.exp(-z) + eps_sinh + np.cos(z) - sigma * np.sin(z)) * (s / L) ** 2
    return phi, phi2


def assumed_mode_frequencies(EI: float, rhoA: float, L: float, I_hub: float,
                             r0: float = 0.0, n_modes: int = 8, count: int = 3) -> np.ndarray:
    """Lowest nonzero natural frequencies of the hub angle plus n_modes clamped-free modes.

    K q = omega^2 M q with M, K the Hessians of T / omega^2 and V (module docstring),
    integrals by Gauss-Legendre quadrature; the rigid rotation (omega = 0) is dropped.

    Parameters
    ----------
    EI, rhoA, L, I_hub, r0 : float
        As in `coupled_frequencies` (I_hub finite).
    n_modes : int
        Number of clamped-free beam modes.
    count : int
        Number of frequencies returned (count <= n_modes).

    Returns
    -------
    np.ndarray, shape (count,)
        Ascending circular frequencies (rad/s).
    """
    t, wts = np.polynomial.legendre.leggauss(max(64, 8 * n_modes + 16))
    x, wts = L * (t + 1) / 2, wts * L / 2
    phi, phi2 = clamped_free_modes(x, L, n_modes)
    rigid = r0 + x  # displacement per unit theta
    basis = np.vstack([rigid, phi])  # y = basis.T @ q
    M = rhoA * (basis * wts) @ basis.T
    M[0, 0] += I_hub
    curv = np.vstack([np.zeros_like(x), phi2])  # w'' = curv.T @ q
    K = EI * (curv * wts) @ curv.T
    lam = eigh(K, M, eigvals_only=True)
    return np.sqrt(np.abs(lam[1:count + 1]))


if __name__ == "__main__":
    np.set_printoptions(precision=8, linewidth=110)
    EI, rhoA, L = 1.0, 1.0, 1.0
    unit = np.sqrt(EI / (rhoA * L**4))
    print("clamped-free beta L:", clamped_free_roots(3), "[1.87510407 4.69409113 7.85475744]")
    print("I_hub = inf:", np.sqrt(coupled_frequencies(EI, rhoA, L, np.inf) / unit))
    print("I_hub = 0, r0 = 0 (pinned-free):", np.sqrt(coupled_frequencies(EI, rhoA, L, 0.0) / unit),
          "[3.9266023 7.0685827 10.2101761]")
    for r0 in (0.0, 0.1 * L):
        for ratio in (0.1, 1.0, 10.0, 100.0):
            I_hub = ratio * beam_inertia(rhoA, L, r0)
            exact = coupled_frequencies(EI, rhoA, L, I_hub, r0)
            am = assumed_mode_frequencies(EI, rhoA, L, I_hub, r0)
            print(f"r0/L = {r0 / L:.1f}, I_hub/I_beam = {ratio:6.1f}: omega / omega_clamped,1 =",
                  exact / (clamped_free_roots(1)[0] ** 2 * unit), " assumed/exact - 1 =", am / exact - 1)
