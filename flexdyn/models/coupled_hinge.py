"""The reduced models (``linear``, ``kg``, ``nl``) under a torque-driven hinge, compiled: the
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

each panel's motion scalars s (a fixed child of H), its equations (the modal models'
q'' + C q' + K q - Q of ``modal_system.ReducedSystem.operators``; nl's of
``nl.NonlinearPanel.balance`` by the compiled loop's ``cubic.linear_operators`` and
``cubic.internal_force``) and clamp load y (``loads.clamp_loads``, with nl's mode-pair
terms of ``pair_inertia.clamp_moment``) transported to H; the hinge's row
-n . (M_H + sum_p M_p), with M_H the moment of H's own rigid body
(``loads.rigid_body_load``). The applied torque, the Jacobian's assembly and the Newton
steps stay :class:`CoupledSystem`'s, so both paths solve the same equations
(``tests/test_coupled_hinge.py`` checks the residual, the Jacobians and a run against the
general path).
"""

from __future__ import annotations

import numpy as np

from flexdyn.input.attached import unit_functions
from flexdyn.input.scene import GROUND
from flexdyn.kinematics.loads import transport_matrix
from flexdyn.kinematics.motion import MotionScalars, frame_motion
from flexdyn.kinematics.vectors import cross_matrix
from flexdyn.models.coupled import CoupledSystem
from flexdyn.timestep.adaptive import assemble
from flexdyn.timestep.cubic import (internal_force, linear_forces, linear_operators,
                                    linear_products, matvec_into)
from flexdyn.timestep.jit import JIT, kernel


_PAIRS = np.array(MotionScalars.PAIRS, dtype=np.int64)   # the one order of w_k w_l


@kernel
def _cross_into(a, b, out):
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@kernel
def _transposed_into(A, x, out):
    """out = A^T x (3 x 3): a vector's components in a child's axes."""
    for j in range(3):
        out[j] = A[0, j] * x[0] + A[1, j] * x[1] + A[2, j] * x[2]


@kernel
def _point_acceleration_into(a, alpha, omega, p, out):
    """out = a + alpha x p + omega x (omega x p) (``motion.point_acceleration``)."""
    t1, t2 = np.empty(3), np.empty(3)
    _cross_into(alpha, p, t1)
    _cross_into(omega, p, t2)
    _cross_into(omega, t2, out)
    for j in range(3):
        out[j] += a[j] + t1[j]


@kernel
def _hinge_rows(th, thd, thdd, C0, N, NN, axis, w_p, al_p, a_p, p, mass, center, inertia,
                omega, alpha, acc, torque):
    """omega, alpha, a_O of H (rows, 3) at rows of the hinge's state (module docstring), and
    -n . M of H's own rigid body's d'Alembert load about its origin (rows,)."""
    R = np.empty((3, 3))
    w_in, spin, t1, t2 = np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    a_abs, a_c, Iw, F = np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    _point_acceleration_into(a_p, al_p, w_p, p, a_abs)
    for r in range(th.shape[0]):
        s, c1 = np.sin(th[r]), 1.0 - np.cos(th[r])
        for i in range(3):
            for j in range(3):
                x = 0.0
                for k in range(3):
                    rot = (1.0 if k == j else 0.0) + s * N[k, j] + c1 * NN[k, j]
                    x += C0[i, k] * rot
                R[i, j] = x
        _transposed_into(R, w_p, w_in)
        _transposed_into(R, al_p, alpha[r])
        _transposed_into(R, a_abs, acc[r])
        for j in range(3):
            spin[j] = thd[r] * axis[j]
        _cross_into(w_in, spin, t1)
        for j in range(3):
            omega[r, j] = w_in[j] + spin[j]
            alpha[r, j] += thdd[r] * axis[j] + t1[j]
        # the rigid body: a_c = a_O + alpha x c + omega x (omega x c), F = -m a_c,
        # M = -(I alpha + omega x I omega) + c x F
        _point_acceleration_into(acc[r], alpha[r], omega[r], center, a_c)
        for j in range(3):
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
def _panel_motion(omega, alpha, acc, Cp, op, f, w, s, mo):
    """A panel's omega w (3), motion scalars s (12 + L) and (a_O, alpha, omega, f) mo (9 + L)
    from H's motion at one row (a fixed child of H)."""
    a = np.empty(3)
    _point_acceleration_into(acc, alpha, omega, op, a)
    _transposed_into(Cp, omega, w)
    _transposed_into(Cp, a, s[0:3])
    _transposed_into(Cp, alpha, s[3:6])
    for j in range(3):
        mo[j], mo[3 + j], mo[6 + j] = s[j], s[3 + j], w[j]
    for p in range(6):
        s[6 + p] = w[_PAIRS[p, 0]] * w[_PAIRS[p, 1]]
    for c in range(f.shape[0]):
        s[12 + c] = f[c]
        mo[9 + c] = f[c]


@kernel
def _pair_products(P, x, U):
    """U (m, 3, 3) = sum_i x_i P[i], so that N(x, y) = sum_j y_j U_j: one pass over P."""
    m = x.shape[0]
    Pf, Uf = P.reshape(m, 9 * m), U.reshape(9 * m)
    Uf[:] = 0.0
    for i in range(m):
        xi, row = x[i], Pf[i]
        for k in range(9 * m):
            Uf[k] += xi * row[k]


@kernel
def _weighted(U, y, N):
    """N (3, 3) = sum_j y_j U_j."""
    N[:, :] = 0.0
    for j in range(y.shape[0]):
        for a in range(3):
            for b in range(3):
                N[a, b] += y[j] * U[j, a, b]


@kernel
def _axial_into(X, c, out):
    """out += c ax(X), ax(X) = (X23 - X32, X31 - X13, X12 - X21)."""
    out[0] += c * (X[1, 2] - X[2, 1])
    out[1] += c * (X[2, 0] - X[0, 2])
    out[2] += c * (X[0, 1] - X[1, 0])


@kernel
def _rate_into(X, w, c, out):
    """out += c (tr X w - X^T w)."""
    tr = X[0, 0] + X[1, 1] + X[2, 2]
    for x in range(3):
        out[x] += c * (tr * w[x] - (X[0, x] * w[0] + X[1, x] * w[1] + X[2, x] * w[2]))


@kernel
def _inertia_into(X, w, al, out):
    """out -= J al + w x J w, J = tr X I - X (the pair moment's inertia term in X)."""
    tr = X[0, 0] + X[1, 1] + X[2, 2]
    Jw, t1 = np.empty(3), np.empty(3)
    for x in range(3):
        Jw[x] = tr * w[x] - (X[x, 0] * w[0] + X[x, 1] * w[1] + X[x, 2] * w[2])
    _cross_into(w, Jw, t1)
    for x in range(3):
        out[x] -= tr * al[x] - (X[x, 0] * al[0] + X[x, 1] * al[1] + X[x, 2] * al[2]) + t1[x]


@kernel
def _load_products(q, qd, qdd, load_qddot, load_q, load_qdot, applied_q, alpha_R, P, X):
    """The clamp-load operators' products with a panel's state, which :func:`_axis_moment`
    weighs at any motion, into X = (LQ (12, 6), LV (3, 6), LA (6), AQ (L, 6), NP (3, 3, 3)):
    load_q q, load_qdot q', load_qddot (q'' + alpha_R q'), applied_q q and, where P is not
    empty, the mode-pair products N(q, q'' + alpha_R q'), N(q, q'), N(q, q)."""
    LQ, LV, LA, AQ, NP = X
    n, L = q.shape[0], AQ.shape[0]
    acc_q = np.empty(n)
    for i in range(n):
        acc_q[i] = qdd[i] + alpha_R * qd[i]
    matvec_into(load_q.reshape(72, n), q, LQ.reshape(72))
    matvec_into(load_qdot.reshape(18, n), qd, LV.reshape(18))
    matvec_into(load_qddot, acc_q, LA)
    matvec_into(applied_q.reshape(6 * L, n), q, AQ.reshape(6 * L))
    if P.shape[0] > 0:
        U = np.empty((n, 3, 3))
        _pair_products(P, q, U)
        _weighted(U, acc_q, NP[0])
        _weighted(U, qd, NP[1])
        _weighted(U, q, NP[2])


@kernel
def _axis_moment(s, w, load_rigid, applied_rigid, X, pairs, Cp, op, axis):
    """n . the moment about H's origin of a panel's clamp load at one row of motion (s, w)
    (``loads.clamp_loads``) from its state's products X (:func:`_load_products`); with the
    mode-pair moment (``pair_inertia.clamp_moment``) where ``pairs``: -ax N(q, q_acc)
    - 2 (tr N_r w - N_r^T w) - (J2 al + w x J2 w), N_r = N(q, q'), J2 = tr N I - N,
    N = N(q, q)."""
    LQ, LV, LA, AQ, NP = X
    y, F, M, t1 = np.empty(6), np.empty(3), np.empty(3), np.empty(3)
    for i in range(6):
        x = LA[i]
        for c in range(12):
            x += s[c] * (load_rigid[c, i] + LQ[c, i])
        for k in range(3):
            x += w[k] * LV[k, i]
        for c in range(AQ.shape[0]):
            x += s[12 + c] * (applied_rigid[c, i] + AQ[c, i])
        y[i] = x
    if pairs:
        for x in range(3):
            M[x] = y[3 + x]
        _axial_into(NP[0], -1.0, M)
        _rate_into(NP[1], w, -2.0, M)
        _inertia_into(NP[2], w, s[3:6], M)
        for x in range(3):
            y[3 + x] = M[x]
    for i in range(3):
        F[i] = Cp[i, 0] * y[0] + Cp[i, 1] * y[1] + Cp[i, 2] * y[2]
        M[i] = Cp[i, 0] * y[3] + Cp[i, 1] * y[4] + Cp[i, 2] * y[5]
    _cross_into(op, F, t1)
    return axis[0] * (M[0] + t1[0]) + axis[1] * (M[1] + t1[1]) + axis[2] * (M[2] + t1[2])


@kernel
def _products_workspace(L):
    return (np.empty((12, 6)), np.empty((3, 6)), np.empty(6), np.empty((L, 6)),
            np.zeros((3, 3, 3)))


@kernel
def _same_state(r, Q, Qd, Qdd, q, qd, qdd):
    """Whether row r's panel state is row r - 1's, which q, qd, qdd hold (then set to row
    r's): (the same q; the same q and q'; the same q, q' and q'')."""
    sq, sv, sa = r > 0, r > 0, r > 0
    for i in range(q.shape[0]):
        sq = sq and Q[r, i] == q[i]
        sv = sv and Qd[r, i] == qd[i]
        sa = sa and Qdd[r, i] == qdd[i]
        q[i], qd[i], qdd[i] = Q[r, i], Qd[r, i], Qdd[r, i]
    return sq, sq and sv, sq and sv and sa


@kernel
def _pair_gradients(P, w, al, q, qd, q_acc, alpha_R, gq, gqd, gqdd, mass_only):
    """The mode-pair moment's gradients (:func:`_axis_moment`'s pair terms, linear in each
    N(x, y) = sum_ij x_i y_j P_ij) added to rows 3..5 of gq, gqd, gqdd (6, m), or of gqdd
    alone (``mass_only``); with P_ji = P_ij^T, N(e_j, y) = (sum_i y_i P_ij)^T."""
    m = q.shape[0]
    Uq, Ua, Ud = np.empty((m, 3, 3)), np.empty((m, 3, 3)), np.empty((m, 3, 3))
    _pair_products(P, q, Uq)
    if not mass_only:
        _pair_products(P, q_acc, Ua)
        _pair_products(P, qd, Ud)
    B, D, G = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    dM = np.empty(3)
    for j in range(m):
        A = Uq[j]                                    # N(q, e_j)
        dM[:] = 0.0                                  # d/dq_acc_j (= d/dq''_j)
        _axial_into(A, -1.0, dM)
        for x in range(3):
            gqdd[3 + x, j] += dM[x]
        if mass_only:
            continue
        for x in range(3):
            gqd[3 + x, j] += alpha_R * dM[x]
            for y in range(3):
                B[x, y] = Ua[j, y, x]                # N(e_j, q_acc)
                D[x, y] = Ud[j, y, x]                # N(e_j, q')
                G[x, y] = Uq[j, x, y] + Uq[j, y, x]  # d N(q, q)
        dM[:] = 0.0                                  # d/dq'_j directly
        _rate_into(A, w, -2.0, dM)
        for x in range(3):
            gqd[3 + x, j] += dM[x]
        dM[:] = 0.0                                  # d/dq_j
        _axial_into(B, -1.0, dM)
        _rate_into(D, w, -2.0, dM)
        _inertia_into(G, w, al, dM)
        for x in range(3):
            gq[3 + x, j] += dM[x]


@kernel
def clamp_gradients(s, w, q, qd, qdd, load_rigid, load_qddot, load_q, load_qdot,
                    applied_rigid, applied_q, alpha_R, P, gq, gqd, gqdd, mass_only):
    """d y / d (q, q', q'') (6, n) each of a panel's clamp load y (:func:`_axis_moment`
    before its transport; the compiled writing of ``loads.clamp_load_gradients`` with
    ``pair_inertia.clamp_moment_gradients``) at one row of motion (w, s); d y / d q''
    alone where ``mass_only`` (R_a's row: an output's consistent acceleration)."""
    n, L = q.shape[0], s.shape[0] - 12
    for i in range(6):
        for j in range(n):
            gqdd[i, j] = load_qddot[i, j]
            if mass_only:
                continue
            x, y = 0.0, 0.0
            for c in range(12):
                x += s[c] * load_q[c, i, j]
            for c in range(L):
                x += s[12 + c] * applied_q[c, i, j]
            for k in range(3):
                y += w[k] * load_qdot[k, i, j]
            gq[i, j], gqd[i, j] = x, y + alpha_R * load_qddot[i, j]
    if P.shape[0] > 0:
        acc = np.empty(n)
        for i in range(n):
            acc[i] = qdd[i] + alpha_R * qd[i]
        _pair_gradients(P, w, s[3:6], q, qd, acc, alpha_R, gq, gqd, gqdd, mass_only)


@kernel
def _modal_rows(omega, alpha, acc, f, Cp, op, Q, Qd, Qdd, k0, ks, cs, qs, load_rigid,
                load_qddot, load_q, load_qdot, applied_rigid, applied_q, alpha_R, P, axis, res,
                moment_axis, W, S, C0, K0):
    """A modal panel (``linear``, ``kg``): its omega W (rows, 3) and scalars S (rows,
    12 + L), its residual q'' + C q' + K q - Q (rows, n) with K, C, Q from its stacks
    (``modal_system.ReducedSystem.stacks``: coefficients [alpha, s | omega, 1 | s], by the
    error-controlled loop's ``adaptive.assemble``), the axis moment of its clamp load about
    H's origin (rows,), and C, K of the first row."""
    rows, n = Q.shape
    nk, nq = ks.shape[0], qs.shape[0]
    K, C, Qv = np.empty((n, n)), np.empty((n, n)), np.empty(n)
    w, mo = np.empty(nk + 4 + nq), np.empty(9 + f.shape[0])
    q, qd, qdd, X = np.empty(n), np.empty(n), np.empty(n), _products_workspace(S.shape[1] - 12)
    for r in range(rows):
        _panel_motion(omega[r], alpha[r], acc[r], Cp, op, f, W[r], S[r], mo)
        for j in range(3):                      # kc: MotionScalars.stiffness_coefficients
            w[j] = S[r, 3 + j]
            w[nk + j] = W[r, j]                 # cc: omega, then the damping's 1
        for j in range(nq):
            w[3 + j] = S[r, j]
            w[nk + 4 + j] = S[r, j]             # qc: the scalars
        w[nk + 3] = 1.0
        assemble(w, k0, ks, cs, qs, K, C, Qv)
        for i in range(n):
            x = Qdd[r, i] - Qv[i]
            for j in range(n):
                x += C[i, j] * Qd[r, j] + K[i, j] * Q[r, j]
            res[r, i] = x
        if r == 0 and C0.shape[0] > 0:
            C0[:, :] = C
            K0[:, :] = K
        if not _same_state(r, Q, Qd, Qdd, q, qd, qdd)[2]:
            _load_products(q, qd, qdd, load_qddot, load_q, load_qdot, applied_q, alpha_R, P, X)
        moment_axis[r] = _axis_moment(S[r], W[r], load_rigid, applied_rigid, X, P.shape[0] > 0,
                                      Cp, op, axis)


@kernel
def _nl_rows(omega, alpha, acc, f, Cp, op, Q, Qd, Qdd, K, G, Sk, Wk, Qc, D, Bp, Cpk, pi, pj,
             beta, load_rigid, load_qddot, load_q, load_qdot, applied_rigid, applied_q,
             alpha_R, P, axis, res, moment_axis, W, S, C0, K0):
    """An nl panel: as :func:`_modal_rows` with ``nl.NonlinearPanel.balance``'s equations,
    q'' + (C + beta K_t) q' + K_l q + B(q, q) + C(q, q, q) - Q (the compiled loop's
    ``cubic.linear_operators`` applied by ``cubic.linear_forces``, and
    ``cubic.internal_force``), dE/dq' = C + beta K_t, dE/dq = K_l + K_t (where C0 is not
    empty), and the clamp moment's pair terms. Rows that differ in the hinge's state alone
    (a Jacobian's difference rows) share the force and the operators' products."""
    rows, m = Q.shape
    Cg, Kl, Kt, Bd, Td = (np.empty((m, m)), np.empty((m, m)), np.empty((m, m)),
                          np.empty((m, m)), np.empty((m, m)))
    Qv, fint, wp, lin, ktv = np.empty(m), np.empty(m), np.empty(pi.shape[0]), np.empty(m), \
        np.zeros(m)
    mo, q, qd, qdd = np.empty(9 + f.shape[0]), np.empty(m), np.empty(m), np.empty(m)
    Xq, Xv, X = np.empty((10, m)), np.empty((3 + D.shape[0], m)), \
        _products_workspace(S.shape[1] - 12)
    for r in range(rows):
        _panel_motion(omega[r], alpha[r], acc[r], Cp, op, f, W[r], S[r], mo)
        same_q, same_v, same = _same_state(r, Q, Qd, Qdd, q, qd, qdd)
        if not same_q:
            internal_force(Bp, Cpk, pi, pj, q, wp, Bd, Td, fint, Kt)
        if not same_v:
            linear_products(K, G, Sk, Wk, D, q, qd, Xq, Xv)
            if beta != 0.0:
                matvec_into(Kt, qd, ktv)
        linear_forces(S[r], W[r], Qc, Xq, Xv, lin)
        for i in range(m):
            res[r, i] = Qdd[r, i] + fint[i] + lin[i] + beta * ktv[i]
        if r == 0 and C0.shape[0] > 0:
            linear_operators(mo, K, G, Sk, Wk, Qc, D, Cg, Kl, Qv)
            for i in range(m):
                for j in range(m):
                    C0[i, j] = Cg[i, j] + beta * Kt[i, j]
                    K0[i, j] = Kl[i, j] + Kt[i, j]
        if not same:
            _load_products(q, qd, qdd, load_qddot, load_q, load_qdot, applied_q, alpha_R, P, X)
        moment_axis[r] = _axis_moment(S[r], W[r], load_rigid, applied_rigid, X, P.shape[0] > 0,
                                      Cp, op, axis)


_NONE = np.zeros(0)


def _own(a) -> np.ndarray:
    """A C-contiguous, writable copy of an array (its dtype kept; floats otherwise):
    numba compiles read-only and strided arrays as other types."""
    a = np.asarray(a)
    return np.array(a, dtype=a.dtype if a.dtype.kind in "fi" else float, order="C")


# a system's ``kernel`` -> its row kernel, by name (``jit.python_fallback`` may replace
# the module's kernels by their Python functions)
_ROWS = {"modal": "_modal_rows", "nl": "_nl_rows"}


class _Panel:
    """One panel's packed operators (its equations and clamp loads), place on H and row
    kernel."""

    def __init__(self, system, panel):
        red, n = system.red, system.n
        L = len(red.applied_names)
        self.n, self.panel, self.names = n, panel, red.applied_names
        self.rows = globals()[_ROWS[system.kernel]]
        self.equations = tuple(_own(a) if isinstance(a, np.ndarray) else a
                               for a in system.kernel_operators())
        applied = (lambda a, shape: _own(a if a is not None and L else np.zeros(shape)))
        self.loads = (_own(red.load_rigid), _own(red.load_qddot), _own(red.load_q),
                      _own(red.load_qdot), applied(red.applied_rigid, (0, 6)),
                      applied(red.applied_q, (0, 6, n)), float(panel.damping.alpha))
        P = red.pair_inertia
        self.P = _own(P if P is not None else np.zeros((0, 0, 3, 3)))
        self.Cp, self.op = _own(panel.rotation), _own(panel.origin)


class HingeSystem(CoupledSystem):
    """:class:`CoupledSystem` of a hinge frame whose panels are its own, by the kernels
    (module docstring): the same residual, Jacobians and Newton steps."""

    def __init__(self, scene, group, systems: dict):
        frame = scene.frames[group.frame]
        self._frame = frame
        self._axis = _own(frame.hinge.axis)
        self._N = cross_matrix(self._axis)          # Rot(n, theta) = I + sin N + (1 - cos) N^2
        self._NN = self._N @ self._N
        self._C0 = _own(frame.rotation)
        self._panels = {p: _Panel(systems[p], scene.panels[p]) for p in group.panels}
        self._at = {}            # t -> the parent's motion and applied functions at t
        self._ground = (np.zeros(3), np.zeros(3), -_own(scene.gravity))
        self._origin = _own(frame.origin)
        rigid = frame.is_rigid_body   # (a dynamic frame always is; zero loads otherwise)
        self._mass = float(frame.mass) if rigid else 0.0
        self._center = _own(frame.center)
        self._inertia = _own(frame.inertia if rigid else np.zeros((3, 3)))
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
            motion = tuple(_own(x[0]) for x in (m.omega, m.alpha, m.acc_origin))
        applied = {name: (_own(unit_functions(pp.panel, pp.names, times)[0])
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
        R, torque, moment = np.empty((rows, self.size)), np.empty(rows), np.empty(rows)
        # every array the kernels see is contiguous and writable: one compiled signature
        # each (``prepare``), whatever the rows
        _hinge_rows(_own(D[:, xi]), _own(V[:, xi]), _own(A[:, xi]), self._C0, self._N,
                    self._NN, self._axis, w_p, al_p, a_p, self._origin, self._mass,
                    self._center, self._inertia, omega, alpha, acc, torque)
        first, parts = {}, {}
        for name, sl in self.slices.items():
            pp = self._panels[name]
            W, S = np.empty((rows, 3)), np.empty((rows, 12 + len(pp.names)))
            C0, K0, res = np.empty((pp.n, pp.n)), np.empty((pp.n, pp.n)), np.empty((rows, pp.n))
            pp.rows(omega, alpha, acc, applied[name], pp.Cp, pp.op, _own(D[:, sl]),
                    _own(V[:, sl]), _own(A[:, sl]), *pp.equations, *pp.loads, pp.P,
                    self._axis, res, moment, W, S, C0, K0)
            R[:, sl] = res
            torque -= moment
            first[name], parts[name] = (W[:1], S[:1]), [C0, K0]
        R[:, xi] = torque
        return R, first, None, parts

    def _weights(self, kin, name: str) -> np.ndarray:
        return self._W[name]


def compiled_case(scene, group, systems: dict) -> bool:
    """True where :class:`HingeSystem` applies: numba present, a torque-driven hinge without
    frames below it, every panel of the group clamped to it, every system one with a row
    kernel (its ``kernel``: ``modal_system.ReducedSystem``, ``nl.NonlinearPanel``)."""
    frame = scene.frames[group.frame]
    return (compiled() and not frame.is_free and frame.hinge is not None
            and not any(f.parent == group.frame for f in scene.frames.values())
            and all(scene.panels[p].frame == group.frame for p in group.panels)
            and all(getattr(systems[p], "kernel", None) in _ROWS for p in group.panels))


def hinge_system(scene, group, systems: dict) -> CoupledSystem:
    """The group's coupled system: :class:`HingeSystem` where it applies, else the general
    :class:`CoupledSystem`."""
    cls = HingeSystem if compiled_case(scene, group, systems) else CoupledSystem
    return cls(scene, group, systems)


def compiled() -> bool:
    """Whether the kernels are numba's (not replaced by their Python functions after a
    broken numba, ``jit.python_fallback``, nor absent): else the general path is faster."""
    return JIT is not None and not _BROKEN and hasattr(_hinge_rows, "signatures")


_BROKEN = False


def prepare() -> None:
    """Load (or compile, once per machine: numba caches them) the kernels outside the timed
    online stage, with the argument types of :meth:`HingeSystem._rows` (contiguous,
    writable arrays); a numba that fails leaves the general path (``compiled``)."""
    global _BROKEN
    if not compiled():
        return
    n, z3, e3 = 2, np.zeros(3), np.eye(3)
    omega, alpha, acc = np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, 3))
    m = np.zeros((n, n))
    loads = (np.zeros((12, 6)), np.zeros((6, n)), np.zeros((12, 6, n)), np.zeros((3, 6, n)),
             np.zeros((0, 6)), np.zeros((0, 6, n)), 0.0, np.zeros((0, 0, 3, 3)), z3)
    out = (np.zeros((2, n)), np.zeros(2), np.zeros((2, 3)), np.zeros((2, 12)), np.zeros((n, n)),
           np.zeros((n, n)))
    head = (omega, alpha, acc, _NONE, e3, z3, np.zeros((2, n)), np.zeros((2, n)),
            np.zeros((2, n)))
    pi, pj = (x.astype(np.int64) for x in np.triu_indices(n))
    try:
        _hinge_rows(np.zeros(2), np.zeros(2), np.zeros(2), e3, e3, e3, z3, z3, z3, z3, z3, 1.0,
                    z3, e3, omega, alpha, acc, np.zeros(2))
        _modal_rows(*head, m, np.zeros((15, n, n)), np.zeros((4, n, n)), np.zeros((12, n)),
                    *loads, *out)
        _nl_rows(*head, m, np.zeros((3, n, n)), np.zeros((3, n, n)), np.zeros((6, n, n)),
                 np.zeros((12, n)), np.zeros((1, n, n)), np.zeros((3, n)), np.zeros((3, 3)),
                 pi, pj, 0.0, *loads, *out)
    except Exception:                          # a broken numba: the general path
        _BROKEN = True
