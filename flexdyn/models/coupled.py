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
the drive torque of the prescribed case (``loads.drive_torques``), linear in the panels'
coordinates through the clamp-load operators. Each step solves the system by Newton
(``timestep.coupled``): the panels' own blocks and the torque's dependence on q exactly, its
dependence on theta and its rates by differences of the residual, the applied torque's
partials exactly (``expr.Expr.partials``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from flexdyn.errors import NumericalError
from flexdyn.input.attached import unit_functions
from flexdyn.kinematics import loads
from flexdyn.kinematics.carrier import CarrierGroup
from flexdyn.kinematics.motion import panel_motion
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
    """R(t, d, v, a) of one carrier group (module docstring); a
    ``timestep.coupled.ImplicitSystem``."""

    def __init__(self, scene, group: CarrierGroup, systems: dict):
        self.scene, self.group, self.systems = scene, group, systems
        self.frame = group.frame
        self.hinge = scene.frames[group.frame].hinge
        sizes = [systems[p].n for p in group.panels]
        ends = np.cumsum([0] + sizes)
        self.slices = {p: slice(int(a), int(b)) for p, a, b in zip(group.panels, ends, ends[1:])}
        self.size = int(ends[-1]) + 1
        self.scale = np.ones(self.size)
        self.scale[-1] = np.sqrt(max(self._axis_inertia(), 1e-300))
        self.blocks = [np.arange(self.size - 1), np.array([self.size - 1])]

    def _axis_inertia(self) -> float:
        """The rigid inertia about the hinge axis of everything it carries (at rest)."""
        a = np.zeros(self.size)
        a[-1] = 1.0
        z = np.zeros(self.size)
        return float(self._required_torque(0.0, z, z, a)[0] - self._required_torque(0.0, z, z,
                                                                                       z)[0])

    def _state(self, d, v, a) -> dict:
        return {self.frame: (np.array([d[-1]]), np.array([v[-1]]), np.array([a[-1]]))}

    def _motion(self, name: str, t: float, states: dict):
        """omega (1, 3) and the scalars (1, 12 + applied) of a panel."""
        panel = self.scene.panels[name]
        m = panel_motion(self.scene, panel, np.array([t]), states)
        s = m.scalars()
        red = self.systems[name].red
        if getattr(red, "applied_names", ()):
            s = np.hstack([s, unit_functions(panel, red.applied_names, np.array([t]))])
        return m.omega, s

    def _required_torque(self, t, d, v, a):
        """(T_required, {panel: (omega, s)}, kinematics) at one state."""
        states = self._state(d, v, a)
        motions, y = {}, {}
        for name, sl in self.slices.items():
            omega, s = motions[name] = self._motion(name, t, states)
            y[name] = loads.clamp_loads(self.systems[name].red, self.scene.panels[name], omega,
                                        s, d[None, sl], v[None, sl], a[None, sl])
        kin = loads.LoadKinematics.create(self.scene, np.array([t]), states=states)
        tau = loads.drive_torques(self.scene, kin, y)[self.frame][0]
        return tau, motions, kin

    def _internal(self, t, d, v, a) -> tuple:
        """The residual without the applied torque, with the motions and kinematics."""
        tau, motions, kin = self._required_torque(t, d, v, a)
        r = np.empty(self.size)
        parts = {}
        for name, sl in self.slices.items():
            omega, s = motions[name]
            r[sl], *parts[name] = self.systems[name].balance(omega[0], s[0], d[sl], v[sl], a[sl])
        r[-1] = tau
        return r, motions, kin, parts

    def applied(self, t, theta, theta_dot) -> tuple:
        """The applied torque and its partials in theta and theta_dot."""
        f, f_th, f_thd = (float(x) for x in self.hinge.torque.partials(t, theta, theta_dot))
        if not np.isfinite(f):
            raise StepFailure(t, f"the torque of hinge {self.frame} is not finite "
                                 f"(NaN or Inf) at theta = {theta:.6g} rad")
        return f, f_th, f_thd

    def residual(self, t, d, v, a) -> np.ndarray:
        r = self._internal(t, d, v, a)[0].copy()
        r[-1] -= self.applied(t, d[-1], v[-1])[0]
        return r

    def jacobians(self, t, d, v, a) -> tuple:
        n = self.size
        Ra, Rv, Rd = np.zeros((n, n)), np.zeros((n, n)), np.zeros((n, n))
        r0, motions, kin, parts = self._internal(t, d, v, a)
        for name, sl in self.slices.items():
            omega, s = motions[name]
            Ra[sl, sl] = np.eye(sl.stop - sl.start)
            Rv[sl, sl], Rd[sl, sl] = parts[name]
            w = loads.torque_weights(self.scene, kin, self.frame, self.scene.panels[name])
            gq, gqd, gqdd = loads.clamp_load_gradients(self.systems[name].red,
                                                       self.scene.panels[name], omega[0], s[0])
            Rd[-1, sl], Rv[-1, sl], Ra[-1, sl] = w @ gq, w @ gqd, w @ gqdd
        for J, x in ((Rd, d), (Rv, v), (Ra, a)):      # the hinge's columns by differences
            step = 1e-7 * max(1.0, abs(x[-1]))
            xp = x.copy()
            xp[-1] += step
            args = [xp if y is x else y for y in (d, v, a)]
            J[:, -1] = (self._internal(t, *args)[0] - r0) / step
        _, f_th, f_thd = self.applied(t, d[-1], v[-1])
        Rd[-1, -1] -= f_th
        Rv[-1, -1] -= f_thd
        return Ra, Rv, Rd

    def failure(self, exc: StepFailure) -> NumericalError:
        """The run's numerical failure, naming the group's panels, the time and cause."""
        return NumericalError(", ".join(self.group.panels), exc.t,
                              f"{exc.cause} (the panels coupled through hinge {self.frame})")


def initial_state(scene, group: CarrierGroup, size: int) -> tuple[np.ndarray, np.ndarray]:
    """d0, v0: the panels at rest, the hinge at theta0, theta_dot0."""
    hinge = scene.frames[group.frame].hinge
    d0, v0 = np.zeros(size), np.zeros(size)
    d0[-1], v0[-1] = hinge.theta0, hinge.theta_dot0
    return d0, v0


def recorded_motion(system: CoupledSystem, traj) -> tuple:
    """(t, theta, theta_dot, theta_ddot) at the outputs, theta_ddot consistent with the
    equations there (not generalized-alpha's a), every output's accelerations, and the
    failure that ends them early (the rows from the first whose equations cannot be solved
    are dropped; None when all are kept)."""
    from flexdyn.timestep.coupled import consistent_acceleration

    acc = np.zeros_like(traj.d)
    for i, (t, d, v) in enumerate(zip(traj.t, traj.d, traj.v)):
        try:
            acc[i] = consistent_acceleration(system, float(t), d, v, acc[i - 1] if i else None)
        except StepFailure as exc:
            traj.t, traj.d, traj.v, acc = traj.t[:i], traj.d[:i], traj.v[:i], acc[:i]
            return (traj.t, traj.d[:, -1], traj.v[:, -1], acc[:, -1]), acc, exc
    return (traj.t, traj.d[:, -1], traj.v[:, -1], acc[:, -1]), acc, None


@dataclass
class GroupRun:
    """A carrier group's run on the output grid: times, each panel's q, q_dot, q_ddot, the
    hinge's recorded motion, the scene that replays it, and how the run ended."""

    t: np.ndarray
    coordinates: dict         # panel -> (q, q_dot, q_ddot), each (rows, n)
    recorded: dict            # frame -> (t, theta, theta_dot, theta_ddot)
    replay: object            # the scene with the hinge prescribed as recorded
    completed: bool
    reason: str
    stats: dict


def run_group(scene, group: CarrierGroup, systems: dict, t_end: float, dt: float,
              rho_inf: float, every: int, rtol: float | None, atol_q: float | None) -> GroupRun:
    """Integrate one carrier group from rest (the hinge at theta0, theta_dot0); a failure
    stops every panel of the group at its time, the rows before it kept (none: the
    NumericalError is raised)."""
    from flexdyn.kinematics.carrier import recorded_scene
    from flexdyn.timestep.coupled import integrate_coupled

    system = CoupledSystem(scene, group, systems)
    d0, v0 = initial_state(scene, group, system.size)
    atol = [atol_q, rtol * 1e-3 * system.scale[-1]] if rtol else None
    traj = integrate_coupled(system, t_end, dt, d0, v0, rho_inf=rho_inf, output_every=every,
                             rtol=rtol, atol=atol)
    motion, acc, late = recorded_motion(system, traj)
    failure = traj.failure or late
    if not len(traj.t):
        raise system.failure(failure)
    recorded = {group.frame: motion}
    coordinates = {p: (traj.d[:, sl], traj.v[:, sl], acc[:, sl])
                   for p, sl in system.slices.items()}
    return GroupRun(traj.t, coordinates, recorded, recorded_scene(scene, recorded),
                    failure is None, str(system.failure(failure)) if failure else "",
                    traj.stats)
