"""The coupled system of a torque-driven hinge on ground carrying its own panels (the slew
demo, the driven hub of the spin-up beam) as one compiled call per evaluation:
:class:`GroundHinge` is :class:`~flexdyn.models.coupled_hinge.HingeSystem` whose residual,
Jacobians (R_a, R_v, R_d) and mass Jacobian are each one numba call (:func:`evaluate`)
instead of a dozen, stepped by the one generalized-alpha Newton of
``timestep.coupled`` like every coupled system.

In the call: the residual is the kernels' (``coupled_hinge._hinge_rows``, ``_modal_rows``,
``_nl_rows``); the Jacobian's hinge columns are the same differences as
``CoupledSystem.jacobians``'s, its panel blocks and the hinge row's panel columns exact
(:func:`clamp_gradients`: the compiled writing of ``loads.clamp_load_gradients`` with
``pair_inertia.clamp_moment_gradients``, held equal to them by ``tests/test_hinge_loop.py``);
the applied torque tau(t, theta, theta_dot) with its exact partials and the panels'
applied-load functions of t are their expressions' programs (``input.expr_program``),
evaluated by :func:`program_value` (the jets' rules of ``input.jets`` in dual numbers, to
first order). What the Python path spent per evaluation (packing a dozen arrays per panel,
the torque's expression tree, the clamp-load gradients in numpy) is gone; a kg step of the
slew demo costs about 0.25 ms, most of it the Newton loop's Python.

It applies where the hinge's parent is ground (its motion constant: gravity alone); a hinge
on a moving parent takes :class:`HingeSystem`.
"""

from __future__ import annotations

import math

import numpy as np

from flexdyn.input import expr_program as ep
from flexdyn.input.expr import parse
from flexdyn.input.scene import GROUND
from flexdyn.models import coupled_hinge as ch
from flexdyn.timestep.coupled import StepFailure
from flexdyn.timestep.jit import float_kernel, kernel

_own = ch._own


# --- expression programs ---------------------------------------------------------------


@float_kernel
def _times(a, b):
    """a b with an exact zero winning (``jets.times``: a zero derivative is structural)."""
    return 0.0 if a == 0.0 or b == 0.0 else a * b


@float_kernel
def _chain(S, k, f, f1):
    """The top of the stack becomes F(g): value f, derivatives F'(g) g' (f1 = F'(g))."""
    S[k, 0], S[k, 1], S[k, 2] = f, _times(f1, S[k, 1]), _times(f1, S[k, 2])


@float_kernel
def _unary(op, S, k):
    x = S[k, 0]
    if op == ep.NEG:
        S[k, 0], S[k, 1], S[k, 2] = -x, -S[k, 1], -S[k, 2]
    elif op == ep.SIN:
        _chain(S, k, math.sin(x), math.cos(x))
    elif op == ep.COS:
        _chain(S, k, math.cos(x), -math.sin(x))
    elif op == ep.TAN:
        v = math.tan(x)
        _chain(S, k, v, 1.0 + v * v)
    elif op == ep.EXP:
        v = math.exp(x)
        _chain(S, k, v, v)
    elif op == ep.LOG:
        _chain(S, k, math.log(x) if x > 0 else (-math.inf if x == 0 else math.nan), 1.0 / x)
    elif op == ep.SQRT:
        r = math.sqrt(x) if x >= 0 else math.nan
        _chain(S, k, r, 0.5 / r if r != 0 else math.inf)
    else:                                        # ABS
        s = -1.0 if x < 0 else 1.0
        S[k, 0], S[k, 1], S[k, 2] = s * x, s * S[k, 1], s * S[k, 2]


@float_kernel
def _binary(op, S, k):
    """S[k] = S[k] op S[k + 1]."""
    a, da1, da2, b, db1, db2 = S[k, 0], S[k, 1], S[k, 2], S[k + 1, 0], S[k + 1, 1], S[k + 1, 2]
    if op == ep.ADD:
        S[k, 0], S[k, 1], S[k, 2] = a + b, da1 + db1, da2 + db2
    elif op == ep.SUB:
        S[k, 0], S[k, 1], S[k, 2] = a - b, da1 - db1, da2 - db2
    elif op == ep.MUL:
        S[k, 0] = a * b
        S[k, 1], S[k, 2] = _times(da1, b) + _times(a, db1), _times(da2, b) + _times(a, db2)
    elif op == ep.DIV:                            # a * (1 / b)
        r = 1.0 / b
        i1, i2 = _times(-r * r, db1), _times(-r * r, db2)
        S[k, 0], S[k, 1], S[k, 2] = a * r, _times(da1, r) + _times(a, i1), \
            _times(da2, r) + _times(a, i2)
    elif op == ep.POW:                            # exp(b log a)
        la = math.log(a) if a > 0 else (-math.inf if a == 0 else math.nan)
        g1 = _times(db1, la) + _times(b, _times(1.0 / a, da1))
        g2 = _times(db2, la) + _times(b, _times(1.0 / a, da2))
        v = math.exp(b * la)
        S[k, 0], S[k, 1], S[k, 2] = v, _times(v, g1), _times(v, g2)
    elif op == ep.MIN or op == ep.MAX:
        keep = a <= b if op == ep.MIN else a >= b
        if not keep:
            S[k, 0], S[k, 1], S[k, 2] = b, db1, db2
    else:                                        # COMPARE is dispatched with its argument
        S[k, 0], S[k, 1], S[k, 2] = math.nan, 0.0, 0.0


@float_kernel
def _compare(which, a, b):
    if which == 0:
        return a < b
    if which == 1:
        return a <= b
    if which == 2:
        return a > b
    if which == 3:
        return a >= b
    if which == 4:
        return a == b
    return a != b


@float_kernel
def program_value(code, start, stop, numbers, t, th, thd, S, out):
    """out = (f, df/dtheta, df/dtheta_dot) of the program code[start:stop] (``expr_program``)
    at (t, theta, theta_dot); S a (depth, 3) stack."""
    k = -1
    for c in range(start, stop, 2):
        op, arg = code[c], code[c + 1]
        if op <= ep.THETA_DOT:
            k += 1
            S[k, 0], S[k, 1], S[k, 2] = numbers[arg], 0.0, 0.0
            if op == ep.TIME:
                S[k, 0] = t
            elif op == ep.THETA:
                S[k, 0], S[k, 1] = th, 1.0
            elif op == ep.THETA_DOT:
                S[k, 0], S[k, 2] = thd, 1.0
        elif op == ep.POWC:
            x, e = S[k, 0], numbers[arg]
            _chain(S, k, x ** e, e * x ** (e - 1.0) if e != 0.0 else 0.0)
        elif op >= ep.NEG and op <= ep.ABS:
            _unary(op, S, k)
        elif op == ep.COMPARE:
            k -= 1
            S[k, 0] = 1.0 if _compare(arg, S[k, 0], S[k + 1, 0]) else 0.0
            S[k, 1], S[k, 2] = 0.0, 0.0
        elif op == ep.WHERE:
            k -= 2
            j = k + 1 if S[k, 0] != 0 else k + 2
            S[k, 0], S[k, 1], S[k, 2] = S[j, 0], S[j, 1], S[j, 2]
        else:
            k -= 1
            _binary(op, S, k)
    out[0], out[1], out[2] = S[0, 0], S[0, 1], S[0, 2]


def programs(expressions) -> tuple:
    """(code, numbers, starts) of expressions in one array each: expression i is
    code[starts[i]:starts[i + 1]], its constants' indices into the shared numbers."""
    code, numbers, starts = [], [], [0]
    for e in expressions:
        c, n = ep.program(e)
        c = c.copy()
        constants = np.isin(c[::2], (ep.CONST, ep.POWC))
        c[1::2][constants] += len(numbers)
        code.extend(c.tolist())
        numbers.extend(n.tolist())
        starts.append(len(code))
    depth = max([ep.depth(ep.program(e)[0]) for e in expressions] + [1])
    return (np.array(code, dtype=np.int64), np.array(numbers + [0.0]),
            np.array(starts, dtype=np.int64), depth)


# --- the residual and its Jacobian ----------------------------------------------------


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
    ch._cross_into(w, Jw, t1)
    for x in range(3):
        out[x] -= tr * al[x] - (X[x, 0] * al[0] + X[x, 1] * al[1] + X[x, 2] * al[2]) + t1[x]


@kernel
def _pair_gradients(P, w, al, q, qd, q_acc, alpha_R, gq, gqd, gqdd):
    """The mode-pair moment's gradients (``coupled_hinge._pair_moment``, linear in each
    N(x, y) = sum_ij x_i y_j P_ij) added to rows 3..5 of gq, gqd, gqdd (6, m)."""
    m = q.shape[0]
    A, B, D, G = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    dM = np.empty(3)
    for j in range(m):
        A[:, :], B[:, :], D[:, :], G[:, :] = 0.0, 0.0, 0.0, 0.0
        for i in range(m):
            for x in range(3):
                for y in range(3):
                    A[x, y] += q[i] * P[i, j, x, y]               # N(q, e_j)
                    B[x, y] += q_acc[i] * P[j, i, x, y]           # N(e_j, q_acc)
                    D[x, y] += qd[i] * P[j, i, x, y]              # N(e_j, q')
                    G[x, y] += q[i] * (P[j, i, x, y] + P[i, j, x, y])   # d N(q, q)
        dM[:] = 0.0                                  # d/dq_acc_j (= d/dq''_j)
        _axial_into(A, -1.0, dM)
        for x in range(3):
            gqdd[3 + x, j] += dM[x]
            gqd[3 + x, j] += alpha_R * dM[x]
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
                    applied_rigid, applied_q, alpha_R, P, gq, gqd, gqdd):
    """d y / d (q, q', q'') (6, n) each of a panel's clamp load y (``coupled_hinge._axis_moment``
    before its transport; ``loads.clamp_load_gradients``) at one row of motion (w, s)."""
    n, L = q.shape[0], s.shape[0] - 12
    for i in range(6):
        for j in range(n):
            x, y = 0.0, 0.0
            for c in range(12):
                x += s[c] * load_q[c, i, j]
            for c in range(L):
                x += s[12 + c] * applied_q[c, i, j]
            for k in range(3):
                y += w[k] * load_qdot[k, i, j]
            gq[i, j], gqd[i, j] = x, y + alpha_R * load_qddot[i, j]
            gqdd[i, j] = load_qddot[i, j]
    if P.shape[0] > 0:
        acc = np.empty(n)
        for i in range(n):
            acc[i] = qdd[i] + alpha_R * qd[i]
        _pair_gradients(P, w, s[3:6], q, qd, acc, alpha_R, gq, gqd, gqdd)


# a hinge on ground in one float array (a tuple of a dozen arrays costs ~0.2 ms to pass):
# C0, N, NN (3 x 3 each), axis, omega_P, alpha_P, a_P, origin (3 each), mass, centre (3),
# inertia (3 x 3), then the index of theta


def pack_hinge(C0, N, NN, axis, w_p, al_p, a_p, origin, mass, center, inertia, x):
    return np.concatenate([np.ravel(np.asarray(z, dtype=float))
                           for z in (C0, N, NN, axis, w_p, al_p, a_p, origin, mass, center,
                                     inertia, x)])


@kernel
def _unpack(h):
    return (h[0:9].copy().reshape(3, 3), h[9:18].copy().reshape(3, 3),
            h[18:27].copy().reshape(3, 3), h[27:30].copy(), h[30:33].copy(), h[33:36].copy(),
            h[36:39].copy(), h[39:42].copy(), h[42], h[43:46].copy(),
            h[46:55].copy().reshape(3, 3), int(h[55]))


@kernel
def _evaluate(hinge, panels, t, D, V, A, R, J, want):
    """R (rows, N) of the states' rows without the applied torque (``HingeSystem._rows``);
    where ``want`` (1: R_a, R_v, R_d; 2: R_a alone) the first row's panel blocks and the
    hinge row's panel columns into J (3, N, N)."""
    C0, Nm, NN, axis, w_p, al_p, a_p, origin, mass, center, inertia, x = _unpack(hinge)
    rows = D.shape[0]
    omega, alpha, acc = np.empty((rows, 3)), np.empty((rows, 3)), np.empty((rows, 3))
    torque, moment = np.empty(rows), np.empty(rows)
    ch._hinge_rows(D[:, x].copy(), V[:, x].copy(), A[:, x].copy(), C0, Nm, NN, axis, w_p,
                   al_p, a_p, origin, mass, center, inertia, omega, alpha, acc, torque)
    for p in range(len(panels)):
        eq, loads, P, Cp, op, weight, lo, hi, code, numbers, starts, depth, kind = panels[p]
        n, L = hi - lo, starts.shape[0] - 1
        f, S3, v3 = np.empty(L), np.empty((depth, 3)), np.empty(3)
        for c in range(L):
            program_value(code, starts[c], starts[c + 1], numbers, t, 0.0, 0.0, S3, v3)
            f[c] = v3[0]
        W, S = np.empty((rows, 3)), np.empty((rows, 12 + L))
        Cb, Kb, res = np.empty((n, n)), np.empty((n, n)), np.empty((rows, n))
        Q, Qd, Qdd = D[:, lo:hi].copy(), V[:, lo:hi].copy(), A[:, lo:hi].copy()
        if kind == 0:
            ch._modal_rows(omega, alpha, acc, f, Cp, op, Q, Qd, Qdd, eq[0], eq[1], eq[2], eq[3],
                           *loads, P, axis, res, moment, W, S, Cb, Kb)
        else:
            ch._nl_rows(omega, alpha, acc, f, Cp, op, Q, Qd, Qdd, eq[4], eq[5], eq[6], eq[7],
                        eq[8], eq[9], eq[10], eq[11], eq[12], eq[13], eq[14], *loads, P, axis,
                        res, moment, W, S, Cb, Kb)
        R[:, lo:hi] = res
        for r in range(rows):
            torque[r] -= moment[r]
        if want > 0:
            _panel_columns(J, want, W[0], S[0], Q[0], Qd[0], Qdd[0], loads, P, weight, lo, hi,
                           x, Cb, Kb)
    R[:, x] = torque


@kernel
def _panel_columns(J, want, w, s, q, qd, qdd, loads, P, weight, lo, hi, x, Cb, Kb):
    """A panel's blocks of J = (R_a, R_v, R_d): I, dE/dq', dE/dq, and the hinge row's
    columns weight @ dy/d(q'', q', q) (``CoupledSystem.jacobians``)."""
    n = hi - lo
    g = np.empty((3, 6, n))
    load_rigid, load_qddot, load_q, load_qdot, applied_rigid, applied_q, alpha_R = loads
    clamp_gradients(s, w, q, qd, qdd, load_rigid, load_qddot, load_q, load_qdot,
                    applied_rigid, applied_q, alpha_R, P, g[2], g[1], g[0])
    for i in range(n):
        J[0, lo + i, lo + i] = 1.0
        for j in range(n):
            if want == 1:
                J[1, lo + i, lo + j], J[2, lo + i, lo + j] = Cb[i, j], Kb[i, j]
    for b in range(3 if want == 1 else 1):
        for j in range(n):
            y = 0.0
            for i in range(6):
                y += weight[i] * g[b, i, j]
            J[b, x, lo + j] = y


@float_kernel
def _torque(tq, t, th, thd, out):
    """out = (tau, dtau/dtheta, dtau/dtheta_dot); whether tau is finite."""
    code, numbers, depth = tq
    program_value(code, 0, code.shape[0], numbers, t, th, thd, np.empty((depth, 3)), out)
    return math.isfinite(out[0])


@kernel
def evaluate(mode, hinge, panels, tq, t, d, v, a, r, J, f3):
    """At one state: r = R(t, d, v, a) (``CoupledSystem.residual``) and where ``mode`` is 1
    J = (R_a, R_v, R_d) (``CoupledSystem.jacobians``: the hinge's columns by differences over
    1e-7 of theta, theta', theta'', at least 1e-7), where 2 R_a alone into J[0]
    (``CoupledSystem.mass_jacobian``: a difference of step 1); f3 = the torque and its
    partials. False where the torque is not finite."""
    N, x = d.shape[0], int(hinge[-1])
    count = 1 if mode == 0 else (4 if mode == 1 else 2)
    Z, steps = np.empty((3, count, N)), np.ones(3)
    for w in range(3):
        z = d if w == 0 else (v if w == 1 else a)
        for k in range(count):
            Z[w, k] = z
        if mode == 1:
            steps[w] = 1e-7 * max(1.0, abs(z[x]))
            Z[w, 1 + w, x] += steps[w]
    if mode == 2:
        Z[2, 1, x] += 1.0
    R = np.empty((count, N))
    J[:, :, :] = 0.0
    _evaluate(hinge, panels, t, Z[0], Z[1], Z[2], R, J, mode)
    for w in range(count - 1):
        k = 2 - w if mode == 1 else 0
        step = steps[w] if mode == 1 else 1.0
        for i in range(N):
            J[k, i, x] = (R[1 + w, i] - R[0, i]) / step
    ok = _torque(tq, t, d[x], v[x], f3)
    r[:] = R[0]
    r[x] -= f3[0]
    if mode == 1:
        J[2, x, x] -= f3[1]
        J[1, x, x] -= f3[2]
    return ok


# --- the Python side ------------------------------------------------------------------

class GroundHinge(ch.HingeSystem):
    """:class:`~flexdyn.models.coupled_hinge.HingeSystem` of a hinge on ground whose residual
    and Jacobians are each one compiled call (:func:`evaluate`; module docstring)."""

    _hinge = None    # set after HingeSystem's construction, which runs its own Jacobian

    def __init__(self, scene, group, systems: dict):
        super().__init__(scene, group, systems)
        from numba.typed import List

        self._hinge = pack_hinge(self._C0, self._N, self._NN, self._axis, *self._ground,
                                 self._origin, self._mass, self._center, self._inertia,
                                 self.x.start)
        self._list = List()
        for name, sl in self.slices.items():
            self._list.append(_pack(self._panels[name], systems[name].kernel,
                                    self._W[name][0], sl))
        code, numbers, _, depth = programs([scene.frames[group.frame].hinge.torque])
        self._torque = (code, numbers, depth)
        self._kept = None       # the last Jacobian's state and residual (Newton asks next)

    def _call(self, mode: int, t, d, v, a) -> tuple:
        if self._hinge is None:
            return (super().residual(t, d, v, a),
                    np.array(super().jacobians(t, d, v, a)) if mode else None)
        n = self.size
        r, J, f3 = np.empty(n), np.empty((3, n, n) if mode else (3, 0, 0)), np.empty(3)
        state = tuple(np.ascontiguousarray(z, dtype=float) for z in (d, v, a))
        if not evaluate(mode, self._hinge, self._list, self._torque, float(t), *state, r, J,
                        f3):
            self.applied(t, d, v)            # raises the torque's StepFailure
            raise StepFailure(t, f"the torque of hinge {self.frame} is not finite")
        return r, J

    def residual(self, t, d, v, a) -> np.ndarray:
        kept = self._kept
        if kept is not None and kept[0] == (t, d.tobytes(), v.tobytes(), a.tobytes()):
            return kept[1].copy()
        return self._call(0, t, d, v, a)[0]

    def jacobians(self, t, d, v, a) -> tuple:
        r, J = self._call(1, t, d, v, a)
        self._kept = ((t, d.tobytes(), v.tobytes(), a.tobytes()), r)
        return J[0], J[1], J[2]

    def mass_jacobian(self, t, d, v, a) -> np.ndarray:
        return self._call(2, t, d, v, a)[1][0]


# the equations of the kinds not a panel's, in the loop's one panel tuple type: the modal
# stacks (k0, k, c, q), then nl's operators (``nl.NonlinearPanel.kernel_operators``)
_NO_MODAL = (np.zeros((0, 0)), np.zeros((0, 0, 0)), np.zeros((0, 0, 0)), np.zeros((0, 0)))
_NO_NL = (np.zeros((0, 0)), *(np.zeros((0, 0, 0)),) * 3, np.zeros((0, 0)), np.zeros((0, 0, 0)),
          np.zeros((0, 0)), np.zeros((0, 0)), np.zeros(0, dtype=np.int64),
          np.zeros(0, dtype=np.int64), 0.0)


def _pack(pp, kind: str, weight, sl) -> tuple:
    """A panel's tuple for the loop: its equations (those of its kind, 0 modal, 1 nl),
    clamp-load operators, pair inertia, place on H, hinge-row weight, coordinates' slice,
    applied-load programs and kind."""
    from flexdyn.input.attached import unit_expressions

    code, numbers, starts, depth = programs(unit_expressions(pp.panel, pp.names))
    modal = kind == "modal"
    eq = (*pp.equations, *_NO_NL) if modal else (*_NO_MODAL, *pp.equations)
    return (eq, pp.loads, pp.P, pp.Cp, pp.op, _own(weight), int(sl.start), int(sl.stop), code,
            numbers, starts, int(depth), 0 if modal else 1)


def ground_case(scene, group, systems: dict) -> bool:
    """Where :class:`GroundHinge` applies: ``coupled_hinge.compiled_case`` on a hinge whose
    parent is ground."""
    return (ch.compiled_case(scene, group, systems)
            and scene.frames[group.frame].parent == GROUND)


def hinge_system(scene, group, systems: dict):
    """The group's coupled system: :class:`GroundHinge` where it applies, else
    ``coupled_hinge.hinge_system``'s."""
    if ground_case(scene, group, systems):
        return GroundHinge(scene, group, systems)
    return ch.hinge_system(scene, group, systems)


def prepare() -> None:
    """``coupled_hinge.prepare``, and :func:`evaluate` loaded (compiled once per machine, ~20
    s; numba caches it) with the panels' list type, outside the timed online stage."""
    from numba.typed import List

    ch.prepare()
    if not ch.compiled():
        return
    n, z3, e3 = 2, np.zeros(3), np.eye(3)
    m = np.zeros((n, n))
    loads = (np.zeros((12, 6)), np.zeros((6, n)), np.zeros((12, 6, n)), np.zeros((3, 6, n)),
             np.zeros((0, 6)), np.zeros((0, 6, n)), 0.0)
    modal = (m, np.zeros((15, n, n)), np.zeros((4, n, n)), np.zeros((12, n)))
    code, numbers, starts, depth = programs([])
    panels = List()
    panels.append(((*modal, *_NO_NL), loads, np.zeros((0, 0, 3, 3)), e3, z3, np.zeros(6), 0, n,
                   code, numbers, starts, depth, 0))
    hinge = pack_hinge(e3, e3, e3, z3, z3, z3, z3, z3, 1.0, z3, e3, n)
    code, numbers, _, depth = programs([parse("0", "prepare")])
    N = n + 1
    try:
        for mode in (0, 1, 2):
            evaluate(mode, hinge, panels, (code, numbers, depth), 0.0, np.zeros(N),
                     np.zeros(N), np.zeros(N), np.empty(N),
                     np.empty((3, N, N) if mode else (3, 0, 0)), np.empty(3))
    except Exception:                          # a broken numba: the general path
        ch._BROKEN = True
