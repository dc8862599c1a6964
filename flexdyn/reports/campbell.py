"""Campbell diagram: frequencies of a panel at steady spin (FORMULATION.md section 4).

For a steady spin Omega about the unit axis e of the panel's frame, the panel (offset p,
orientation R_p in the frame) sees omega = Omega R_p^T e, alpha = 0 and
a_O = R_p^T (omega_f x (omega_f x p)); its stiffness is K(Omega) = K_r + sum_c s_c (W_c +
K_G^c) over those motion scalars (the hub-radius tension of the a_O cases included),
assembled by the same ``ReducedSystem.operators`` the time integration uses. With the
gyroscopic term, the quadratic eigenproblem (lambda^2 I + lambda G + K) x = 0.
"""

from __future__ import annotations

import numpy as np

from flexdyn.kinematics.motion import SCALARS, FrameMotion, child_motion
from flexdyn.models.modal_operators import ReducedPanel
from flexdyn.models.modal_system import ReducedSystem


def steady_motion(panel, axis: np.ndarray, speeds: np.ndarray) -> FrameMotion:
    """The panel's motion when its frame spins steadily about ``axis`` (frame components)."""
    e = np.asarray(axis, float) / np.linalg.norm(axis)
    nt = len(speeds)
    frame = FrameMotion(np.zeros(nt), np.outer(speeds, e), np.zeros((nt, 3)), np.zeros((nt, 3)),
                        np.broadcast_to(np.eye(3), (nt, 3, 3)), np.zeros((nt, 3)))
    return child_motion(frame, panel.origin, panel.rotation, None, np.zeros(nt))


def needed_cases(panel, axis: np.ndarray) -> tuple[str, ...]:
    """The load cases whose scalar a steady spin about ``axis`` makes non-zero."""
    s = np.abs(steady_motion(panel, axis, np.array([1.0])).scalars()[0])
    return tuple(name for name, v in zip(SCALARS, s) if v > 1e-14 * max(s.max(), 1e-300))


def campbell(red: ReducedPanel, panel, axis: np.ndarray, speeds: np.ndarray,
             gyroscopic: bool = False, with_kg: bool = True) -> np.ndarray:
    """Natural frequencies (Hz), (len(speeds), n), ascending at each speed.

    A negative entry -f means a divergent (negative-stiffness) mode of magnitude f."""
    motion = steady_motion(panel, axis, np.asarray(speeds, float))
    system = ReducedSystem(red, None, panel, with_kg)
    C, K, _ = system.operators(motion.omega, motion.scalars())
    n = red.n
    out = np.empty((len(speeds), n))
    for i in range(len(speeds)):
        Ks = 0.5 * (K[i] + K[i].T)
        if not gyroscopic:
            lam = np.linalg.eigvalsh(Ks)
            out[i] = np.sign(lam) * np.sqrt(np.abs(lam)) / (2 * np.pi)
            continue
        A = np.block([[np.zeros((n, n)), np.eye(n)], [-Ks, -C[i]]])
        mu = np.linalg.eigvals(A)
        # each undamped mode gives a pair +-i w, a divergent one a real pair +-s: keep one
        w = np.where(np.abs(mu.imag) > 1e-9 * np.abs(mu).max(), np.abs(mu.imag), -np.abs(mu.real))
        out[i] = np.sort(np.sort(w)[::2])[:n] / (2 * np.pi)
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
