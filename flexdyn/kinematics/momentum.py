"""The system's total angular momentum and energy (FORMULATION.md section 10, checks): H about
the ground origin in ground components, H = sum_p H_p + sum_f (R J_c omega + m r_c x v_c) over
the panels and the frames' rigid bodies, and E = T + V, the kinetic energy, the panels' strain
energy (each model's own: ``PanelTrajectory.strain_energy``) and the potential of gravity.

A panel's, to first order in its coordinates (the order of the models linear in q, whose
equations conserve exactly this), from the reduced clamp-load operators (``modal_operators``:
the loads are minus the rates of the momenta, so their acceleration terms hold the momenta's
coefficients): with m, S0 and J0 the panel's mass, first moment and inertia about its origin
(the rigid loads of the unit a_O and alpha cases), S = -A_F = int rho Phi and
int rho X x Phi = -A_M, and J1(q) e_k = -L_{alpha_k, M} q,

    P   = m v_O + omega x (S0 + S q) + S q_dot
    H_O = (S0 + S q) x v_O + (J0 + J1(q)) omega - A_M q_dot          (panel components)
    H   = R H_O + r_O x R P                                            (ground)

with v_O, omega, R, r_O the panel's motion (``motion.FrameMotion``). On a basis with a
mode-pair inertia tensor (``nl``, whose clamp loads hold the moment's terms of second order
in q) H_O takes those of second order too, J2(q) omega + int rho u x u_dot
(``pair_inertia.momentum``): then it is exact, as the loads are. The kinetic energy is
exact to second order (all its terms) in every model.
"""

from __future__ import annotations

import numpy as np

from flexdyn.kinematics import pair_inertia
from flexdyn.kinematics.motion import MotionScalars, cross, frame_motion, panel_motion

COLUMNS = ("system.H1", "system.H2", "system.H3", "system.energy")


def rigid_properties(red) -> tuple[float, np.ndarray, np.ndarray]:
    """m, S0 (3,), J0 (3, 3) of a panel about its origin from its rigid clamp loads."""
    Y = red.load_rigid
    m = -Y[0, 0]
    F_alpha1, F_alpha2 = Y[3, :3], Y[4, :3]           # -(e_k x S0)
    S0 = np.array([F_alpha2[2], -F_alpha1[2], F_alpha1[1]])
    J0 = -Y[3:6, 3:].T
    return m, S0, J0


def _inertia(red, motion, q: np.ndarray) -> tuple:
    """m, J0, the first moment S0 + S_q q (nt, 3) and J1(q) omega (nt, 3) (module
    docstring), shared by the momentum and the energy."""
    m, S0, J0 = rigid_properties(red)
    w = motion.omega
    S = S0 + q @ (-red.load_qddot[:3]).T
    J1w = -sum(w[:, k:k + 1] * (q @ red.load_q[3 + k, 3:].T) for k in range(3))
    return m, J0, S, J1w


def panel_momentum(red, motion, q: np.ndarray, q_dot: np.ndarray) -> np.ndarray:
    """(nt, 3) the panel's angular momentum about the ground origin, ground components."""
    m, J0, S, J1w = _inertia(red, motion, q)
    A = red.load_qddot
    w, v = motion.omega, motion.velocity
    P = m * v + cross(w, S) + q_dot @ (-A[:3]).T
    H_O = cross(S, v) + w @ J0.T + J1w - q_dot @ A[3:].T
    if red.pair_inertia is not None:
        H_O = H_O + pair_inertia.momentum(red.pair_inertia, w, q, q_dot)
    R = motion.rotation
    return np.einsum("tij,tj->ti", R, H_O) + cross(motion.position,
                                                      np.einsum("tij,tj->ti", R, P))


def panel_energy(red, motion, q: np.ndarray, q_dot: np.ndarray, gravity) -> np.ndarray:
    """(nt,) the panel's kinetic energy and gravity's potential, to second order in q (the
    order of the models' inertia: Phi^T M Phi = I, the spin softening W_c and the gyroscopic
    G_k of section 4 hold its quadratic terms):

        T = 1/2 m |v|^2 + v . (w x S + S_q q') + 1/2 w . (J0 + J1(q)) w - 1/2 q^T K_w q
            - w . A_M q' - 1/2 q^T G(w) q' + 1/2 |q'|^2,     V_g = -g . (m r_O + R S)
    """
    m, J0, S, J1w = _inertia(red, motion, q)
    A = red.load_qddot
    w, v = motion.omega, motion.velocity
    pairs = np.stack([w[:, i] * w[:, j] for i, j in MotionScalars.PAIRS], axis=1)
    Kw_q = np.einsum("tp,pij,tj->ti", pairs, red.spin, q)
    Gq_dot = np.einsum("tk,kij,tj->ti", w, red.gyroscopic, q_dot)
    T = (0.5 * m * (v * v).sum(1) + (v * (cross(w, S) + q_dot @ (-A[:3]).T)).sum(1)
         + 0.5 * (w * (w @ J0.T + J1w)).sum(1) - 0.5 * (q * Kw_q).sum(1)
         - (w * (q_dot @ A[3:].T)).sum(1) - 0.5 * (q * Gq_dot).sum(1)
         + 0.5 * (q_dot * q_dot).sum(1))
    R = motion.rotation
    first = m * motion.position + np.einsum("tij,tj->ti", R, S)
    return T - first @ np.asarray(gravity, float)


def _centre(frame, motion) -> tuple[np.ndarray, np.ndarray]:
    """A frame's centre of mass: its ground position and its velocity (frame components)."""
    c = frame.center
    return (motion.position + np.einsum("tij,j->ti", motion.rotation, c),
            motion.velocity + cross(motion.omega, c))


def frame_energy(frame, motion, gravity) -> np.ndarray:
    """(nt,) a frame's rigid body's kinetic energy and gravity's potential."""
    r_c, v_c = _centre(frame, motion)
    return (0.5 * frame.mass * (v_c * v_c).sum(1)
            + 0.5 * (motion.omega * (motion.omega @ frame.inertia.T)).sum(1)
            - frame.mass * r_c @ np.asarray(gravity, float))


def frame_momentum(frame, motion) -> np.ndarray:
    """(nt, 3) a frame's rigid body's angular momentum about the ground origin."""
    R = motion.rotation
    r_c, v_c = _centre(frame, motion)
    return (np.einsum("tij,tj->ti", R, motion.omega @ frame.inertia.T)
            + frame.mass * cross(r_c, np.einsum("tij,tj->ti", R, v_c)))


def system_invariants(scene, t: np.ndarray, panels: dict) -> np.ndarray:
    """(nt, 4) H (3) and E of everything in the scene at the times t; ``panels``: name ->
    (red, q, q_dot, strain energy) on those times."""
    out = np.zeros((len(t), 4))
    for name, (red, q, q_dot, strain) in panels.items():
        m = panel_motion(scene, scene.panels[name], t)
        out[:, :3] += panel_momentum(red, m, q, q_dot)
        out[:, 3] += panel_energy(red, m, q, q_dot, scene.gravity) + strain
    for name, frame in scene.frames.items():
        if frame.is_rigid_body:
            m = frame_motion(scene, name, t)
            out[:, :3] += frame_momentum(frame, m)
            out[:, 3] += frame_energy(frame, m, scene.gravity)
    return out


def free_rows(torques: np.ndarray) -> np.ndarray:
    """The rows from two after the last one at which something is applied to a dynamic
    frame (columns): where nothing external changes the momentum (gravity aside); the row
    just after the last acting one is skipped, since the step across the switch still
    carries the load (generalized-alpha evaluates it at t_{n+1-alpha_f})."""
    torques = np.abs(np.atleast_2d(torques.T).T)
    acting = (torques > 1e-12 * max(float(np.nanmax(torques, initial=0.0)), 1e-300)).any(axis=1)
    last = int(np.nonzero(acting)[0][-1]) + 2 if acting.any() else 0
    return np.arange(min(last, len(torques)), len(torques))


def drift(H: np.ndarray, rows: np.ndarray, key: str = "H0") -> dict | None:
    """summary.json's ``angular_momentum`` (H (nt, 3)) or ``energy`` (E (nt, 1)): the value
    at the first free row and the largest change over the free rows, relative to the
    largest |H| of the run (a rest-to-rest manoeuvre ends near H = 0); None with fewer than
    two free rows."""
    finite = np.isfinite(H).all(axis=1)
    scale = float(np.linalg.norm(H[finite], axis=1).max()) if finite.any() else 0.0
    H = H[rows][finite[rows]]
    if len(H) < 2:
        return None
    change = float(np.linalg.norm(H - H[0], axis=1).max())
    return {"from_row": int(rows[0]), key: H[0].tolist() if H.shape[1] > 1 else float(H[0, 0]),
            "max_relative_change": change / scale if scale > 0 else None}
