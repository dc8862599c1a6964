"""Campbell diagram: frequencies of a panel at steady spin (FORMULATION.md section 4).

For spin Omega about the unit axis e (panel components), K(Omega) = K_r +
Omega^2 (K_G^{ee} + K_omega^{ee}) with the ``ee`` operators combined from the omega-product
load cases; with the gyroscopic term, the quadratic eigenproblem
(lambda^2 I + lambda Omega G_e + K) x = 0.
"""

from __future__ import annotations

import numpy as np

from .reduce import PAIRS, ReducedPanel, SCALARS


def needed_cases(axis: np.ndarray) -> tuple[str, ...]:
    """The omega-product load cases with a non-zero weight e_k e_l."""
    return tuple(SCALARS[6 + i] for i, (k, l) in enumerate(PAIRS) if abs(axis[k] * axis[l]) > 1e-14)


def spin_stiffness(red: ReducedPanel, axis: np.ndarray, with_kg: bool = True) -> np.ndarray:
    """K_omega^{ee} (+ K_G^{ee}) per unit Omega^2."""
    out = np.zeros((red.n, red.n))
    for i, (k, l) in enumerate(PAIRS):
        weight = axis[k] * axis[l]
        out += weight * (red.spin[i] + (red.geometric[6 + i] if with_kg else 0.0))
    return out


def campbell(red: ReducedPanel, axis: np.ndarray, speeds: np.ndarray,
             gyroscopic: bool = False, with_kg: bool = True) -> np.ndarray:
    """Natural frequencies (Hz), (len(speeds), n), ascending at each speed.

    A negative entry -f means a divergent (negative-stiffness) mode of magnitude f."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    Kw = spin_stiffness(red, axis, with_kg)
    G = np.einsum("k,kij->ij", axis, red.gyroscopic)
    K0 = np.diag(red.eigenvalues)
    out = np.empty((len(speeds), red.n))
    for s, Om in enumerate(speeds):
        K = K0 + Om ** 2 * Kw
        K = 0.5 * (K + K.T)
        if not gyroscopic:
            lam = np.linalg.eigvalsh(K)
            out[s] = np.sign(lam) * np.sqrt(np.abs(lam)) / (2 * np.pi)
            continue
        n = red.n
        A = np.block([[np.zeros((n, n)), np.eye(n)], [-K, -Om * G]])
        mu = np.linalg.eigvals(A)
        # each undamped mode gives a pair +-i w; divergent ones a real pair +-s
        w = np.where(np.abs(mu.imag) > 1e-9 * np.abs(mu).max(), np.abs(mu.imag), -np.abs(mu.real))
        w = np.sort(w)
        # keep one of each pair
        out[s] = np.sort(w[::2])[:n] / (2 * np.pi)
    return out


def parse_speeds(text: str) -> np.ndarray:
    """``START:STOP:COUNT`` -> evenly spaced speeds (ValueError if malformed)."""
    parts = text.split(":")
    if len(parts) != 3:
        raise ValueError("expected START:STOP:COUNT")
    start, stop, count = float(parts[0]), float(parts[1]), int(parts[2])
    if count < 1 or not np.isfinite([start, stop]).all():
        raise ValueError("COUNT must be >= 1 and START, STOP finite")
    return np.linspace(start, stop, count)
