"""What the panels do to the carrier: clamp loads and drive torques (FORMULATION.md section 7).

A panel puts on its frame the force F = -int rho a dV and the moment
M_O = -int (X + u) x rho a dV about the frame's origin (frame components); with gravity in
the motion's a_O (``motion``) these are -int rho (a - g) dV, the weight included. No other
load acts on a panel, so this is the clamp's reaction:

- reduced models (``linear``, ``kg``): the loads projected from ``forms.clamp_load`` on the
  modes (``reduce``), linear in q, q_dot and q_ddot like the equations, with q_ddot from the
  reduced equations at the output times (consistent acceleration);
- ``nl``: the same on its basis plus the moment's terms of second order in q, u x a of the
  displacement's own accelerations, from the basis's mode-pair inertia tensor
  (``pair_inertia``): the inertial load of (W) on the basis, exactly;
- full model: the residual of (W) at the clamped degrees of freedom, at the output time,
  with the acceleration that makes (W) hold at every free degree of freedom
  (``models.full_loads``).

Rayleigh damping (section 8) enters as in (W): its mass-proportional force -alpha rho u_t is
a body force on the panel (like u_tt), so the clamp also carries alpha int rho u_t; its
stiffness-proportional part does no work in a rigid displacement.

A hinged frame's drive torque is tau = -n . M_B, with M_B the moment about the frame's
origin (its hinge point) of everything the frame carries: its panels, its child frames (their
total load, passed through their hinges) and its own rigid body (``mass``, ``center``,
``inertia``): F = -m a_c, M_O = -(I_c alpha + omega x I_c omega) - c x m a_c, with
a_c = a_O + alpha x c + omega x (omega x c). Positive tau accelerates a positive hinge rate.

The loads follow the accelerations, so a motion that starts abruptly (a rate or an angular
acceleration that jumps at t = 0) puts a step load on a panel at rest: its loads then carry
the vibration that step excites, physically, in the modes the time step resolves, and, damped
only numerically (rho_inf), in those it does not. Start motions smoothly (``spinup``,
``ramp``, or a rate ~ t^2) where the loads matter.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexdyn.columns import COMPONENTS, column_quantity
from flexdyn.kinematics import pair_inertia
from flexdyn.kinematics.vectors import cross_matrix
from flexdyn.kinematics.motion import (MotionScalars, cross, frame_motion, motion_at,
                                       point_acceleration, relative_rotation)
from flexdyn.output import peaks
from flexdyn.input.scene import GROUND, Panel, Scene



def hinged_frames(scene: Scene) -> list[str]:
    """Frames with a prescribed hinge: the ones whose drive torque is reported."""
    return [name for name, f in scene.frames.items() if f.hinge is not None]


def load_columns(scene: Scene) -> list[str]:
    """``PANEL.clamp.F1..M3`` (N, N m) for every panel, then ``FRAME.torque`` (N m)."""
    return ([f"{p}.clamp.{c}" for p in scene.panels for c in COMPONENTS]
            + [f"{f}.torque" for f in hinged_frames(scene)])


def transported(R: np.ndarray, offset: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Loads y = (F, M) (nt, 6) about a child's origin in its components, expressed in the
    parent's components about the parent's origin: R F and R M + p x R F."""
    F = np.einsum("tij,tj->ti", R, y[:, :3])
    M = np.einsum("tij,tj->ti", R, y[:, 3:]) + cross(offset, F)
    return np.hstack([F, M])


def transport_matrix(R: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """(6, 6) :func:`transported` as a matrix: [[R, 0], [p x R, R]]."""
    return np.block([[R, np.zeros((3, 3))], [cross_matrix(offset) @ R, R]])


def load_transport(scene: Scene, kin: "LoadKinematics", frame: str, panel: Panel) -> np.ndarray:
    """(6, 6) T with a panel's share of the total load on ``frame`` (about its origin, its
    components) T y for the panel's load y about the panel's origin in panel components
    (at kin's single time; ``frame`` is the panel's frame or one of its ancestors)."""
    T = transport_matrix(panel.rotation, panel.origin)
    name = panel.frame
    while name != frame:
        T = transport_matrix(kin.rotations[name][0], scene.frames[name].origin) @ T
        name = scene.frames[name].parent
    return T


def panel_to_frame(panel: Panel, y: np.ndarray) -> np.ndarray:
    """Loads about the panel's origin in panel components -> about its frame's origin."""
    R = np.broadcast_to(panel.rotation, (len(y), 3, 3))
    return transported(R, panel.origin, y)


# --- reduced models -----------------------------------------------------------------------------


def consistent_acceleration(system, t: np.ndarray, q: np.ndarray, q_dot: np.ndarray):
    """q_ddot = Q - C q_dot - K q from the reduced equations (``reduced.ReducedSystem``) at
    the times t, with the motion there: (q_ddot, omega, s)."""
    omega, s = system.motion_scalars(t)
    return system.acceleration(omega, s, q, q_dot), omega, s


def reduced_clamp_loads(system, t: np.ndarray, q: np.ndarray, q_dot: np.ndarray) -> np.ndarray:
    """Clamp loads (nt, 6) in frame components at the times t of a reduced trajectory, with
    q_ddot from the reduced equations there (:func:`clamp_loads`)."""
    with np.errstate(all="ignore"):  # a diverged run has non-finite rows: they stay so
        q_ddot, omega, s = consistent_acceleration(system, t, q, q_dot)
    return clamp_loads(system.red, system.panel, omega, s, q, q_dot, q_ddot)


def clamp_loads(red, panel: Panel, omega: np.ndarray, s: np.ndarray, q: np.ndarray,
                q_dot: np.ndarray, q_ddot: np.ndarray) -> np.ndarray:
    """Clamp loads (nt, 6) in frame components of a panel on a basis whose load operators
    ``red`` (a ``models.modal_operators.ProjectedPanel``) holds, from the motion (omega, s)
    and the coordinates: y = sum_c s_c (Y_c + L_c q) + sum_k omega_k D_k q_dot
    + A (q_ddot + alpha q_dot) (``reduce`` module docstring; alpha q_dot: the
    mass-proportional damping force), plus ``pair_inertia.clamp_moment`` on a basis with a
    mode-pair inertia tensor ``red.pair_inertia`` (nl)."""
    s, f = s[:, :12], s[:, 12:]           # the motion's scalars, the applied loads' f_l(t)
    with np.errstate(all="ignore"):
        y = s @ red.load_rigid + (q_ddot + panel.damping.alpha * q_dot) @ red.load_qddot.T
        for c in np.nonzero(np.any(s != 0, axis=0))[0]:      # the scalars the motion excites
            y += s[:, c:c + 1] * (q @ red.load_q[c].T)
        for c in range(f.shape[1]):                          # applied loads (FORMULATION 12)
            y += f[:, c:c + 1] * (red.applied_rigid[c] + q @ red.applied_q[c].T)
        for k in np.nonzero(np.any(omega != 0, axis=0))[0]:
            y += omega[:, k:k + 1] * (q_dot @ red.load_qdot[k].T)
        P = red.pair_inertia
        if P is not None:                         # nl: the moment's terms of second order
            y[:, 3:] += pair_inertia.clamp_moment(
                P, omega, s[:, MotionScalars.ALPHA], q, q_dot,
                q_ddot + panel.damping.alpha * q_dot)
        return panel_to_frame(panel, y)


def clamp_load_gradients(red, panel: Panel, omega: np.ndarray, s: np.ndarray,
                         state: tuple | None = None) -> tuple:
    """(dy/dq, dy/dq_dot, dy/dq_ddot), each (6, n), of :func:`clamp_loads` at one row of
    motion (omega (3,), s (12 + applied loads,)), in panel components; on a basis with a
    mode-pair inertia (nl) they depend on the coordinates, ``state`` = (q, q_dot, q_ddot)."""
    dq = np.tensordot(s[:12], red.load_q, axes=1)
    for c, f in enumerate(s[12:]):
        dq = dq + f * red.applied_q[c]
    dqd = np.tensordot(omega, red.load_qdot, axes=1) + panel.damping.alpha * red.load_qddot
    P = red.pair_inertia
    if P is None:
        return dq, dqd, red.load_qddot
    q, q_dot, q_ddot = state
    alpha_R = panel.damping.alpha
    second = pair_inertia.clamp_moment_gradients(P, omega, s[MotionScalars.ALPHA], q, q_dot,
                                                 q_ddot + alpha_R * q_dot, alpha_R)
    dqdd = red.load_qddot.copy()
    for d, extra in zip((dq, dqd, dqdd), second):
        d[3:] += extra
    return dq, dqd, dqdd


def clamp_load_qddot_gradient(red, panel: Panel, omega: np.ndarray, s: np.ndarray,
                              state: tuple | None = None) -> np.ndarray:
    """dy/dq_ddot of :func:`clamp_load_gradients` alone: A itself on a basis without a
    mode-pair inertia (the mass matrix of a coupled system asks for it at every output)."""
    if red.pair_inertia is None:
        return red.load_qddot
    dqdd = red.load_qddot.copy()
    dqdd[3:] += pair_inertia.acceleration_gradient(red.pair_inertia, state[0])
    return dqdd


# --- frames and drive torques ------------------------------------------------------------------


def rigid_body_load(frame, m) -> np.ndarray:
    """(nt, 6) d'Alembert load and weight of a frame's own rigid body, about its origin in its
    components (module docstring), from its motion ``m`` (``motion.FrameMotion``)."""
    c, I = frame.center, frame.inertia
    a_c = point_acceleration(m.acc_origin, m.omega, m.alpha, c)
    F = -frame.mass * a_c
    M = -(m.alpha @ I.T + cross(m.omega, m.omega @ I.T)) + cross(c, F)
    return np.hstack([F, M])


@dataclass
class LoadKinematics:
    """What the loads need of the motion at times t, computed at once: the panels' motions
    (for the full model's reaction), the frames' child-to-parent rotations and their rigid
    bodies' loads (for the drive torques)."""

    t: np.ndarray
    panels: dict      # panel -> (nt, 9): MotionScalars.VECTOR (a_O, alpha, omega)
    rotations: dict   # frame (with a parent frame) -> (nt, 3, 3)
    rigid: dict       # frame with a rigid body -> (nt, 6)

    @classmethod
    def create(cls, scene: Scene, t: np.ndarray, with_panels: bool = False,
               states: dict | None = None, frames: dict | None = None) -> "LoadKinematics":
        """``states``: ``motion.frame_motion``'s, for hinges that follow from dynamics;
        ``frames``: every frame's motion at t if already known (``motion.frame_motions``)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        states = states or {}
        panels = {}
        with np.errstate(all="ignore"):  # a motion that is not finite is reported by the run
            if with_panels:

                for name, panel in scene.panels.items():
                    panels[name] = motion_at(scene, panel, t, states)
            rotations = {name: relative_rotation(f.rotation, f.hinge, t, states.get(name))
                         for name, f in scene.frames.items() if f.parent != GROUND}
            rigid = {name: rigid_body_load(f, frames[name] if frames else
                                           frame_motion(scene, name, t, states))
                     for name, f in scene.frames.items() if f.is_rigid_body}
        return cls(t, panels, rotations, rigid)

    def row(self, i: int) -> "LoadKinematics":
        """The kinematics at the single time t[i]."""
        def pick(d):
            return {k: v[i:i + 1] for k, v in d.items()}
        return LoadKinematics(self.t[i:i + 1], pick(self.panels), pick(self.rotations),
                              pick(self.rigid))


def frame_loads(scene: Scene, kin: LoadKinematics, panel_loads: dict) -> dict:
    """Total load (nt, 6) on each frame about its origin, in its components: its panels'
    (``panel_loads``, frame components), its own rigid body's, and its children's totals
    passed through their hinges."""
    nt = len(kin.t)
    totals = {name: kin.rigid.get(name, np.zeros((nt, 6))) for name in scene.frames}
    for name, y in panel_loads.items():
        totals[scene.panels[name].frame] = totals[scene.panels[name].frame] + y
    for name in reversed(list(scene.frames)):       # children before their parents
        frame = scene.frames[name]
        if frame.parent != GROUND:
            totals[frame.parent] = totals[frame.parent] + transported(
                kin.rotations[name], frame.origin, totals[name])
    return totals


def drive_torques(scene: Scene, kin: LoadKinematics, panel_loads: dict) -> dict:
    """tau = -n . M_B (nt,) of every hinged frame (module docstring)."""
    totals = frame_loads(scene, kin, panel_loads)
    return {name: -totals[name][:, 3:] @ scene.frames[name].hinge.axis
            for name in hinged_frames(scene)}


def history_block(scene: Scene, t, panel_loads: dict) -> np.ndarray:
    """The ``load_columns`` (nt, 6 panels + hinges) from the panels' clamp loads at the
    times t (or their ``LoadKinematics``)."""
    kin = t if isinstance(t, LoadKinematics) else LoadKinematics.create(scene, t)
    with np.errstate(all="ignore"):
        torques = drive_torques(scene, kin, panel_loads)
    return np.column_stack([panel_loads[p] for p in scene.panels]
                           + [torques[f] for f in hinged_frames(scene)])


def history_table(scene: Scene, times: np.ndarray, panels: list) -> np.ndarray:
    """(rows, 1 + columns) of ``history.csv`` on the output grid ``times``: per panel, in
    scene order, ``(rows, monitors, clamp)`` with the grid rows it reached; its cells
    elsewhere (after it stopped) are NaN, written empty. Columns: t, the monitors, then the
    clamp loads and drive torques (:func:`load_columns`)."""
    def on_grid(rows: np.ndarray, values: np.ndarray) -> np.ndarray:
        block = np.full((len(times), values.shape[1]), np.nan)
        block[rows] = values
        return block

    monitors = [on_grid(rows, m) for rows, m, _ in panels]
    clamp = {p: on_grid(rows, y) for p, (rows, _, y) in zip(scene.panels, panels)}
    return np.column_stack([times] + monitors + [history_block(scene, times, clamp)])


def summary_peaks(scene: Scene, columns: list[str], data: np.ndarray) -> dict:
    """summary.json's ``peaks`` (the monitor displacements, as before), ``load_peaks``
    (clamp loads and drive torques) and ``peak_drive_torque`` (per hinged frame): peak
    absolute values and their times."""
    every = peaks(columns, data)
    out = {"peaks": {k: v for k, v in every.items() if column_quantity(k) == "displacement"},
           "load_peaks": {k: v for k, v in every.items() if column_quantity(k) != "displacement"}}
    out["peak_drive_torque"] = {f: out["load_peaks"][f"{f}.torque"] for f in hinged_frames(scene)
                                if f"{f}.torque" in out["load_peaks"]}
    return out
