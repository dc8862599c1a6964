"""A torque-driven hinge on ground carrying its own panels (the slew demo, the driven hub of
the spin-up beam), compiled whole: :class:`GroundHinge` is
:class:`~flexdyn.models.coupled_hinge.HingeSystem` whose residual, Jacobians and mass
Jacobian are each one numba call (:func:`evaluate`), and whose run is one more
(:func:`run`, ``GroundHinge.integrate``).

- :func:`evaluate`: the residual by the kernels (``coupled_hinge._hinge_rows``,
  ``_modal_rows``, ``_nl_rows``); the Jacobian's hinge columns by the differences of
  ``CoupledSystem.jacobians``, its panel blocks and the hinge row's panel columns exact
  (``coupled_hinge.clamp_gradients``, the compiled writing of
  ``loads.clamp_load_gradients`` with ``pair_inertia.clamp_moment_gradients``); the applied
  torque tau(t, theta, theta_dot) with
  its exact partials and the panels' applied-load functions of t by their expressions'
  programs (``input.expr_program``, evaluated by ``expr_kernels.program_value``).
- :func:`run`: ``timestep.coupled.integrate_coupled`` and its ``Stepper`` compiled, the same
  algorithm step for step: generalized-alpha, modified Newton on the kept Jacobian with the
  one refresh rule (``timestep.reuse``, a kernel; and at a step's start after a step of
  ``REFRESH_START`` iterations), converged block by block (``timestep.coupled.
  increment_ratio``), the redo with a Jacobian at every iterate when it stalls, the one
  error control (``timestep.control``'s kernels) per block,
  Hermite outputs with their consistent accelerations. It is a second writing of that
  loop, for a case whose every evaluation is compiled: ``tests/test_hinge_loop.py`` holds
  its histories and step sequences equal to the Python loop's.

A kg step of the slew demo costs ~0.06 ms (0.36 ms in the Python loop); an nl step 0.3-0.4
ms, four to five evaluations of ~57 us, half of each the two wings' cubic forces (23
coordinates, ``cubic.internal_force``: ~13 us each). The kernels compile once per machine (about
two minutes, in the offline stage: :func:`prepare`; numba caches them). A hinge on a moving
parent takes :class:`HingeSystem` and the Python loop.
"""

from __future__ import annotations

import math

import numpy as np

from flexdyn.input.attached import unit_expressions
from flexdyn.input.expr import parse
from flexdyn.input.scene import GROUND
from flexdyn.kinematics.vectors import cross_matrix
from flexdyn.models import coupled_hinge as ch
from flexdyn.models.expr_kernels import program_value, programs
from flexdyn.timestep.control import (GROWTH, error_ratio, local_error, next_factor,
                                      retry_factor, tolerance)
from flexdyn.timestep.coupled import (ACCELERATIONS_NOT_FINITE, MAX_ITERATIONS, NOT_CONVERGED,
                                      NOT_FINITE, REFRESH_AFTER, REFRESH_RATIO, REFRESH_START,
                                      CoupledTrajectory, StepFailure, increment_ratio,
                                      output_times)
from flexdyn.timestep.grid import step_count
from flexdyn.timestep.hermite import hermite_into
from flexdyn.timestep.jit import float_kernel, kernel
from flexdyn.timestep.reuse import refresh_due

_own = ch._own


# --- the residual and its Jacobian ----------------------------------------------------


def pack_hinge(C0, N, NN, axis, w_p, al_p, a_p, origin, mass, center, inertia, x):
    """A hinge on ground in one float array (a tuple of a dozen arrays costs ~0.2 ms to pass
    to a kernel): C0, N, NN (3 x 3 each), axis, omega_P, alpha_P, a_P, origin (3 each),
    mass, centre (3), inertia (3 x 3), then the index of theta."""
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
        k = n if want == 1 else 0                 # C, K of the first row where wanted
        Cb, Kb, res = np.empty((k, k)), np.empty((k, k)), np.empty((rows, n))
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
    ch.clamp_gradients(s, w, q, qd, qdd, load_rigid, load_qddot, load_q, load_qdot,
                       applied_rigid, applied_q, alpha_R, P, g[2], g[1], g[0], want == 2)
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
    if mode == 1:
        J[:, :, :] = 0.0
    elif mode == 2:
        J[0, :, :] = 0.0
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


# --- the compiled run -------------------------------------------------------------------

# a failure's cause (fail[1]; fail[0] its time, fail[2] the hinge's angle there)
_TORQUE, _NOT_FINITE, _NOT_CONVERGED, _ACCELERATION = 1.0, 2.0, 3.0, 4.0
_OK, _STALLED, _FAILED = 0, 1, 2


@kernel
def _newton(hinge, panels, tq, coef, scale, t, h, d, v, a, every, kept, parts, J_inv, d1, v1,
            a1, fail):
    """One step's Newton from its predictor, ``timestep.coupled.Stepper._newton`` compiled:
    _OK, _STALLED (on a Jacobian of another iterate it stopped contracting or failed: the
    caller redoes the step with ``every``) or _FAILED (fail set); kept = [a Jacobian kept,
    the h of J_inv, Jacobians, iterations, the last step's iterations]."""
    am, af, beta, gamma = coef[0], coef[1], coef[2], coef[3]
    x, N = int(hinge[-1]), d.shape[0]
    dp = d + h * v + h * h * (0.5 - beta) * a
    vp = v + h * (1.0 - gamma) * a
    tm = t + (1.0 - af) * h
    a1[:] = a
    previous, on_jacobian, reused = 0.0, 0, False
    r, f3, none = np.empty(N), np.empty(3), np.empty((3, 0, 0))
    for _ in range(MAX_ITERATIONS):
        d1[:] = dp + h * h * beta * a1
        v1[:] = vp + h * gamma * a1
        dm, vm, amid = (1 - af) * d1 + af * d, (1 - af) * v1 + af * v, (1 - am) * a1 + am * a
        fresh = kept[0] == 0.0 or every
        # the mode an int64, not a literal: one compiled evaluate for all of its calls
        ok = evaluate(np.int64(1 if fresh else 0), hinge, panels, tq, tm, dm, vm, amid, r,
                      parts if fresh else none, f3)
        if fresh:
            kept[0], kept[2], previous, on_jacobian = 1.0, kept[2] + 1, 0.0, 0
        if not ok:
            fail[0], fail[1], fail[2] = tm, _TORQUE, dm[x]
            return _STALLED if reused and not every else _FAILED
        if fresh or kept[1] != h:
            M = (1 - am) * parts[0] + (1 - af) * (gamma * h * parts[1] + beta * h * h * parts[2])
            if not np.isfinite(M).all():          # (numba's inverse raises on them)
                fail[0], fail[1] = tm, _NOT_FINITE
                return _STALLED if reused and not every else _FAILED
            J_inv[:, :] = np.linalg.inv(M)
            kept[1] = h
        reused = reused or not fresh
        da = -(J_inv @ r)
        a1 += da
        kept[3] += 1
        on_jacobian += 1
        size = increment_ratio(da, d1, scale, x, beta * h * h)
        if not (math.isfinite(size) and np.isfinite(a1).all()):
            fail[0], fail[1] = tm, _NOT_FINITE
            return _STALLED if reused and not every else _FAILED
        if size <= 1.0:
            d1[:] = dp + h * h * beta * a1
            v1[:] = vp + h * gamma * a1
            return _OK
        if not every and previous > 0.0 and size > previous:
            return _STALLED
        if refresh_due(size, previous, 1.0, on_jacobian, REFRESH_RATIO, REFRESH_AFTER):
            kept[0] = 0.0
        previous = size
    fail[0], fail[1] = tm, _NOT_CONVERGED
    return _STALLED if reused and not every else _FAILED


@kernel
def _step_ratio(split, coef, h, a, a1, d1, peaks, rtol, atol, span):
    """``timestep.coupled.step_ratio`` of its two blocks: the panels' [0, split), the
    hinge's [split, N)."""
    ratio, N = 0.0, a.shape[0]
    for k in range(2):
        lo, hi = (0, split) if k == 0 else (split, N)
        da, dd = 0.0, 0.0
        for i in range(lo, hi):
            da += (a1[i] - a[i]) ** 2
            dd += d1[i] * d1[i]
        peaks[k] = max(peaks[k], math.sqrt(dd))
        tol = tolerance(rtol, atol[k], peaks[k], h, span)
        ratio = max(ratio, error_ratio(local_error(h, coef[2], math.sqrt(da)), tol))
    return ratio


@kernel
def run(hinge, panels, tq, coef, scale, t_end, h_grid, rtol, atol, d0, v0, out, stats, fail):
    """``timestep.coupled.integrate_coupled`` compiled (fixed steps where rtol = 0): the
    output rows into out = (t, d, v, a, a_step), their times given in out[0]; stats = [rows,
    steps, rejected, smallest, largest, iterations, Jacobians, retries]; fail = [time,
    cause, theta] (cause 0: none)."""
    times, N, x = out[0].copy(), d0.shape[0], int(hinge[-1])
    d, v, a, d1, v1, a1 = d0.copy(), v0.copy(), np.zeros(N), np.empty(N), np.empty(N), \
        np.empty(N)
    parts, J_inv, kept, peaks = np.zeros((3, N, N)), np.empty((N, N)), np.zeros(5), np.zeros(2)
    ends, work = (d, v, a, d1, v1, a1), (np.empty(N), np.zeros((3, N, N)), np.empty(3))
    fail[:], stats[:] = 0.0, 0.0
    stats[3] = math.inf
    k = _outputs(hinge, panels, tq, out, times, 0, 0.0, 1.0, ends, fail, True, work)
    a[:] = out[3][0]
    t, h, r_prev, ratio = 0.0, h_grid, 1.0, 0.0
    while fail[1] == 0.0 and k < times.shape[0]:
        if rtol > 0:
            h = min(h, t_end - t)
        start = kept[3]
        if kept[4] >= REFRESH_START:
            kept[0] = 0.0
        status = _newton(hinge, panels, tq, coef, scale, t, h, d, v, a, False, kept, parts,
                         J_inv, d1, v1, a1, fail)
        if status == _STALLED:
            stats[7] += 1
            kept[0], fail[:] = 0.0, 0.0
            status = _newton(hinge, panels, tq, coef, scale, t, h, d, v, a, True, kept, parts,
                             J_inv, d1, v1, a1, fail)
        kept[4] = kept[3] - start
        if status != _OK:
            break
        if rtol > 0:
            ratio = _step_ratio(x, coef, h, a, a1, d1, peaks, rtol, atol, t_end)
            if ratio > 1.0 and h > 1e-12 * t_end:
                stats[2] += 1
                h *= retry_factor(ratio)
                continue
        k = _outputs(hinge, panels, tq, out, times, k, t, h, ends, fail, False, work)
        if fail[1] != 0.0:
            break
        stats[1] += 1
        stats[3], stats[4] = min(stats[3], h), max(stats[4], h)
        t = stats[1] * h_grid if rtol == 0 else t + h
        d[:], v[:], a[:] = d1, v1, a1
        if rtol > 0:
            h *= next_factor(max(ratio, 1e-10), r_prev, GROWTH)
            r_prev = max(ratio, 1e-10)
    stats[0], stats[5], stats[6] = k, kept[3], kept[2]


@kernel
def _outputs(hinge, panels, tq, out, times, k, t, h, ends, fail, first, work):
    """The output rows in (t, t + h] (``first``: row 0, the state d, v) from the step's
    ends (Hermite), each with its consistent acceleration (``timestep.coupled._Outputs``);
    the next row's index (on a failure, fail set, the failed row's). work = (r, J, f3)."""
    T, D, V, A, A_step = out
    x = int(hinge[-1])
    r, J, f3 = work
    while k < times.shape[0] and (first or times[k] <= t + h * (1 + 1e-12)):
        if first:
            D[k], V[k], A_step[k] = ends[0], ends[1], 0.0
        else:
            hermite_into(min((times[k] - t) / h, 1.0), h, ends[0], ends[1], ends[2], ends[3],
                         ends[4], ends[5], D[k], V[k], A_step[k])
        T[k] = times[k]
        ok = evaluate(np.int64(2), hinge, panels, tq, times[k], D[k], V[k], A_step[k], r, J,
                      f3)
        finite = ok and np.isfinite(r).all() and np.isfinite(J[0]).all()
        if finite:                                # (numba's solve raises on non-finite)
            A[k] = A_step[k] - np.linalg.solve(J[0], r)
        if first:
            A_step[k] = A[k]
        if not (finite and np.isfinite(A[k]).all()):
            fail[0], fail[1], fail[2] = times[k], _ACCELERATION if ok else _TORQUE, D[k, x]
            return k
        k += 1
        if first:
            return k
    return k


# --- the Python side ------------------------------------------------------------------

_CAUSES = {_NOT_FINITE: NOT_FINITE, _NOT_CONVERGED: NOT_CONVERGED,
           _ACCELERATION: ACCELERATIONS_NOT_FINITE}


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
            pp = self._panels[name]
            self._list.append(_pack(pp.equations, systems[name].kernel, pp.loads, pp.P, pp.Cp,
                                    pp.op, self._W[name][0], sl,
                                    unit_expressions(pp.panel, pp.names)))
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
            raise StepFailure(t, self.carrier.not_finite(float(d[self.x.start])))
        return r, J

    def integrate(self, t_end: float, dt: float, d0, v0, *, rho_inf: float,
                  output_every: int, rtol: float | None = None,
                  atol: list | None = None) -> CoupledTrajectory:
        """``timestep.coupled.integrate_coupled``'s run, compiled (:func:`run`)."""
        from flexdyn.timestep.alpha import GeneralizedAlpha

        c = GeneralizedAlpha.from_rho_inf(rho_inf)
        n_steps = step_count(t_end, dt)
        times = output_times(n_steps, output_every, t_end / n_steps)
        rows, N = len(times), self.size
        out = (times.copy(), *(np.zeros((rows, N)) for _ in range(4)))
        stats, fail = np.zeros(8), np.zeros(3)
        run(self._hinge, self._list, self._torque, np.array([c.alpha_m, c.alpha_f, c.beta,
                                                               c.gamma]),
            _own(self.scale), float(t_end), float(t_end / n_steps), float(rtol or 0.0),
            np.array(atol or [0.0, 0.0], dtype=float), _own(d0), _own(v0), out, stats, fail)
        return self._trajectory(out, stats, fail, rtol)

    def _trajectory(self, out, stats, fail, rtol) -> CoupledTrajectory:
        """The run's :class:`CoupledTrajectory`: its rows, statistics and failure."""
        k = int(stats[0])
        t, d, v, a, a_step = (z[:k].copy() for z in out)
        failure = None
        if fail[1]:
            failure = StepFailure(float(fail[0]), _CAUSES.get(float(fail[1]))
                                  or self.carrier.not_finite(float(fail[2])))
        info = {"steps": int(stats[1]), "rejected_steps": int(stats[2]),
                "smallest_step": float(stats[3]), "largest_step": float(stats[4]),
                "tolerance": rtol, "newton_iterations": int(stats[5]),
                "jacobians": int(stats[6]), "newton_retries": int(stats[7])}
        records = [self.record(float(t[i]), d[i], v[i], a[i]) for i in range(k)]
        return CoupledTrajectory(t, d, v, a, records, failure is None, failure, info, a_step)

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


def _pack(equations, kind: str, loads, P, Cp, op, weight, sl, applied) -> tuple:
    """A panel's tuple for the loop, the one layout of its type: its equations (those of its
    kind, 0 modal, 1 nl), clamp-load operators, pair inertia, place on H, hinge-row weight,
    coordinates' slice, applied-load programs (of the expressions ``applied``) and kind."""
    code, numbers, starts, depth = programs(applied)
    modal = kind == "modal"
    eq = (*equations, *_NO_NL) if modal else (*_NO_MODAL, *equations)
    return (eq, loads, P, Cp, op, _own(weight), int(sl.start), int(sl.stop), code, numbers,
            starts, int(depth), 0 if modal else 1)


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
    """``coupled_hinge.prepare``, and :func:`evaluate` and :func:`run` loaded, with the
    panels' list type, outside the timed online stage (compiled once per machine, about two
    minutes: numba caches them)."""
    ch.prepare()
    if not ch.compiled():
        return
    from numba.typed import List

    n, z3, e3, axis = 2, np.zeros(3), np.eye(3), np.array([0.0, 0.0, 1.0])
    loads = (np.zeros((12, 6)), np.zeros((6, n)), np.zeros((12, 6, n)), np.zeros((3, 6, n)),
             np.zeros((0, 6)), np.zeros((0, 6, n)), 0.0)
    modal = (np.zeros((n, n)), np.zeros((15, n, n)), np.zeros((4, n, n)), np.zeros((12, n)))
    panels = List()
    panels.append(_pack(modal, "modal", loads, np.zeros((0, 0, 3, 3)), e3, z3, np.zeros(6),
                        slice(0, n), []))
    N = cross_matrix(axis)
    hinge = pack_hinge(e3, N, N @ N, axis, z3, z3, z3, z3, 1.0, z3, e3, n)
    code, numbers, _, depth = programs([parse("0", "prepare")])
    size, times = n + 1, np.array([0.0, 0.1])
    out = (times, *(np.zeros((2, size)) for _ in range(4)))
    try:
        for mode in (0, 1, 2):
            evaluate(mode, hinge, panels, (code, numbers, depth), 0.0, np.zeros(size),
                     np.zeros(size), np.zeros(size), np.empty(size),
                     np.empty((3, size, size) if mode else (3, 0, 0)), np.empty(3))
        run(hinge, panels, (code, numbers, depth), np.array([0.0, 0.5, 0.25, 0.5]),
            np.ones(size), 0.1, 0.1, 0.0, np.zeros(2), np.zeros(size), np.zeros(size), out,
            np.zeros(8), np.zeros(3))
    except Exception:                          # a broken numba: the general path
        ch._BROKEN = True
