"""The compiled loop of a cubic reduced system, ``nl``'s equations (FORMULATION.md section 5):

    q'' + G(t) q' + [K + K_alpha(t) + K_omega(t)] q + B(q, q) + C(q, q, q) = Q(t),

stepped by generalized-alpha (:mod:`.alpha`) with full Newton on the small dense system at
each step, the error control of :mod:`.control`, Hermite outputs (:mod:`.hermite`), the
motion interpolated from a table (:mod:`.table`), and a watch on the definiteness of the
effective tangent stiffness (buckling). One numba-compiled function runs a whole panel.

C(q, q, q) is contracted once per Newton iteration using its symmetry: packed over index
pairs (i <= j, k <= l), C(d, d, .) is one dense (P x P) matrix-vector product,
P = m (m + 1) / 2, i.e. m^4 / 4 multiply-adds in a loop the compiler vectorizes, eight rows
per pass over the vector (``matvec_into``: ~10 us at m = 23), and it gives both the force
and the tangent K + 2 B(d, .) + 3 C(d, d, .).
"""

from __future__ import annotations

import math

import numpy as np

from flexdyn.timestep.alpha import solve_dense_inplace
from flexdyn.timestep.control import (GROWTH, error_ratio, local_error, next_factor, retry_factor,
                                      tolerance)
from flexdyn.timestep.hermite import hermite_into
from flexdyn.timestep.jit import JIT, fast_kernel, kernel
from flexdyn.kinematics.motion import MotionScalars
from flexdyn.timestep.table import interpolate_row_into

# the one order of the motion (MotionScalars), as constants of the compiled loop
_OMEGA0 = MotionScalars.OMEGA.start
_PAIRS = np.array(MotionScalars.PAIRS, dtype=np.int64)
assert MotionScalars.ALPHA.stop == _OMEGA0 and MotionScalars.PRODUCTS.start == _OMEGA0


# --- the loop ------------------------------------------------------------------------

@fast_kernel
def _dot(a, b):  # pragma: no cover - compiled by numba
    acc = 0.0
    for i in range(a.shape[0]):
        acc += a[i] * b[i]
    return acc


@kernel
def motion_scalars(mo, s):  # pragma: no cover - compiled by numba
    """The scalars s (12 + L) that weigh the operators (MotionScalars order: a_O, alpha, the
    omega-pair products, then the applied loads' histories) from the motion row ``mo``."""
    for c in range(_OMEGA0):                    # a_O and alpha: the same columns
        s[c] = mo[c]
    for p in range(6):                          # the omega-pair products, PAIRS order
        s[_OMEGA0 + p] = mo[_OMEGA0 + _PAIRS[p, 0]] * mo[_OMEGA0 + _PAIRS[p, 1]]
    for c in range(12, s.shape[0]):             # the applied loads' histories
        s[c] = mo[c - 3]


@kernel
def linear_products(K, G, S, W, D, q, qd, Xq, Xv):  # pragma: no cover - compiled by numba
    """The linear operators' products with a state, which :func:`linear_forces` weighs at
    any motion: Xq (10, m) = [K q, S_k q, W_p q], Xv (3 + len(D), m) = [G_k q', D_c q']."""
    matvec_into(K, q, Xq[0])
    for k in range(3):
        matvec_into(S[k], q, Xq[1 + k])
        matvec_into(G[k], qd, Xv[k])
    for p in range(6):
        matvec_into(W[p], q, Xq[4 + p])
    for c in range(D.shape[0]):
        matvec_into(D[c], qd, Xv[3 + c])


@kernel
def linear_forces(s, w, Qc, Xq, Xv, out):  # pragma: no cover - compiled by numba
    """out = [K + K_alpha + K_omega] q + [G(t) + D(t)] q' - Q(t) (:func:`linear_operators`'
    operators applied to the state of the products Xq, Xv, ``linear_products``) at the
    motion scalars s and omega w: m (22 + L) multiply-adds instead of m^2 (25 + L)."""
    for i in range(out.shape[0]):
        x = Xq[0, i] + Xv[3, i]
        for c in range(Qc.shape[0]):
            x -= s[c] * Qc[c, i]
        for k in range(3):
            x += s[3 + k] * Xq[1 + k, i] + w[k] * Xv[k, i]
        for p in range(6):
            x += s[6 + p] * Xq[4 + p, i]
        for c in range(Xv.shape[0] - 4):
            x += s[c] * Xv[4 + c, i]
        out[i] = x


@kernel
def linear_operators(mo, K, G, S, W, Qc, D, Cg, Kl, Q):  # pragma: no cover - compiled by numba
    """G(t) + D(t), K + K_alpha + K_omega and Q(t) from the motion (a_O, alpha, omega) ``mo``
    and, after its 9 columns, the applied loads' histories f_l(t): Qc (12 + L, m) holds the
    12 motion scalars' load vectors, then the L applied loads' (FORMULATION.md section 12).

    D (13 or 1, m, m): D[0] the Rayleigh damping alpha I + beta K on the basis (FORMULATION.md
    sec. 8), D[1 + c] = -beta K_G^c (only when beta K_G is not zero), so that D(t) = D[0] - beta sum_c s_c(t) K_G^c takes out
    of the Kelvin-Voigt damping beta K_t(q) q_dot the geometric stiffness of the
    quasi-static stress (the centrifugal tension), which does not damp (``_newton``)."""
    m = K.shape[0]
    s = np.empty(Qc.shape[0])
    motion_scalars(mo, s)
    w = mo[_OMEGA0:_OMEGA0 + 3]
    for i in range(m):
        acc = 0.0
        for c in range(Qc.shape[0]):
            acc += s[c] * Qc[c, i]
        Q[i] = acc
        for j in range(m):
            kij = K[i, j]
            cij = 0.0
            for k in range(3):
                cij += w[k] * G[k, i, j]
                kij += s[3 + k] * S[k, i, j]
            for p in range(6):
                kij += s[6 + p] * W[p, i, j]
            dij = D[0, i, j]
            for c in range(D.shape[0] - 1):     # none without beta or a stressing load
                dij += s[c] * D[1 + c, i, j]
            Cg[i, j] = cij + dij
            Kl[i, j] = kij


@fast_kernel
def _rows8(A, p, x):  # pragma: no cover - compiled by numba
    """The products of rows p .. p + 7 of A with x: one pass over x for eight rows, which
    loads x once per eight multiply-adds (1.8x a row at a time at P = 276)."""
    a0, a1, a2, a3, a4, a5, a6, a7 = A[p], A[p + 1], A[p + 2], A[p + 3], A[p + 4], A[p + 5], \
        A[p + 6], A[p + 7]
    y0 = y1 = y2 = y3 = y4 = y5 = y6 = y7 = 0.0
    for i in range(x.shape[0]):
        xi = x[i]
        y0 += a0[i] * xi
        y1 += a1[i] * xi
        y2 += a2[i] * xi
        y3 += a3[i] * xi
        y4 += a4[i] * xi
        y5 += a5[i] * xi
        y6 += a6[i] * xi
        y7 += a7[i] * xi
    return y0, y1, y2, y3, y4, y5, y6, y7


@kernel
def matvec_into(A, x, y):  # pragma: no cover - compiled by numba
    """y = A x for a C-contiguous A, eight rows at a time (``_rows8``)."""
    n, p = A.shape[0], 0
    while p + 8 <= n:
        y[p], y[p + 1], y[p + 2], y[p + 3], y[p + 4], y[p + 5], y[p + 6], y[p + 7] = \
            _rows8(A, p, x)
        p += 8
    while p < n:
        y[p] = _dot(A[p], x)
        p += 1


@kernel
def internal_force(Bp, Cp, pi, pj, d, w, Bd, Td, f, Kt):  # pragma: no cover - numba
    """f = B(d, d) + C(d, d, d) and Kt = 2 B(d, .) + 3 C(d, d, .) for fully symmetric B, C
    packed over index pairs i <= j (``pack``): C(d, d, .)_ij = Cp[(ij), :] @ w with
    w_(kl) = (2 - delta_kl) d_k d_l, one dense (P x P) product, P = m (m + 1) / 2.
    (BLAS is not used: Debian's reference BLAS is slower than this vectorized loop.)"""
    m = d.shape[0]
    P = pi.shape[0]
    for p in range(P):
        w[p] = d[pi[p]] * d[pj[p]] * (1.0 if pi[p] == pj[p] else 2.0)
    tw, bd = np.empty(P), np.empty(P)
    matvec_into(Cp, w, tw)                      # the m^4 / 4 part
    matvec_into(Bp, d, bd)
    for p in range(P):
        i, j = pi[p], pj[p]
        Td[i, j] = Td[j, i] = tw[p]
        Bd[i, j] = Bd[j, i] = bd[p]
    for i in range(m):
        fi = 0.0
        for j in range(m):
            fi += (Bd[i, j] + Td[i, j]) * d[j]
            Kt[i, j] = 2.0 * Bd[i, j] + 3.0 * Td[i, j]
        f[i] = fi


def pack(B: np.ndarray, C: np.ndarray) -> tuple:
    """(Bp (P, m), Cp (P, P), pi, pj): B_ijk and C_ijkl on the pairs i <= j, k <= l."""
    pi, pj = np.triu_indices(B.shape[0])
    Bp = np.ascontiguousarray(B[pi, pj, :])
    Cp = np.ascontiguousarray(C[pi, pj][:, pi, pj])
    return Bp, Cp, pi.astype(np.int64), pj.astype(np.int64)


@kernel
def _positive_definite(A, L):  # pragma: no cover - compiled by numba
    """Whether the symmetric part of A is positive definite (Cholesky into L)."""
    n = A.shape[0]
    for i in range(n):
        for j in range(i + 1):
            acc = 0.5 * (A[i, j] + A[j, i])
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            if i == j:
                if not acc > 0.0:
                    return False
                L[i, i] = math.sqrt(acc)
            else:
                L[i, j] = acc / L[j, j]
    return True


@kernel
def _newton(d, v, a, h, coef, Kl, Cg, Q, packed, rtol, atol, max_it, d1, v1, a1, dm, vm, work,
            f, Kt, J, r, dx, kv):  # pragma: no cover - compiled by numba
    """One generalized-alpha step d, v, a -> d1, v1, a1 by Newton on d1; returns the
    iterations used, or -1 if Newton failed (no convergence or a non-finite iterate).

    ``kv`` is the stiffness-proportional damping beta in its Kelvin-Voigt form, as in the
    full model: the force beta K_t(q) q_dot with the tangent of the internal force, so that
    the foreshortening of bending (no strain rate) is not damped, less the geometric
    stiffness of the quasi-static stress, which Kelvin-Voigt does not damp either (in Cg,
    ``linear_operators``); its linear part beta K is in Cg, beta (2 B(q) + 3 C(q, q)) q_dot
    is added here (its q-derivative is left out of the Jacobian: Newton still converges, a
    little slower)."""
    am, af, beta, gamma = coef[0], coef[1], coef[2], coef[3]
    m = d.shape[0]
    bh2 = beta * h * h
    cm = (1.0 - am) / bh2
    cc = (1.0 - af) * gamma / (beta * h)
    for i in range(m):
        d1[i] = d[i] + h * v[i] + 0.5 * h * h * a[i]
    previous = 1.0
    for it in range(max_it):
        for i in range(m):
            a1[i] = (d1[i] - d[i] - h * v[i]) / bh2 - (0.5 / beta - 1.0) * a[i]
            v1[i] = v[i] + h * ((1.0 - gamma) * a[i] + gamma * a1[i])
            dm[i] = (1.0 - af) * d1[i] + af * d[i]
            vm[i] = (1.0 - af) * v1[i] + af * v[i]
        Bp, Cp, pi, pj = packed
        w, Bd, Td = work
        internal_force(Bp, Cp, pi, pj, dm, w, Bd, Td, f, Kt)
        for i in range(m):
            acc = (1.0 - am) * a1[i] + am * a[i] + f[i] - Q[i]
            for j in range(m):
                acc += (Cg[i, j] + kv * Kt[i, j]) * vm[j] + Kl[i, j] * dm[j]
                J[i, j] = (1.0 - af) * (Kl[i, j] + Kt[i, j]) + cc * (Cg[i, j] + kv * Kt[i, j])
            J[i, i] += cm
            r[i] = -acc
        solve_dense_inplace(J, r, dx)   # J, r overwritten
        step = 0.0
        size = 0.0
        for i in range(m):
            d1[i] += dx[i]
            step += dx[i] * dx[i]
            size += d1[i] * d1[i]
        if not (math.isfinite(step) and math.isfinite(size)):
            return -1
        step = math.sqrt(step)
        rate = step / previous if it > 0 else 1.0
        previous = step
        if rate < 1.0 and it > 0:              # quadratic convergence: the error left is
            step *= rate / (1.0 - rate)        # about rate / (1 - rate) |dq| (Deuflhard)
        if step <= rtol * math.sqrt(size) + atol:
            for i in range(m):
                a1[i] = (d1[i] - d[i] - h * v[i]) / bh2 - (0.5 / beta - 1.0) * a[i]
                v1[i] = v[i] + h * ((1.0 - gamma) * a[i] + gamma * a1[i])
            return it + 1
    return -1


# settings of the compiled loop, in one float array (``NonlinearPanel.integrate``)
CFG = ("t_end", "dt", "adaptive", "tolerance", "floor", "dt_min", "dt_max", "rtol", "atol",
       "max_iterations", "max_cuts", "bound", "shift", "stop_indefinite", "kv", "window",
       "norm_coordinates")
_T_END, _DT, _ADAPTIVE, _TOL, _FLOOR, _DT_MIN, _DT_MAX, _RTOL, _ATOL, _MAX_IT, _MAX_CUTS, \
    _BOUND, _SHIFT, _STOP, _KV, _WINDOW, _NORM = range(len(CFG))
N_STATS = 15


@kernel
def _operators_at(grid, gh, ops, t, work):  # pragma: no cover - compiled by numba
    """G, K + K_alpha + K_omega and Q at time t into ``work``; False if the motion there is
    not finite."""
    mo = work[10]
    interpolate_row_into(grid, 0.0, gh, t, mo)   # the rows are t = k gh
    if not np.isfinite(mo).all():
        return False
    K, G, S, W, Qc, D = ops
    linear_operators(mo, K, G, S, W, Qc, D, work[7], work[8], work[4])
    return True


@kernel
def _attempt(grid, gh, ops, packed, coef, cfg, t, h, state, work):  # pragma: no cover
    """Try the step t -> t + h from ``state`` = (d, v, a, d1, v1, a1, dm): the motion at the
    intermediate time, the linear operators there, Newton. Returns the iterations used,
    -1 if Newton failed, -2 if the motion is not finite there."""
    d, v, a, d1, v1, a1, dm = state
    vm, f, r, dx, Q, Kt, J, Cg, Kl, L, mo, cw = work
    if not _operators_at(grid, gh, ops, t + (1.0 - coef[1]) * h, work):
        return -2
    return _newton(d, v, a, h, coef, Kl, Cg, Q, packed, cfg[_RTOL], cfg[_ATOL],
                   int(cfg[_MAX_IT]), d1, v1, a1, dm, vm, cw, f, Kt, J, r, dx, cfg[_KV])


@kernel
def _step_error(a, a1, d1, h, beta, cfg, peak, t_end):  # pragma: no cover - compiled by numba
    """The ratio of the step's local error to its tolerance (``timestep.control``: the 2-norm
    of the coordinates of the panel's lowest modes, the basis's first cfg[_NORM], which is
    the mass norm of the response's part in those modes, as in ``kg`` and ``full``; ``peak``
    the largest response so far). The enrichment coordinates, stiff membrane directions
    slaved to the bending, are left out: the estimate of a coordinate the step does not
    resolve grows as (omega h)^2 times its amplitude, far beyond its real error."""
    da, dd = 0.0, 0.0
    for i in range(int(cfg[_NORM])):
        da += (a1[i] - a[i]) ** 2
        dd += d1[i] * d1[i]
    tol = tolerance(cfg[_TOL], cfg[_FLOOR], max(peak, math.sqrt(dd)), h, t_end)
    return error_ratio(local_error(h, beta, math.sqrt(da)), tol)


@kernel
def _indefinite(work, shift):  # pragma: no cover - compiled by numba
    """Whether K + K_alpha + K_omega + Kt (the last Newton iterate's) + shift I is not
    positive definite."""
    Kt, J, Kl, L = work[5], work[6], work[8], work[9]
    m = Kt.shape[0]
    for i in range(m):
        for j in range(m):
            J[i, j] = Kl[i, j] + Kt[i, j]
        J[i, i] += shift
    return not _positive_definite(J, L)


@kernel
def _buckled(cfg, coef, stats, indef, dm, t, h, work, average, spell):  # pragma: no cover
    """After the accepted step t -> t + h: book an indefinite stiffness (the first one's
    and the current spell's start, time and state; the time spent so), fold the step's
    stiffness into the moving average over cfg[_WINDOW]; whether that average is now
    indefinite (buckling). ``spell`` says whether the last step was indefinite already;
    returns (buckled, indefinite now)."""
    now = _indefinite(work, cfg[_SHIFT])            # the step's stiffness into work[6]
    if now:
        t_mid = t + (1.0 - coef[1]) * h
        if stats[6] < 0.0:
            stats[6], stats[10] = t + h, t_mid
            indef[0, :] = dm
        if not spell:
            stats[12], stats[13] = t + h, t_mid
            indef[1, :] = dm
        stats[11] += h
    w = 1.0 - math.exp(-h / cfg[_WINDOW]) if cfg[_WINDOW] > 0.0 else 1.0
    J = work[6]
    for i in range(J.shape[0]):
        for j in range(J.shape[1]):
            average[i, j] += w * (J[i, j] - average[i, j])
    return stats[12] >= 0.0 and not _positive_definite(average, work[9]), now


@kernel
def _workspace(m, pairs, motion_columns):  # pragma: no cover - compiled by numba
    state = (np.zeros(m), np.zeros(m), np.zeros(m), np.zeros(m), np.zeros(m), np.zeros(m),
             np.zeros(m))
    work = (np.zeros(m), np.zeros(m), np.zeros(m), np.zeros(m), np.zeros(m),
            np.zeros((m, m)), np.zeros((m, m)), np.zeros((m, m)), np.zeros((m, m)),
            np.zeros((m, m)), np.zeros(motion_columns),
            (np.zeros(pairs), np.zeros((m, m)), np.zeros((m, m))))
    return state, work


@kernel
def run_panel(grid, gh, ops, packed, coef, cfg, out_t, D_out, V_out, A_out, stats,  # pragma: no cover
         indef):
    """The whole run of one panel from rest (module docstring; ``cfg`` in ``CFG`` order).

    Writes the output rows D_out (and their velocities V_out, accelerations A_out);
    ``stats`` = [status (0 done, 1 Newton, 2 motion, 3 bound, 4 indefinite), t, steps,
    rejected, cuts, iterations, t_indefinite, dt_min, dt_max, rows, t_mid_indefinite,
    time_indefinite, t_spell, t_mid_spell, t_buckled (when not stopping there)]; into
    ``indef`` (2, m) the intermediate states where the effective stiffness first lost
    definiteness and where its latest loss of definiteness began. Status 4 once the
    stiffness averaged over ``window`` is indefinite, the run then ending (t and rows)
    where that loss of definiteness began."""
    m = ops[0].shape[0]
    state, work = _workspace(m, packed[0].shape[0], grid.shape[1])
    d, v, a, d1, v1, a1, dm = state
    t_end, dt, adaptive = cfg[_T_END], cfg[_DT], cfg[_ADAPTIVE] > 0
    stats[:] = 0.0
    stats[6], stats[7], stats[10], stats[12], stats[14] = -1.0, np.inf, -1.0, -1.0, -1.0
    average, spell = ops[0].copy(), False       # the stiffness's moving average, from K
    status = 0 if _operators_at(grid, gh, ops, 0.0, work) else 2
    a[:] = work[4]                              # q = q' = 0: M a0 = Q(0), M = I
    t, h, k_out, grid_k, cuts_row, peak = 0.0, dt, 0, 0, 0, 0.0
    grow, r_prev = GROWTH, 1.0
    while k_out < out_t.shape[0] and out_t[k_out] <= 0.0:
        D_out[k_out, :], V_out[k_out, :], A_out[k_out, :] = d, v, a
        k_out += 1
    while status == 0 and t < t_end * (1.0 - 1e-14):
        target = t_end if adaptive else min((grid_k + 1) * dt, t_end)
        h_try = min(h, target - t)
        it = _attempt(grid, gh, ops, packed, coef, cfg, t, h_try, state, work)
        if it == -2:
            status = 2
            break
        if it < 0:
            stats[4] += 1
            cuts_row += 1
            h = h_try * (0.25 if adaptive else 0.5)
            if cuts_row > cfg[_MAX_CUTS] or h < cfg[_DT_MIN]:
                status = 1
            continue
        stats[5] += it
        ratio = _step_error(a, a1, d1, h_try, coef[2], cfg, peak, t_end) if adaptive else 0.0
        if ratio > 1.0 and h_try > cfg[_DT_MIN] * (1.0 + 1e-9):
            stats[3] += 1
            h, grow = max(cfg[_DT_MIN], h_try * retry_factor(ratio)), 1.0
            continue
        cuts_row = 0
        while k_out < out_t.shape[0] and out_t[k_out] <= t + h_try * (1.0 + 1e-12):
            hermite_into((out_t[k_out] - t) / h_try, h_try, d, v, a, d1, v1, a1, D_out[k_out],
                         V_out[k_out], A_out[k_out])
            k_out += 1
        buckled, spell = _buckled(cfg, coef, stats, indef, dm, t, h_try, work, average, spell)
        if buckled and cfg[_STOP] > 0:
            status = 4
        elif buckled and stats[14] < 0.0:
            stats[14] = t + h_try
        d[:], v[:], a[:] = d1, v1, a1
        t += h_try
        stats[2] += 1
        stats[7], stats[8] = min(stats[7], h_try), max(stats[8], h_try)
        peak = max(peak, np.sqrt(np.sum(d * d)))
        if status == 0 and np.abs(d).max() > cfg[_BOUND]:
            status = 3
        elif adaptive:
            h = min(h_try * next_factor(ratio, r_prev, grow), cfg[_DT_MAX])
            r_prev, grow = max(ratio, 1e-10), GROWTH
        elif abs(t - target) <= 1e-9 * dt:
            t, grid_k, h = target, grid_k + 1, dt
    if status == 4:     # buckled from the start of this loss of definiteness: later rows go
        t = stats[12]
        while k_out > 0 and out_t[k_out - 1] > t * (1.0 + 1e-12):
            k_out -= 1
    stats[0], stats[1], stats[9] = status, t, k_out


_COMPILED = False


def prepare() -> None:
    """Compile (once per machine; numba caches it) and load the loop outside timed stages."""
    global _COMPILED
    if _COMPILED or JIT is None:
        return
    m = 2
    ops = (np.eye(m), np.zeros((3, m, m)), np.zeros((3, m, m)), np.zeros((6, m, m)),
           np.zeros((12, m)), np.zeros((13, m, m)))
    cfg = np.array([1.0, 0.5, 1.0, 1e-3, 1e-9, 1e-9, 1.0, 1e-10, 0.0, 5, 3, 1e9, 0.0, 1.0, 0.0,
                    1.0, m])
    run_panel(np.zeros((8, 9)), 1.0, ops, pack(np.zeros((m, m, m)), np.zeros((m, m, m, m))),
         np.array([0.0, 0.5, 0.25, 0.5]), cfg, np.array([0.0, 1.0]), np.zeros((2, m)),
         np.zeros((2, m)), np.zeros((2, m)), np.zeros(N_STATS), np.zeros((2, m)))
    _COMPILED = True
