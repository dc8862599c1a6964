"""The compiled error-controlled loop of a linear time-varying system given as stacks
(:class:`flexdyn.timestep.integrate.Stacks`): the steps of :mod:`.linear` with the operators
interpolated from a coefficient table (:mod:`.table`) at each step's time, the error
control of :mod:`.control` and the outputs of :mod:`.hermite`."""

from __future__ import annotations

import math

import numpy as np

from flexdyn.timestep.alpha import newmark_next
from flexdyn.timestep.control import (error_ratio, local_error, next_factor, retry_factor,
                                      tolerance, GROWTH)
from flexdyn.timestep.hermite import hermite_into
from flexdyn.timestep.jit import kernel
from flexdyn.timestep.linear import solve_step
from flexdyn.timestep.table import interpolate_row_into


@kernel
def assemble(w, k0, ks, cs, qs, K, C, Q):  # pragma: no cover - compiled by numba
    """K, C, Q at one time from the stacks and the interpolated coefficients w = [kc, cc, qc]."""
    n = k0.shape[0]
    nk, nc = ks.shape[0], cs.shape[0]
    for i in range(n):
        for j in range(n):
            acc = k0[i, j]
            for c in range(nk):
                acc += w[c] * ks[c, i, j]
            K[i, j] = acc
            acc = 0.0
            for c in range(nc):
                acc += w[nk + c] * cs[c, i, j]
            C[i, j] = acc
        acc = 0.0
        for c in range(qs.shape[0]):
            acc += w[nk + nc + c] * qs[c, i]
        Q[i] = acc


@kernel
def hermite_rows(Z, t, h, out_t, out_x, row, n):  # pragma: no cover - compiled by numba
    """Fill the output rows whose times lie in (t, t + h] from the step's end states (rows 0
    and 1 of Z, :mod:`.hermite`). Returns the next row to fill."""
    while row < out_t.shape[0] and out_t[row] <= t + h:
        hermite_into((out_t[row] - t) / h, h, Z[0, 1:1 + n], Z[0, 1 + n:1 + 2 * n],
                     Z[0, 1 + 2 * n:1 + 3 * n], Z[1, 1:1 + n], Z[1, 1 + n:1 + 2 * n],
                     Z[1, 1 + 2 * n:1 + 3 * n], out_x[row, :n], out_x[row, n:2 * n],
                     out_x[row, 2 * n:3 * n])
        row += 1
    return row


@kernel
def trial_step(Z, t, h, w, table, tab_t0, tab_h, k0, ks, cs, qs, mass, mats, vecs, newmark,
                ctl):  # pragma: no cover - compiled by numba
    """One generalized-alpha step of size h from Z row 0 into row 1 (the operators at
    t + (1 - alpha_f) h from the table) and its local error estimate (Zienkiewicz & Xie
    1991): e = h^2 (beta - 1/6) (a_{k+1} - a_k), returned as ||e||_2 (inf if not finite).
    mats (3, n, n) and vecs (4, n) are work space."""
    n = mass.shape[0]
    am, af, beta, gamma = ctl[6], ctl[7], ctl[8], ctl[9]
    K, C, S = mats[0], mats[1], mats[2]
    Q, rhs, wd, wv = vecs[0], vecs[1], vecs[2], vecs[3]
    interpolate_row_into(table, tab_t0, tab_h, t + (1.0 - af) * h, w)
    assemble(w, k0, ks, cs, qs, K, C, Q)
    solve_step(Z, 0, C, K, Q, mass, S, rhs, wd, wv, am, (1.0 - af) * h, h, beta, gamma)
    newmark[0, 0], newmark[0, 1], newmark[0, 2], newmark[0, 3] = \
        1.0, h, h * h * (0.5 - beta), h * h * beta
    newmark[1, 0], newmark[1, 1], newmark[1, 2], newmark[1, 3] = \
        0.0, 1.0, h * (1.0 - gamma), h * gamma
    newmark[2, 0], newmark[2, 1], newmark[2, 2], newmark[2, 3] = 0.0, 0.0, 0.0, 1.0
    newmark_next(Z, 0, newmark, n)
    err = 0.0
    for i in range(n):
        e = Z[0, 1 + 3 * n + i] - Z[0, 1 + 2 * n + i]
        err += e * e
        if not math.isfinite(Z[1, 1 + i]) or not math.isfinite(Z[1, 1 + n + i]):
            return math.inf
    err = local_error(h, beta, math.sqrt(err))
    return err if math.isfinite(err) else math.inf


@kernel
def adaptive_kernel(x, stats, ctl, mass, k0, ks, cs, qs, table, tab_t0, tab_h, out_t,
                    out_x, row, row_stop):  # pragma: no cover - compiled by numba
    """Error-controlled steps from the state x = [t, h, d, v, a] (h: the next trial step)
    until the output row row_stop is filled, the end or a failure; x, stats and the output
    rows are updated in place. Returns (status, next row): 0 done, 1 bound exceeded (x is
    the offending state), 2 non-finite (x is the last finite state, stats[5] the time).

    The norm is ||.||_2 of the coordinates, the peak max_k ||d_k||_2 (:mod:`.control`; a
    step after a rejected one does not grow). ctl = [rtol, atol, span, dt_min, dt_max,
    bound, alpha_m, alpha_f, beta, gamma, t_end]; stats = [accepted, rejected, smallest,
    largest, max ||d||, t_failed, r_{k-1}]."""
    n = mass.shape[0]
    rtol, atol, span, h_min, h_max, bound, t_end = ctl[0], ctl[1], ctl[2], ctl[3], ctl[4], \
        ctl[5], ctl[10]
    Z = np.zeros((2, 4 * n + 1))
    Z[0, 1:3 * n + 1] = x[2:]
    w = np.empty(table.shape[1])
    mats, vecs, newmark = np.zeros((3, n, n)), np.zeros((4, n)), np.zeros((3, 4))
    t, h, grow, status = x[0], x[1], GROWTH, 0
    while row < row_stop and t < t_end:
        last = t_end - t <= h
        if last:
            h = t_end - t
        elif t_end - t < 2.0 * h:              # two even steps rather than a sliver
            h = 0.5 * (t_end - t)
        err = trial_step(Z, t, h, w, table, tab_t0, tab_h, k0, ks, cs, qs, mass, mats, vecs,
                         newmark, ctl)
        if err == math.inf:
            stats[5], status = t + h, 2
            break
        d_norm = 0.0
        for i in range(n):
            d_norm += Z[1, 1 + i] * Z[1, 1 + i]
        d_max = max(stats[4], math.sqrt(d_norm))
        ratio = error_ratio(err, tolerance(rtol, atol, d_max, h, span))
        if ratio > 1.0 and h > h_min * (1.0 + 1e-9):
            stats[1] += 1
            h, grow = max(h_min, h * retry_factor(ratio)), 1.0
            continue
        factor = next_factor(ratio, stats[6], grow)
        stats[6] = max(ratio, 1e-10)
        row = hermite_rows(Z, t, h, out_t, out_x, row, n)
        t = t_end if last else t + h
        stats[0] += 1
        stats[2], stats[3], stats[4] = min(stats[2], h), max(stats[3], h), d_max
        Z[0, 1:3 * n + 1] = Z[1, 1:3 * n + 1]
        h, grow = min(h_max, max(h_min, h * factor)), GROWTH
        if bound > 0:
            for i in range(n):
                if abs(Z[0, 1 + i]) > bound:
                    status = 1
            if status == 1:
                break
    x[0], x[1] = t, h
    x[2:] = Z[0, 1:3 * n + 1]
    return status, row


def warm_up() -> None:
    """Run the loop once on a tiny system (compiles it, or loads numba's cache)."""
    n = 1
    ctl = np.array([1.0, 1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.25, 0.5, 1.0])
    adaptive_kernel(np.array([0.0, 1.0, 0.0, 0.0, 0.0]), np.zeros(7), ctl, np.eye(n),
                    np.eye(n), np.zeros((1, n, n)), np.zeros((1, n, n)), np.zeros((1, n)),
                    np.zeros((5, 3)), 0.0, 1.0, np.array([0.0, 1.0]), np.zeros((2, 3 * n)),
                    1, 2)
