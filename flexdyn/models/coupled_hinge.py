"""The reduced modal models (``linear``, ``kg``) under a torque-driven hinge, compiled: the
residual of :class:`~flexdyn.models.coupled.CoupledSystem` for the case that covers the
spacecraft slew and the driven hub, a hinge frame H whose panels are all clamped to H itself
(no frames below it), evaluated by numba kernels instead of the general frame tree.

Everything that does not depend on the unknowns is taken once per time: the motion of H's
parent (prescribed, or ground with gravity as -g), the applied loads' time functions. At
rows of states (theta, theta', theta'') and panel coordinates the kernels give, with the
formulas of ``motion.child_motion`` and ``loads``:

    R = C0 Rot(n, theta),  omega_H = R^T omega_P + theta' n,
    alpha_H = R^T alpha_P + theta'' n + (R^T omega_P) x (theta' n),
    a_H = R^T (a_P + alpha_P x p + omega_P x (omega_P x p));

each panel's motion scalars s (a fixed child of H), its equations q'' + C q' + K q - Q
(``modal_system.ReducedSystem.operators``) and clamp load y (``loads.clamp_loads``)
transported to H; the hinge's row -n . (M_H + sum_p M_p), with M_H the moment of H's own
rigid body (``loads.rigid_body_load``). The applied torque, the Jacobian's assembly and the
Newton steps stay :class:`CoupledSystem`'s, so both paths solve the same equations
(``tests/test_coupled_hinge.py`` checks the residual, the Jacobians and a run against the
general path).
"""

from __future__ import annotations

import numpy as np

from flexdyn.input.attached import unit_functions
from flexdyn.input.scene import GROUND
from flexdyn.kinematics.loads import transport_matrix
from flexdyn.kinematics.motion import frame_motion
from flexdyn.models.coupled import CoupledSystem
from flexdyn.timestep.jit import JIT, kernel


@kernel
def _cross_into(a, b, out):
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@kernel
def _hinge_rows(th, thd, thdd, C0, N, NN, axis, w_p, al_p, a_p, p, mass, center, inertia,
                omega, alpha, acc, torque):
    """omega, alpha, a_O of H (rows, 3) at rows of the hinge's state (module docstring), and
    -n . M of H's own rigid body's d'Alembert load about its origin (rows,)."""
    R = np.empty((3, 3))
    w_in, spin, t1, t2 = np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    a_abs, a_c, Iw, F = np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    _cross_into(w_p, p, t1)
    _cross_into(w_p, t1, t2)
    _cross_into(al_p, p, t1)
    for j in range(3):
        a_abs[j] = a_p[j] + t1[j] + t2[j]
    for r in range(th.shape[0]):
        s, c1 = np.sin(th[r]), 1.0 - np.cos(th[r])
        for i in range(3):
            for j in range(3):
                x = 0.0
                for k in range(3):
                    rot = (1.0 if k == j else 0.0) + s * N[k, j] + c1 * NN[k, j]
                    x += C0[i, k] * rot
                R[i, j] = x
        for j in range(3):
            w_in[j] = R[0, j] * w_p[0] + R[1, j] * w_p[1] + R[2, j] * w_p[2]
            alpha[r, j] = R[0, j] * al_p[0] + R[1, j] * al_p[1] + R[2, j] * al_p[2]
            acc[r, j] = R[0, j] * a_abs[0] + R[1, j] * a_abs[1] + R[2, j] * a_abs[2]
            spin[j] = thd[r] * axis[j]
        _cross_into(w_in, spin, t1)
        for j in range(3):
            omega[r, j] = w_in[j] + spin[j]
            alpha[r, j] += thdd[r] * axis[j] + t1[j]
        # the rigid body: a_c = a_O + alpha x c + omega x (omega x c), F = -m a_c,
        # M = -(I alpha + omega x I omega) + c x F
        _cross_into(alpha[r], center, t1)
        _cross_into(omega[r], center, t2)
        _cross_into(omega[r], t2, a_c)
        for j in range(3):
            a_c[j] += acc[r, j] + t1[j]
            F[j] = -mass * a_c[j]
            Iw[j] = inertia[j, 0] * omega[r, 0] + inertia[j, 1] * omega[r, 1] \
                + inertia[j, 2] * omega[r, 2]
        _cross_into(omega[r], Iw, t1)
        _cross_into(center, F, t2)
        m = 0.0
        for j in range(3):
            m += axis[j] * (-(inertia[j, 0] * alpha[r, 0] + inertia[j, 1] * alpha[r, 1]
                              + inertia[j, 2] * alpha[r, 2] + t1[j]) + t2[j])
        torque[r] = -m


@kernel
def _panel_rows(omega, alpha, acc, f, Cp, op, Q, Qd, Qdd, k0, k_stack, g_stack, damping,
                loads, load_rigid, load_qddot, load_q, load_qdot, applied_rigid, applied_q,
                alpha_R, axis, res, moment_axis, W, S, C0, K0):
    """A panel's omega W (rows, 3) and motion scalars S (rows, 12 + L) from H's motion (a
    fixed child of H), its residual q'' + C q' + K q - Q (rows, n), the axis moment of its
    clamp load about H's origin (rows,), and C, K of the first row."""
    rows, n = Q.shape
    L = f.shape[0]
    nk = k_stack.shape[0]
    K, C = np.empty((n, n)), np.empty((n, n))
    coeff, y, acc_q = np.empty(nk), np.empty(6), np.empty(n)
    F, M, t1, t2, t3 = np.empty(3), np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    for r in range(rows):
        _cross_into(alpha[r], op, t1)
        _cross_into(omega[r], op, t2)
        _cross_into(omega[r], t2, t3)
        for j in range(3):
            t2[j] = acc[r, j] + t1[j] + t3[j]
        for j in range(3):
            W[r, j] = Cp[0, j] * omega[r, 0] + Cp[1, j] * omega[r, 1] + Cp[2, j] * omega[r, 2]
            S[r, j] = Cp[0, j] * t2[0] + Cp[1, j] * t2[1] + Cp[2, j] * t2[2]
            S[r, 3 + j] = Cp[0, j] * alpha[r, 0] + Cp[1, j] * alpha[r, 1] \
                + Cp[2, j] * alpha[r, 2]
        w = W[r]
        S[r, 6], S[r, 7], S[r, 8] = w[0] * w[0], w[1] * w[1], w[2] * w[2]
        S[r, 9], S[r, 10], S[r, 11] = w[0] * w[1], w[0] * w[2], w[1] * w[2]
        for c in range(L):
            S[r, 12 + c] = f[c]
        for j in range(3):
            coeff[j] = S[r, 3 + j]
        for j in range(12 + L):
            coeff[3 + j] = S[r, j]
        for i in range(n):
            for j in range(n):
                x = k0[i, j]
                for c in range(nk):
                    x += coeff[c] * k_stack[c, i, j]
                K[i, j] = x
                z = damping[i, j]
                for k in range(3):
                    z += w[k] * g_stack[k, i, j]
                C[i, j] = z
        for i in range(n):
            x = Qdd[r, i]
            for j in range(n):
                x += C[i, j] * Qd[r, j] + K[i, j] * Q[r, j]
            for c in range(12 + L):
                x -= S[r, c] * loads[c, i]
            res[r, i] = x
        if r == 0:
            C0[:, :] = C
            K0[:, :] = K
        for i in range(n):
            acc_q[i] = Qdd[r, i] + alpha_R * Qd[r, i]
        for i in range(6):
            x = 0.0
            for c in range(12):
                x += S[r, c] * load_rigid[c, i]
            for j in range(n):
                x += load_qddot[i, j] * acc_q[j]
                for c in range(12):
                    x += S[r, c] * load_q[c, i, j] * Q[r, j]
                for k in range(3):
                    x += w[k] * load_qdot[k, i, j] * Qd[r, j]
            for c in range(L):
                x += f[c] * applied_rigid[c, i]
                for j in range(n):
                    x += f[c] * applied_q[c, i, j] * Q[r, j]
            y[i] = x
        for i in range(3):
            F[i] = Cp[i, 0] * y[0] + Cp[i, 1] * y[1] + Cp[i, 2] * y[2]
            M[i] = Cp[i, 0] * y[3] + Cp[i, 1] * y[4] + Cp[i, 2] * y[5]
        _cross_into(op, F, t1)
        moment_axis[r] = axis[0] * (M[0] + t1[0]) + axis[1] * (M[1] + t1[1]) \
            + axis[2] * (M[2] + t1[2])


_NONE = np.zeros(0)


class _Panel:
    """One panel's packed operators (its equations and clamp loads) and place on H."""

    def __init__(self, system, panel):
        red, n = system.red, system.n
        L = len(red.applied_names)
        self.n, self.panel, self.names = n, panel, red.applied_names
        self.equations = system.kernel_operators()
        as_array = (lambda a, shape: np.ascontiguousarray(a if a is not None and L
                                                          else np.zeros(shape), dtype=float))
        self.loads = (np.ascontiguousarray(red.load_rigid, dtype=float),
                      np.ascontiguousarray(red.load_qddot, dtype=float),
                      np.ascontiguousarray(red.load_q, dtype=float),
                      np.ascontiguousarray(red.load_qdot, dtype=float),
                      as_array(red.applied_rigid, (0, 6)), as_array(red.applied_q, (0, 6, n)),
                      float(panel.damping.alpha))
        self.Cp = np.ascontiguousarray(panel.rotation, dtype=float)
        self.op = np.ascontiguousarray(panel.origin, dtype=float)


class HingeSystem(CoupledSystem):
    """:class:`CoupledSystem` of a hinge frame whose panels are its own, by the kernels
    (module docstring): the same residual, Jacobians and Newton steps."""

    def __init__(self, scene, group, systems: dict):
        frame = scene.frames[group.frame]
        self._frame = frame
        self._axis = np.ascontiguousarray(frame.hinge.axis, dtype=float)
        n = self._axis
        self._N = np.array([[0, -n[2], n[1]], [n[2], 0, -n[0]], [-n[1], n[0], 0]])
        self._NN = self._N @ self._N
        self._C0 = np.ascontiguousarray(frame.rotation, dtype=float)
        self._panels = {p: _Panel(systems[p], scene.panels[p]) for p in group.panels}
        self._at = {}            # t -> the parent's motion and applied functions at t
        self._ground = tuple(np.ascontiguousarray(x, dtype=float) for x in (
            np.zeros(3), np.zeros(3), -np.asarray(scene.gravity, dtype=float)))
        self._origin = np.ascontiguousarray(frame.origin, dtype=float)
        rigid = frame.is_rigid_body   # (a dynamic frame always is; zero loads otherwise)
        self._mass = float(frame.mass) if rigid else 0.0
        self._center = np.ascontiguousarray(frame.center, dtype=float)
        self._inertia = np.ascontiguousarray(frame.inertia if rigid else np.zeros((3, 3)),
                                             dtype=float)
        self._W = {p: (-np.concatenate([np.zeros(3), self._axis])[None]
                       @ transport_matrix(scene.panels[p].rotation, scene.panels[p].origin))
                   for p in group.panels}
        super().__init__(scene, group, systems)

    def _prescribed(self, t: float) -> tuple:
        """(omega_P, alpha_P, a_P) of H's parent and each panel's applied functions at t,
        kept for the last few t (a step's Newton and its output rows alternate)."""
        hit = self._at.get(t)
        if hit is not None:
            return hit
        f, times = self._frame, np.array([float(t)])
        if f.parent == GROUND:
            motion = self._ground
        else:
            m = frame_motion(self.scene, f.parent, times)
            motion = tuple(np.ascontiguousarray(x[0], dtype=float)
                           for x in (m.omega, m.alpha, m.acc_origin))
        applied = {name: (np.ascontiguousarray(unit_functions(pp.panel, pp.names, times)[0],
                                               dtype=float)
                          if len(pp.names) else _NONE)
                   for name, pp in self._panels.items()}
        if len(self._at) >= 8:
            self._at.pop(next(iter(self._at)))
        self._at[t] = values = (motion, applied)
        return values

    def _rows(self, t: float, D, V, A) -> tuple:
        (w_p, al_p, a_p), applied = self._prescribed(t)
        rows, xi = len(D), self.x.start
        omega, alpha, acc = np.empty((rows, 3)), np.empty((rows, 3)), np.empty((rows, 3))
        R = np.empty((rows, self.size))
        torque = R[:, xi]
        _hinge_rows(D[:, xi], V[:, xi], A[:, xi], self._C0, self._N, self._NN, self._axis,
                    w_p, al_p, a_p, self._origin, self._mass, self._center, self._inertia,
                    omega, alpha, acc, torque)
        first, parts = {}, {}
        moment = np.empty(rows)
        for name, sl in self.slices.items():
            pp = self._panels[name]
            W, S = np.empty((rows, 3)), np.empty((rows, 12 + len(pp.names)))
            C0, K0 = np.empty((pp.n, pp.n)), np.empty((pp.n, pp.n))
            _panel_rows(omega, alpha, acc, applied[name], pp.Cp, pp.op, D[:, sl], V[:, sl],
                        A[:, sl], *pp.equations, *pp.loads, self._axis, R[:, sl], moment, W,
                        S, C0, K0)
            torque -= moment
            first[name], parts[name] = (W[:1], S[:1]), [C0, K0]
        return R, first, None, parts

    def _weights(self, kin, name: str) -> np.ndarray:
        return self._W[name]


def compiled_case(scene, group, systems: dict) -> bool:
    """True where :class:`HingeSystem` applies: numba present, a torque-driven hinge without
    frames below it, every panel of the group clamped to it, every system a modal one
    (``kernel_operators``; nl's basis has its own terms)."""
    frame = scene.frames[group.frame]
    return (JIT is not None and not frame.is_free and frame.hinge is not None
            and not any(f.parent == group.frame for f in scene.frames.values())
            and all(scene.panels[p].frame == group.frame for p in group.panels)
            and all(hasattr(systems[p], "kernel_operators")
                    and systems[p].red.pair_inertia is None for p in group.panels))


def hinge_system(scene, group, systems: dict) -> CoupledSystem:
    """The group's coupled system: :class:`HingeSystem` where it applies, else the general
    :class:`CoupledSystem`."""
    cls = HingeSystem if compiled_case(scene, group, systems) else CoupledSystem
    return cls(scene, group, systems)


def prepare() -> None:
    """Load (or compile, once per machine: numba caches them) the kernels outside the timed
    online stage, with the array layouts of :meth:`HingeSystem._rows` (columns of the rows
    of states)."""
    if JIT is None:
        return
    n, z3, e3 = 2, np.zeros(3), np.eye(3)
    D, R = np.zeros((2, n + 1)), np.zeros((2, n + 1))
    omega, alpha, acc = np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, 3))
    _hinge_rows(D[:, n], D[:, n], D[:, n], e3, e3, e3, z3, z3, z3, z3, z3, 1.0, z3, e3,
                omega, alpha, acc, R[:, n])
    m = np.zeros((n, n))
    _panel_rows(omega, alpha, acc, _NONE, e3, z3, D[:, :n], D[:, :n], D[:, :n], m,
                np.zeros((15, n, n)), np.zeros((3, n, n)), m, np.zeros((12, n)),
                np.zeros((12, 6)), np.zeros((6, n)), np.zeros((12, 6, n)),
                np.zeros((3, 6, n)), np.zeros((0, 6)), np.zeros((0, 6, n)), 0.0, z3,
                R[:, :n], np.zeros(2), np.zeros((2, 3)), np.zeros((2, 12)), np.zeros((n, n)),
                np.zeros((n, n)))
