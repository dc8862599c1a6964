"""The system's total angular momentum (FORMULATION.md section 10, checks), about the ground
origin in ground components: H = sum_p H_p + sum_f (R J_c omega + m r_c x v_c) over the panels
and the frames' rigid bodies.

A panel's, to first order in its coordinates (the order of the models linear in q, whose
equations conserve exactly this), from the reduced clamp-load operators (``modal_operators``:
the loads are minus the rates of the momenta, so their acceleration terms hold the momenta's
coefficients): with m, S0 and J0 the panel's mass, first moment and inertia about its origin
(the rigid loads of the unit a_O and alpha cases), S = -A_F = int rho Phi and
int rho X x Phi = -A_M, and J1(q) e_k = -L_{alpha_k, M} q,

    P   = m v_O + omega x (S0 + S q) + S q_dot
    H_O = (S0 + S q) x v_O + (J0 + J1(q)) omega - A_M q_dot          (panel components)
    H   = R H_O + r_O x R P                                            (ground)

with v_O, omega, R, r_O the panel's motion (``motion.FrameMotion``).
"""

from __future__ import annotations

import numpy as np

from flexdyn.kinematics.motion import cross, frame_motion, panel_motion

COLUMNS = ("system.H1", "system.H2", "system.H3")


def rigid_properties(red) -> tuple[float, np.ndarray, np.ndarray]:
    """m, S0 (3,), J0 (3, 3) of a panel about its origin from its rigid clamp loads."""
    Y = red.load_rigid
    m = -Y[0, 0]
    F_alpha1, F_alpha2 = Y[3, :3], Y[4, :3]           # -(e_k x S0)
    S0 = np.array([F_alpha2[2], -F_alpha1[2], F_alpha1[1]])
    J0 = -Y[3:6, 3:].T
    return m, S0, J0


def panel_momentum(red, motion, q: np.ndarray, q_dot: np.ndarray) -> np.ndarray:
    """(nt, 3) the panel's angular momentum about the ground origin, ground components."""
    m, S0, J0 = rigid_properties(red)
    A = red.load_qddot
    S = S0 + q @ (-A[:3]).T                            # first moment (nt, 3)
    w, v = motion.omega, motion.velocity
    J1w = -sum(w[:, k:k + 1] * (q @ red.load_q[3 + k, 3:].T) for k in range(3))
    P = m * v + cross(w, S) + q_dot @ (-A[:3]).T
    H_O = cross(S, v) + w @ J0.T + J1w - q_dot @ A[3:].T
    R = motion.rotation
    return np.einsum("tij,tj->ti", R, H_O) + cross(motion.position,
                                                      np.einsum("tij,tj->ti", R, P))


def frame_momentum(frame, motion) -> np.ndarray:
    """(nt, 3) a frame's rigid body's angular momentum about the ground origin."""
    R, c = motion.rotation, frame.center
    v_c = motion.velocity + cross(motion.omega, c)
    r_c = motion.position + np.einsum("tij,j->ti", R, c)
    return (np.einsum("tij,tj->ti", R, motion.omega @ frame.inertia.T)
            + frame.mass * cross(r_c, np.einsum("tij,tj->ti", R, v_c)))


def system_momentum(scene, t: np.ndarray, panels: dict) -> np.ndarray:
    """(nt, 3) H of everything in the scene at the times t; ``panels``: name -> (red, q,
    q_dot) on those times."""
    H = np.zeros((len(t), 3))
    for name, (red, q, q_dot) in panels.items():
        H += panel_momentum(red, panel_motion(scene, scene.panels[name], t), q, q_dot)
    for name, frame in scene.frames.items():
        if frame.is_rigid_body:
            H += frame_momentum(frame, frame_motion(scene, name, t))
    return H


def free_rows(torques: np.ndarray) -> np.ndarray:
    """The rows after the last one at which a driven hinge's torque (columns) acts: where
    nothing external changes the momentum (gravity aside)."""
    torques = np.abs(np.atleast_2d(torques.T).T)
    acting = (torques > 1e-12 * max(float(np.nanmax(torques, initial=0.0)), 1e-300)).any(axis=1)
    last = int(np.nonzero(acting)[0][-1]) + 1 if acting.any() else 0
    return np.arange(last, len(torques))


def drift(H: np.ndarray, rows: np.ndarray) -> dict | None:
    """summary.json's ``angular_momentum``: H at the first free row and the largest change
    over the free rows relative to |H| there (None with fewer than two free rows)."""
    H = H[rows]
    H = H[np.isfinite(H).all(axis=1)]
    if len(H) < 2:
        return None
    scale = float(np.linalg.norm(H[0]))
    change = float(np.linalg.norm(H - H[0], axis=1).max())
    return {"from_row": int(rows[0]), "H0": H[0].tolist(),
            "max_relative_change": change / scale if scale > 0 else None}
