"""Stage 6: prescribed motion of frames and panels (FORMULATION.md section 1).

For a child frame at offset p in its parent, fixed orientation C0 and hinge (n, theta(t)),
with R = C0 Rot(n, theta) the child-to-parent rotation:

    omega = R^T omega_p + theta_dot n
    alpha = R^T alpha_p + theta_ddot n + (R^T omega_p) x (theta_dot n)
    a_O   = R^T (a_p + alpha_p x p + omega_p x (omega_p x p))

A root frame may give omega(t) and V(t) as body components: alpha = d omega/dt,
a_O = dV/dt + omega x V. A panel is a fixed child of its frame (its origin and rotation,
theta = 0), so its operators are in panel components. All quantities are vectorized over
arrays of t, with exact derivatives of the profiles (``expr``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .scene import Frame, Panel, Scene, frame_chain


@dataclass
class FrameMotion:
    """Motion of a frame at times t, in its own components (arrays (nt, 3))."""

    t: np.ndarray
    omega: np.ndarray
    alpha: np.ndarray
    acc_origin: np.ndarray
    rotation: np.ndarray   # (nt, 3, 3) frame-to-ground (for pictures)
    position: np.ndarray   # (nt, 3) origin in ground (for pictures; hinge chains only exact)

    def scalars(self) -> np.ndarray:
        """The 12 motion scalars (nt, 12) in ``reduce.SCALARS`` order."""
        w = self.omega
        products = np.stack([w[:, 0] ** 2, w[:, 1] ** 2, w[:, 2] ** 2,
                             w[:, 0] * w[:, 1], w[:, 0] * w[:, 2], w[:, 1] * w[:, 2]], axis=1)
        return np.concatenate([self.acc_origin, self.alpha, products], axis=1)


def rotation_about(axis: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Rodrigues: rotation matrices (nt, 3, 3) by angles theta about the unit axis."""
    n = np.asarray(axis, dtype=float)
    N = np.array([[0, -n[2], n[1]], [n[2], 0, -n[0]], [-n[1], n[0], 0]])
    th = np.asarray(theta, dtype=float)[:, None, None]
    return np.eye(3) + np.sin(th) * N + (1 - np.cos(th)) * (N @ N)


def hinge_angle(hinge, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """theta, theta_dot, theta_ddot of a hinge at times t (exact derivatives).

    With a prescribed ``rate``, theta is its integral from 0, by composite 8-point
    Gauss-Legendre quadrature on panels of at most 0.05 s (machine precision for smooth
    rates; the angle matters only where the hinge axis is not along the parent's spin).
    """
    t = np.asarray(t, dtype=float)
    if hinge.angle is not None:
        return hinge.angle.derivatives(t)
    rate, rate_dot, _ = hinge.rate.derivatives(t)
    if hinge.rate.is_constant():
        return rate * t, rate, rate_dot
    return _integral(hinge.rate, t), rate, rate_dot


def _integral(expr, t: np.ndarray, h: float = 0.05) -> np.ndarray:
    """Cumulative integral of ``expr`` from 0 to each t (vectorized: every interval between
    sorted times is split into panels of at most h, 8 Gauss points each)."""
    order = np.argsort(t, kind="stable")
    ts = t[order]
    edges = np.concatenate([[0.0], ts])
    a, b = edges[:-1], edges[1:]
    m = np.maximum(1, np.ceil(np.abs(b - a) / h).astype(int))
    owner = np.repeat(np.arange(len(ts)), m)
    first = np.repeat(np.cumsum(m) - m, m)
    local = np.arange(owner.size) - first
    width = ((b - a) / m)[owner]
    lo = a[owner] + local * width
    xg, wg = np.polynomial.legendre.leggauss(8)
    half = 0.5 * width
    x = ((lo + half)[:, None] + half[:, None] * xg).ravel()
    panels = (expr.value(x).reshape(-1, 8) * wg).sum(axis=1) * half
    pieces = np.bincount(owner, weights=panels, minlength=len(ts))
    result = np.empty(len(ts))
    result[order] = np.cumsum(pieces)
    return result


def _root_motion(frame: Frame, t: np.ndarray) -> FrameMotion:
    nt = len(t)
    zeros = np.zeros((nt, 3))
    if frame.omega is not None or frame.velocity is not None:
        omega, alpha = zeros.copy(), zeros.copy()
        if frame.omega is not None:
            for k, e in enumerate(frame.omega):
                omega[:, k], alpha[:, k], _ = e.derivatives(t)
        vel, acc = zeros.copy(), zeros.copy()
        if frame.velocity is not None:
            for k, e in enumerate(frame.velocity):
                vel[:, k], acc[:, k], _ = e.derivatives(t)
        rotation, position = _integrate_attitude(t, omega, vel, frame)
        return FrameMotion(t, omega, alpha, acc + np.cross(omega, vel), rotation, position)
    ground = FrameMotion(t, zeros, zeros, zeros, np.broadcast_to(np.eye(3), (nt, 3, 3)),
                         zeros)
    return child_motion(ground, frame.origin, frame.rotation, frame.hinge, t)


def child_motion(parent: FrameMotion, offset: np.ndarray, rotation0: np.ndarray, hinge,
                 t: np.ndarray) -> FrameMotion:
    """Motion of a child frame from its parent's (the three formulas above)."""
    nt = len(t)
    if hinge is None:
        R = np.broadcast_to(rotation0, (nt, 3, 3))
        th_d = th_dd = np.zeros(nt)
        n = np.zeros(3)
    else:
        theta, th_d, th_dd = hinge_angle(hinge, t)
        n = hinge.axis
        R = rotation0 @ rotation_about(n, theta)
    RT = np.swapaxes(R, 1, 2)
    w_p, al_p, a_p = parent.omega, parent.alpha, parent.acc_origin
    p = np.broadcast_to(offset, (nt, 3))
    w_in = np.einsum("tij,tj->ti", RT, w_p)
    omega = w_in + th_d[:, None] * n
    alpha = (np.einsum("tij,tj->ti", RT, al_p) + th_dd[:, None] * n
             + np.cross(w_in, th_d[:, None] * n))
    a_abs = a_p + np.cross(al_p, p) + np.cross(w_p, np.cross(w_p, p))
    acc = np.einsum("tij,tj->ti", RT, a_abs)
    rot_g = parent.rotation @ R
    pos_g = parent.position + np.einsum("tij,tj->ti", parent.rotation, p)
    return FrameMotion(t, omega, alpha, acc, rot_g, pos_g)


def _integrate_attitude(t, omega, vel, frame: Frame):
    """Orientation and position of a body-component root frame, for pictures only:
    first-order exponential steps with the end-point omega on the given (sorted) times,
    from C0 and the origin at t = 0."""
    nt = len(t)
    R = np.empty((nt, 3, 3))
    x = np.empty((nt, 3))
    R_k, x_k, t_k = np.array(frame.rotation, float), np.array(frame.origin, float), 0.0
    order = np.argsort(t)
    for i in order:
        dt = t[i] - t_k
        w_mid = omega[i]
        ang = np.linalg.norm(w_mid) * dt
        axis = w_mid / np.linalg.norm(w_mid) if np.linalg.norm(w_mid) > 0 else np.array([0, 0, 1.0])
        step = rotation_about(axis, np.array([ang]))[0]
        x_k = x_k + R_k @ vel[i] * dt
        R_k = R_k @ step
        R[i], x[i], t_k = R_k, x_k, t[i]
    return R, x


def frame_motion(scene: Scene, name: str, t: np.ndarray) -> FrameMotion:
    """Motion of frame ``name`` (through its chain of parents) at times t."""
    t = np.atleast_1d(np.asarray(t, dtype=float))
    chain = frame_chain(scene, name)
    motion = _root_motion(chain[0], t)
    for frame in chain[1:]:
        motion = child_motion(motion, frame.origin, frame.rotation, frame.hinge, t)
    return motion


def panel_motion(scene: Scene, panel: Panel, t: np.ndarray) -> FrameMotion:
    """Motion of a panel's own axes (a fixed child of its frame) at times t."""
    t = np.atleast_1d(np.asarray(t, dtype=float))
    return child_motion(frame_motion(scene, panel.frame, t), panel.origin, panel.rotation,
                        None, t)


def active_scalars(scene: Scene, panel: Panel, t_end: float, samples: int = 4001) -> tuple:
    """Names of the motion scalars not identically zero on [0, t_end] (dense sampling)."""
    from .reduce import SCALARS

    t = np.linspace(0.0, t_end, samples)
    s = np.abs(panel_motion(scene, panel, t).scalars())
    groups = [slice(0, 3), slice(3, 6), slice(6, 12)]
    active = np.zeros(12, dtype=bool)
    for g in groups:
        scale = s[:, g].max()
        active[g] = s[:, g].max(axis=0) > 1e-12 * scale if scale > 0 else False
    return tuple(name for name, a in zip(SCALARS, active) if a)
