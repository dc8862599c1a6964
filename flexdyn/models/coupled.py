"""The reduced models under a torque-driven hinge (FORMULATION.md section 10): the hinge angle
theta joins the coordinates of the panels it carries in one implicit system,
z = [q_1; ...; q_P; theta],

    E_p(omega, s; q_p, q_p', q_p'') = 0                   (each panel's equations)
    T_required(theta, theta', theta'', q, q', q'') = tau(t, theta, theta')   (section 7)

with omega and the motion scalars s of each panel functions of (theta, theta', theta'')
through the frame tree (``motion.frame_motion`` with the hinge's state): in ``kg`` K_G
follows the unknown rates and accelerations, in ``nl`` the cubic force's stiffening does.
A panel's equations are its model's (:class:`PanelEquations`: ``modal_system.ReducedSystem``,
``nl.NonlinearPanel``), one implementation for every reduced model. The required torque is
the drive torque of the prescribed case (``loads.drive_torques``): linear in the panels'
coordinates through the clamp-load operators in ``linear``/``kg``, with the moment's terms of
second order in q (the mode-pair inertia, ``kinematics.pair_inertia``) in ``nl``. Each step
solves the system by Newton (``timestep.coupled``): the panels' own blocks and the torque's
dependence on q exactly, its dependence on theta and its rates by differences of the
residual, the applied torque's partials exactly (``expr.Expr.partials``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import Protocol

import numpy as np

from flexdyn.errors import NumericalError
from flexdyn.kinematics import loads
from flexdyn.kinematics.carrier import CarrierGroup
from flexdyn.kinematics.carrier_equations import coordinates, load_weights
from flexdyn.kinematics.motion import frame_motions, panel_motion_in, with_applied
from flexdyn.timestep.control import carrier_atol
from flexdyn.timestep.coupled import StepFailure


class PanelEquations(Protocol):
    """A reduced panel's equations at one row of motion, its basis (``red``: the clamp-load
    operators of ``loads.clamp_loads``) and its coordinate count ``n``."""

    n: int
    red: object

    def balance(self, omega: np.ndarray, s: np.ndarray, q: np.ndarray, q_dot: np.ndarray,
                q_ddot: np.ndarray) -> tuple:
        """(E, dE/dq_dot, dE/dq): the residual of its equations (mass-normalized: dE/dq_ddot
        = I) and its partial Jacobians."""
        ...


class CoupledSystem:
    """R(t, d, v, a) of one carrier group, d = [q_1; ...; q_P; x] with x the dynamic frame's
    coordinates (``carrier_equations``); a ``timestep.coupled.ImplicitSystem``."""

    def __init__(self, scene, group: CarrierGroup, systems: dict):
        self.scene, self.group, self.systems = scene, group, systems
        self.frame = group.frame
        self.carrier = coordinates(scene, group.frame)
        k = self.carrier.size
        sizes = [systems[p].n for p in group.panels]
        ends = np.cumsum([0] + sizes)
        self.slices = {p: slice(int(a), int(b)) for p, a, b in zip(group.panels, ends, ends[1:])}
        self.x = slice(int(ends[-1]), int(ends[-1]) + k)
        self.size = int(ends[-1]) + k
        self.blocks = [np.arange(self.x.start), np.arange(self.x.start, self.size)]
        self.scale = np.ones(self.size)
        self._last = None        # the last state's _internal (key: t and the state's bytes)
        d0, v0 = self.initial()
        Ra = self.jacobians(0.0, d0, v0, np.zeros(self.size))[0]
        self.inertia = np.diag(Ra)[self.x]       # the carrier's, at rest (its scale)
        self.scale[self.x] = np.sqrt(np.maximum(np.abs(self.inertia), 1e-300))

    def initial(self) -> tuple[np.ndarray, np.ndarray]:
        """d0, v0: the panels at rest, the carrier at its initial state."""
        d0, v0 = np.zeros(self.size), np.zeros(self.size)
        d0[self.x], v0[self.x] = self.carrier.initial()
        return d0, v0

    def _motion(self, name: str, t: np.ndarray, frames: dict):
        """omega (rows, 3) and the scalars (rows, 12 + applied) of a panel at the times t,
        its frame's motion in ``frames``."""
        panel = self.scene.panels[name]
        return with_applied(panel_motion_in(frames, panel, t), panel,
                            self.systems[name].red.applied_names, t)

    def _rows(self, t: float, D, V, A) -> tuple:
        """The residual without the applied loads at rows of states (D, V, A), vectorized
        over the rows' motion and loads; with the first row's motions, kinematics and the
        panels' Jacobian blocks."""
        x, rows = self.x, len(D)
        times = np.full(rows, float(t))
        states = self.carrier.states(D[:, x], V[:, x], A[:, x])
        frames = frame_motions(self.scene, times, states)
        motions, y = {}, {}
        for name, sl in self.slices.items():
            omega, s = motions[name] = self._motion(name, times, frames)
            y[name] = loads.clamp_loads(self.systems[name].red, self.scene.panels[name], omega,
                                        s, D[:, sl], V[:, sl], A[:, sl])
        kin = loads.LoadKinematics.create(self.scene, times, states=states, frames=frames)
        R = np.empty((rows, self.size))
        R[:, x] = -loads.frame_loads(self.scene, kin, y)[self.frame] @ self.carrier.E
        parts = {}
        for name, sl in self.slices.items():
            omega, s = motions[name]
            for i in range(rows):
                R[i, sl], *part = self.systems[name].balance(omega[i], s[i], D[i, sl], V[i, sl],
                                                             A[i, sl])
                if i == 0:
                    parts[name] = part
        first = {n: (o[:1], s[:1]) for n, (o, s) in motions.items()}
        return R, first, kin.row(0), parts

    def _internal(self, t, d, v, a) -> tuple:
        """:meth:`_rows` of one state: (r, motions, kinematics, the panels' blocks); the last
        state's kept (a Jacobian's base row is the next residual's)."""
        key = (t, d.tobytes(), v.tobytes(), a.tobytes())
        if self._last is not None and self._last[0] == key:
            return self._last[1]
        R, motions, kin, parts = self._rows(t, d[None], v[None], a[None])
        return self._keep(key, (R[0], motions, kin, parts))

    def _keep(self, key: tuple, internal: tuple) -> tuple:
        self._last = (key, internal)
        return internal

    def _with_shifts(self, t, d, v, a, which: tuple, relative: bool = True) -> tuple:
        """:meth:`_rows` of the state and of it shifted in each carrier coordinate of d, v or
        a (``which``: 0, 1, 2) by 1e-7 of it (at least 1e-7; by 1 unless ``relative``), in
        one evaluation: (the state's :meth:`_internal`, the shifted rows' residuals, the
        shifts)."""
        x, k = self.x, self.x.stop - self.x.start
        Z = [np.repeat(z[None], 1 + len(which) * k, axis=0) for z in (d, v, a)]
        steps = []
        for block, w in enumerate(which):
            z = (d, v, a)[w]
            for j in range(k):
                step = 1e-7 * max(1.0, abs(z[x.start + j])) if relative else 1.0
                Z[w][1 + block * k + j, x.start + j] += step
                steps.append(step)
        R, motions, kin, parts = self._rows(t, *Z)
        internal = self._keep((t, d.tobytes(), v.tobytes(), a.tobytes()),
                              (R[0], motions, kin, parts))
        return internal, R[1:], steps

    def _weights(self, kin, name: str) -> np.ndarray:
        """(k, 6) the derivative of the carrier's equations in panel ``name``'s clamp load
        at kin's time (``carrier_equations.load_weights``)."""
        return load_weights(self.carrier, self.scene, kin, self.scene.panels[name])

    def applied(self, t, d, v, partials: bool = True) -> tuple:
        try:
            return self.carrier.applied(t, d[self.x], v[self.x], partials)
        except FloatingPointError as exc:
            raise StepFailure(t, str(exc)) from None

    def residual(self, t, d, v, a) -> np.ndarray:
        r = self._internal(t, d, v, a)[0].copy()
        r[self.x] -= self.applied(t, d, v, partials=False)[0]
        return r

    def mass_jacobian(self, t, d, v, a) -> np.ndarray:
        """R_a alone: the panels' identity blocks, the carrier's rows from the clamp loads'
        q_ddot operators, its columns by differences (the accelerations enter linearly)."""
        n, x = self.size, self.x
        Ra = np.zeros((n, n))
        (r0, motions, kin, _), shifted, _ = self._with_shifts(t, d, v, a, (2,), False)
        for name, sl in self.slices.items():
            omega, s = motions[name]
            Ra[sl, sl] = np.eye(sl.stop - sl.start)
            panel = self.scene.panels[name]
            Ra[x, sl] = self._weights(kin, name) @ loads.clamp_load_qddot_gradient(
                self.systems[name].red, panel, omega[0], s[0], (d[sl], v[sl], a[sl]))
        Ra[:, x] = (shifted - r0).T
        return Ra

    def jacobians(self, t, d, v, a) -> tuple:
        n, x = self.size, self.x
        Ra, Rv, Rd = np.zeros((n, n)), np.zeros((n, n)), np.zeros((n, n))
        # the carrier's columns by differences, the state and every shifted one in one
        # evaluation
        (r0, motions, kin, parts), shifted, steps = self._with_shifts(t, d, v, a, (0, 1, 2))
        for name, sl in self.slices.items():
            omega, s = motions[name]
            Ra[sl, sl] = np.eye(sl.stop - sl.start)
            Rv[sl, sl], Rd[sl, sl] = parts[name]
            panel = self.scene.panels[name]
            W = self._weights(kin, name)
            gq, gqd, gqdd = loads.clamp_load_gradients(self.systems[name].red, panel, omega[0],
                                                       s[0], (d[sl], v[sl], a[sl]))
            Rd[x, sl], Rv[x, sl], Ra[x, sl] = W @ gq, W @ gqd, W @ gqdd
        k = x.stop - x.start
        for which, J in enumerate((Rd, Rv, Ra)):
            for j in range(k):
                i = which * k + j
                J[:, x.start + j] = (shifted[i] - r0) / steps[i]
        _, f_d, f_v = self.applied(t, d, v)
        Rd[x, x] -= f_d
        Rv[x, x] -= f_v
        return Ra, Rv, Rd

    def accept(self, d) -> None:
        self.carrier.accept(d[self.x])

    def record(self, t, d, v, a):
        return self.carrier.record(t, d[self.x], v[self.x], a[self.x])

    def failure(self, exc: StepFailure) -> NumericalError:
        """The run's numerical failure, naming the group's panels, the time and cause."""
        return NumericalError(", ".join(self.group.panels), exc.t,
                              f"{exc.cause} (the panels coupled through frame {self.frame})")


@dataclass
class GroupRun:
    """A carrier group's run on the output grid: times, each panel's q, q_dot, q_ddot, the
    hinge's recorded motion, the scene that replays it, and how the run ended."""

    t: np.ndarray
    coordinates: dict         # panel -> (q, q_dot, q_ddot, generalized-alpha's a), (rows, n)
    recorded: dict            # frame -> its recorded motion (``carrier.recorded_motion``)
    replay: object            # the scene with the hinge prescribed as recorded
    completed: bool
    reason: str
    stats: dict


def run_group(scene, group: CarrierGroup, systems: dict, t_end: float, dt: float,
              rho_inf: float, every: int, rtol: float | None, atol_q: float | None,
              make=CoupledSystem) -> GroupRun:
    """Integrate one carrier group from rest (its dynamic frame at its initial state); a failure
    stops every panel of the group at its time, the rows before it kept (none: the
    NumericalError is raised). ``make(scene, group, systems)`` builds its system (a
    :class:`CoupledSystem`; ``hinge_loop.hinge_system`` for its compiled cases)."""
    from flexdyn.kinematics.carrier import recorded_motion, recorded_scene
    from flexdyn.timestep.coupled import integrate_coupled

    system = make(scene, group, systems)
    d0, v0 = system.initial()
    atol = [atol_q, carrier_atol(rtol, system.inertia)] if rtol else None
    # a system with its own compiled run (``hinge_loop.GroundHinge``) integrates itself
    integrate = getattr(system, "integrate", partial(integrate_coupled, system))
    traj = integrate(t_end, dt, d0, v0, rho_inf=rho_inf, output_every=every, rtol=rtol,
                     atol=atol)
    if not len(traj.t):
        raise system.failure(traj.failure)
    recorded = {group.frame: recorded_motion(system.carrier, traj.records)}
    coordinates_ = {p: (traj.d[:, sl], traj.v[:, sl], traj.a[:, sl], traj.a_step[:, sl])
                    for p, sl in system.slices.items()}
    return GroupRun(traj.t, coordinates_, recorded, recorded_scene(scene, recorded),
                    traj.failure is None,
                    str(system.failure(traj.failure)) if traj.failure else "", traj.stats)
