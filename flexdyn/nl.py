"""Stage 7b: the nonlinear reduced model ``nl`` in time (FORMULATION.md section 5).

On the enriched basis of :mod:`flexdyn.nlbasis` (V^T M V = I) each panel obeys

    q'' + G(t) q' + [K + K_alpha(t) + K_omega(t)] q + B(q, q) + C(q, q, q) = Q(t),

the inertia of (W) projected exactly (it is linear in u) and the St Venant-Kirchhoff
internal force exactly cubic, with no separate K_G: the centrifugal stiffening is
2 B(q_static, .) acting on the static-correction coordinates.

Method (why this one). The m^4 cost of C(q, q, q) is beaten by keeping m small rather than
by approximating the force: a Galerkin projection on a compact basis (n modes + the few
static corrections the motion needs + about ten modal derivatives, coupling the mode the
loads bend most with those correcting its shape; m = 19 for the spin-up beam, 31 for the
paper's plate) keeps the force exact, its small-amplitude limit kg's (same modes, loads
and stiffening), and needs no training runs. Implicit condensation (ICE/STEP) needs fitted
static load cases and drops the moving-frame inertia (Coriolis, spin softening) of the
condensed membrane coordinates; a quadratic manifold turns the cubic force into a quintic
one; ECSW needs training snapshots and element-level kernels written outside UFL.
Online, C is contracted once per Newton iteration using its symmetry: packed
over index pairs (i <= j, k <= l), C(d, d, .) is one dense (P x P) matrix-vector product,
P = m (m + 1) / 2, i.e. m^4 / 4 multiply-adds in a loop the compiler vectorizes, and it
gives both the force and the tangent K + 2 B(d, .) + 3 C(d, d, .).

Time integration: generalized-alpha (Chung & Hulbert 1993) with the balance at
t_{n+1-alpha_f} exactly as the full model (``full.PanelStepper``), full Newton on the small
dense system, all in one numba-compiled loop. The step is controlled by the one error
control of every model (``timestep.control``; FORMULATION.md section 9), unless a fixed dt
is given; outputs are cubic Hermite interpolants at the output times. A step whose Newton
iteration fails is cut (to a quarter, or halved on a fixed grid). The motion is sampled
once on a fine uniform grid (exact values, ``motion.panel_motion``) and interpolated by
4-point Lagrange in the loop, so no Python runs per step.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, replace

import numpy as np

from . import driver, loads, output
from .driver import RunOptions, RunResult, check_step_count, n_modes, output_every
from .errors import NumericalError
from .timestep.alpha import GeneralizedAlpha, solve_dense_inplace
from .timestep.control import (GROWTH, default_atol, error_ratio, local_error, next_factor,
                               retry_factor, tolerance)
from .timestep.grid import step_count
from .timestep.hermite import hermite_into
from .timestep.jit import JIT, fast_kernel, kernel
from .timestep.table import interpolate_row_into, interpolate_rows
from .motion import MotionScalars, active_scalars, panel_motion
from .nlbasis import BasisOptions, NonlinearBasis, nonlinear_operators
from .reduced import RUNAWAY
from .scene import Panel, Scene


@dataclass(frozen=True)
class StepControl:
    """Time-step and Newton settings of the nl model.

    Attributes
    ----------
    tolerance
        rtol of adaptive steps: the one error control of ``timestep.control`` (a global
        error of about rtol relative to the response; atol its ``default_atol``).
    newton_rtol
        Newton converges when |dq| <= newton_rtol |q| (+ a tiny absolute floor).
    max_iterations
        Newton iterations per attempt before the step is cut.
    max_cuts
        Consecutive step cuts before the run is reported failed.
    dt_max_fraction
        Largest adaptive step as a fraction of t_end.
    stop_on_indefinite
        Stop (NumericalError) where the effective tangent stiffness loses definiteness:
        the panel buckles, and the basis, built about the undeformed panel, does not
        follow a post-buckled state. False only warns, as ``kg`` does.
    definiteness_window
        Buckling is judged on the effective tangent stiffness averaged over this time (s;
        an exponential moving average from the undeformed panel's K), default 1 / omega_1
        of the basis's lowest mode: a stiffness that is indefinite for less than that, or
        modulated much faster (the ringing centrifugal stretch of a spin started at full
        speed from rest), acts through its mean, and an unstable mode of it grows by less
        than a factor e. 0 judges every step's stiffness.
    """

    tolerance: float = 1e-3
    newton_rtol: float = 1e-9
    max_iterations: int = 25
    max_cuts: int = 12
    dt_max_fraction: float = 0.01
    stop_on_indefinite: bool = True
    definiteness_window: float | None = None


DEFINITENESS = 1e-9  # eigenvalues below -1e-9 lambda_1 count as a loss of definiteness


# --- compiled loop ------------------------------------------------------------------------

@fast_kernel
def _dot(a, b):  # pragma: no cover - compiled by numba
    acc = 0.0
    for i in range(a.shape[0]):
        acc += a[i] * b[i]
    return acc


@kernel
def _linear_operators(mo, K, G, S, W, Qc, D, Cg, Kl, Q):  # pragma: no cover - compiled by numba
    """G(t) + D(t), K + K_alpha + K_omega and Q(t) from the motion (a_O, alpha, omega) ``mo``.

    D (13 or 1, m, m): D[0] the Rayleigh damping alpha I + beta K on the basis (FORMULATION.md
    sec. 8), D[1 + c] = -beta K_G^c (only when beta K_G is not zero), so that D(t) = D[0] - beta sum_c s_c(t) K_G^c takes out
    of the Kelvin-Voigt damping beta K_t(q) q_dot the geometric stiffness of the
    quasi-static stress (the centrifugal tension), which does not damp (``_newton``)."""
    m = K.shape[0]
    s = np.empty(12)
    for c in range(6):
        s[c] = mo[c]
    w = mo[6:9]
    s[6], s[7], s[8] = w[0] * w[0], w[1] * w[1], w[2] * w[2]
    s[9], s[10], s[11] = w[0] * w[1], w[0] * w[2], w[1] * w[2]
    for i in range(m):
        acc = 0.0
        for c in range(12):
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


@kernel
def _internal_force(Bp, Cp, pi, pj, d, w, Bd, Td, f, Kt):  # pragma: no cover - numba
    """f = B(d, d) + C(d, d, d) and Kt = 2 B(d, .) + 3 C(d, d, .) for fully symmetric B, C
    packed over index pairs i <= j (``pack``): C(d, d, .)_ij = Cp[(ij), :] @ w with
    w_(kl) = (2 - delta_kl) d_k d_l, one dense (P x P) product, P = m (m + 1) / 2.
    (BLAS is not used: Debian's reference BLAS is slower than this vectorized loop.)"""
    m = d.shape[0]
    P = pi.shape[0]
    for p in range(P):
        w[p] = d[pi[p]] * d[pj[p]] * (1.0 if pi[p] == pj[p] else 2.0)
    for p in range(P):
        i, j = pi[p], pj[p]
        Td[i, j] = Td[j, i] = _dot(Cp[p], w)     # the m^4 / 4 part
        Bd[i, j] = Bd[j, i] = _dot(Bp[p], d)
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
    ``_linear_operators``); its linear part beta K is in Cg, beta (2 B(q) + 3 C(q, q)) q_dot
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
        _internal_force(Bp, Cp, pi, pj, dm, w, Bd, Td, f, Kt)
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
    _linear_operators(mo, K, G, S, W, Qc, D, work[7], work[8], work[4])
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
def _run(grid, gh, ops, packed, coef, cfg, out_t, D_out, V_out, A_out, stats,  # pragma: no cover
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
    _run(np.zeros((8, 9)), 1.0, ops, pack(np.zeros((m, m, m)), np.zeros((m, m, m, m))),
         np.array([0.0, 0.5, 0.25, 0.5]), cfg, np.array([0.0, 1.0]), np.zeros((2, m)),
         np.zeros((2, m)), np.zeros((2, m)), np.zeros(N_STATS), np.zeros((2, m)))
    _COMPILED = True


@dataclass
class PanelTrajectory:
    """Output of one panel's nl run: q at the output times, and how the run went."""

    t: np.ndarray                # (rows,)
    q: np.ndarray                # (rows, m)
    completed: bool
    t_reached: float
    error: NumericalError | None
    warnings: list
    stats: dict
    v: np.ndarray | None = None  # (rows, m) velocities at the output times
    a: np.ndarray | None = None  # (rows, m) accelerations (generalized-alpha, interpolated)


class NonlinearPanel:
    """One panel's nl equations (module docstring) for a scene's motion."""

    def __init__(self, basis: NonlinearBasis, scene: Scene, panel: Panel):
        self.basis, self.scene, self.panel = basis, scene, panel
        b = basis
        rayleigh = panel.damping.alpha * np.eye(b.m) + panel.damping.beta * b.stiffness
        prestress = -panel.damping.beta * b.prestress
        damping = (np.concatenate([rayleigh[None], prestress]) if np.any(prestress)
                   else rayleigh[None])
        self.ops = tuple(np.ascontiguousarray(x, dtype=float) for x in
                         (b.stiffness, b.gyroscopic, b.coupling, b.spin, b.load, damping))
        self.B, self.C = b.quadratic, b.cubic
        self.packed = pack(self.B, self.C)
        self.q_scale = float(panel.length / max(b.mode_peak.max(), 1e-300))

    def monitor_matrix(self) -> np.ndarray:
        """(3 * monitors, m): monitor displacement components (panel axes) from q."""
        if not self.panel.monitors:
            return np.zeros((0, self.basis.m))
        return np.concatenate([self.basis.monitor_modes[k] for k in self.panel.monitors])

    def _sample(self, t: np.ndarray) -> np.ndarray:
        with np.errstate(all="ignore"):
            mo = panel_motion(self.scene, self.panel, t)
        return mo.nl_vector()

    def motion_grid(self, t_end: float, h_min: float, tol: float = 1e-6,
                    coarse: int = 500) -> tuple[np.ndarray, float]:
        """(a_O, alpha, omega) of the panel at t = k gh (exact values, ``motion``), with gh
        halved from t_end / ``coarse`` until 4-point Lagrange interpolation reproduces the
        midpoints to ``tol`` relative, or gh reaches h_min (a non-smooth motion). Each
        halving evaluates only the new midpoints; a motion that stops being finite is
        refined up to there (the loop stops at it)."""
        count = coarse
        grid = self._sample(t_end / count * np.arange(count + 4))
        while True:
            gh = t_end / count
            ok = np.isfinite(grid).all(axis=1)
            finite = len(grid) if ok.all() else int(np.argmin(ok))
            if gh <= h_min or finite < 4:
                return np.ascontiguousarray(grid), gh
            mid = self._sample(gh * (np.arange(count + 3) + 0.5))
            rows = np.arange(min(count + 1, finite - 3)) + 0.5
            x = interpolate_rows(grid[:finite], 0.0, 1.0, rows)
            scale = np.abs(grid[:finite]).max(axis=0)
            if (np.abs(x - mid[:len(rows)]) <= tol * scale + 1e-300).all():
                return np.ascontiguousarray(grid), gh
            finer = np.empty((2 * count + 7, grid.shape[1]))
            finer[0::2], finer[1::2] = grid, mid
            grid, count = finer[:2 * count + 4], 2 * count

    def effective_stiffness(self, t: float, q: np.ndarray) -> np.ndarray:
        """Symmetric part of K + K_alpha + K_omega + 2 B(q, .) + 3 C(q, q, .) at time t."""
        mo = panel_motion(self.scene, self.panel, np.array([t]))
        s = mo.scalars()[0]
        K, _, S, W, _, _ = self.ops
        Keff = (K + np.einsum("k,kij->ij", s[MotionScalars.ALPHA], S)
                + np.einsum("p,pij->ij", s[MotionScalars.PRODUCTS], W)
                + 2 * np.einsum("ijk,k->ij", self.B, q)
                + 3 * np.einsum("ijkl,k,l->ij", self.C, q, q))
        return 0.5 * (Keff + Keff.T)

    def integrate(self, t_end: float, out_t: np.ndarray, dt: float | None, rho_inf: float,
                  control: StepControl = StepControl()) -> PanelTrajectory:
        """Run from rest at t = 0 to t_end: fixed steps ``dt``, or adaptive when None."""
        prepare()
        coef = GeneralizedAlpha.from_rho_inf(rho_inf)
        w_max = float(np.sqrt(max(self.basis.eigenvalues.max(), 0.0)))
        w_min = float(np.sqrt(max(self.basis.eigenvalues.min(), 1e-300)))
        grid, gh = self.motion_grid(t_end, 2 * np.pi / w_max / 20 if w_max > 0 else t_end)
        dt_max = control.dt_max_fraction * t_end
        step = dt if dt else min(dt_max, 2 * np.pi / w_min / 200)
        D, V, A = (np.full((len(out_t), self.basis.m), np.nan) for _ in range(3))
        stats, indef = np.zeros(N_STATS), np.zeros((2, self.basis.m))
        cfg = {"t_end": t_end, "dt": step, "adaptive": dt is None, "tolerance": control.tolerance,
               "floor": default_atol(control.tolerance, self.panel.length,
                                     float(self.basis.mode_peak.max())),
               "dt_min": dt * 2.0 ** -control.max_cuts * 0.99 if dt else 1e-10 * dt_max,
               "dt_max": dt_max, "rtol": control.newton_rtol, "atol": 1e-13 * self.q_scale,
               "max_iterations": control.max_iterations, "max_cuts": control.max_cuts,
               "bound": RUNAWAY * self.q_scale,
               "shift": DEFINITENESS * float(self.basis.eigenvalues.min()),
               "stop_indefinite": control.stop_on_indefinite,
               "kv": self.panel.damping.beta,
               "window": self._window(control), "norm_coordinates": self.basis.n_modes}
        _run(grid, gh, self.ops, self.packed,
             np.array([coef.alpha_m, coef.alpha_f, coef.beta, coef.gamma]),
             np.array([float(cfg[k]) for k in CFG]), np.asarray(out_t, float), D, V, A, stats,
             indef)
        return self._trajectory(out_t, (D, V, A), stats, indef, grid, gh, dt, control)

    def _trajectory(self, out_t, DVA, stats, indef, grid, gh, dt, control) -> PanelTrajectory:
        status, t_last = int(stats[0]), float(stats[1])
        rows = int(stats[9])
        info = {"adaptive": dt is None, "tolerance": control.tolerance if dt is None else None,
                "steps": int(stats[2]), "rejected": int(stats[3]), "step_cuts": int(stats[4]),
                "newton_iterations": int(stats[5]),
                "dt_min": float(stats[7]) if stats[2] else None,
                "dt_max": float(stats[8]) if stats[2] else None,
                "dt_mean": t_last / stats[2] if stats[2] else None, "motion_grid_dt": gh}
        warnings, definiteness = [], ""
        info["time_indefinite"] = float(stats[11])
        if status == 4 or stats[14] >= 0:         # the averaged stiffness: buckling
            definiteness = self._definiteness(float(stats[12]), float(stats[13]), indef[1])
            if status != 4:
                warnings.append(f"panel {self.panel.name}: {definiteness}")
        elif stats[6] >= 0:
            warnings.append(self._transient_warning(stats, indef[0], control))
        error = None
        if status:
            error = NumericalError(self.panel.name, t_last,
                                   self._cause(status, t_last, grid, gh, control, definiteness))
        D, V, A = (X[:rows] for X in DVA)
        return PanelTrajectory(np.asarray(out_t[:rows], float), D, status == 0, t_last,
                               error, warnings, info, V, A)

    def _definiteness(self, t: float, t_mid: float, q: np.ndarray,
                      buckling: bool = True) -> str:
        lam, vec = np.linalg.eigh(self.effective_stiffness(t_mid, q))
        coord = int(np.argmax(np.abs(vec[:, 0])))
        where = (f"from t = {t:.4g} s (lowest eigenvalue {lam[0]:.4g} (rad/s)^2, mostly "
                 f"{self.coordinate_name(coord)})")
        if buckling:
            return (f"the effective tangent stiffness loses definiteness {where}: the "
                    "motion-induced loads overcome the deformed panel's stiffness (buckling)")
        return f"the effective tangent stiffness was indefinite {where}"

    def _window(self, control: StepControl) -> float:
        """StepControl.definiteness_window, default 1 / omega_1."""
        if control.definiteness_window is not None:
            return control.definiteness_window
        return 1.0 / float(np.sqrt(max(self.basis.eigenvalues.min(), 1e-300)))

    def _transient_warning(self, stats: np.ndarray, q: np.ndarray,
                           control: StepControl) -> str:
        """The warning of a run whose stiffness was indefinite at times, but not on
        average over the definiteness window."""
        text = self._definiteness(float(stats[6]), float(stats[10]), q, buckling=False)
        return (f"panel {self.panel.name}: {text}, for {float(stats[11]):.3g} s in all, but "
                f"not on average over {self._window(control):.3g} s (1 / omega_1): a "
                "transient or a fast modulation (e.g. the ringing centrifugal stretch of a "
                "spin started abruptly), not counted as buckling")

    def coordinate_name(self, j: int) -> str:
        n = self.basis.n_modes
        return f"mode {j + 1}" if j < n else f"enrichment vector {j - n + 1}"

    def _cause(self, status, t_last, grid, gh, control, definiteness) -> str:
        """Why the run stopped (status of the compiled loop)."""
        if status == 2:
            bad = np.nonzero(~np.isfinite(grid).all(axis=1))[0]
            t_bad = gh * bad[0] if len(bad) else t_last
            return ("the prescribed motion is not finite (NaN or Inf) from "
                    f"t = {t_bad:.6g} s: check the frames' expressions")
        if status == 4:
            return (definiteness + "; the nl basis, built about the undeformed panel, does "
                    "not follow a post-buckled state")
        if status == 3:
            cause = (f"response grows without bound (a modal amplitude exceeds {RUNAWAY:g} "
                     "panel lengths)")
        else:
            cause = (f"Newton did not converge (at most {control.max_iterations} iterations "
                     f"per attempt) even after {control.max_cuts} consecutive step cuts")
        return cause + (f"; {definiteness}" if definiteness else "")


# --- a run of the scene ----------------------------------------------------------------------


def offline_nl(scene: Scene, opts: RunOptions, t_end: float,
               options: BasisOptions) -> tuple[dict, dict, float]:
    """The nl operators of every panel, with the static corrections its motion needs."""
    from .progress import Stage

    t0 = time.perf_counter()
    bases, cases = {}, {}
    with Stage("offline", len(scene.panels), enabled=not opts.quiet) as stage:
        for panel in scene.panels.values():
            stage.step(f"panel {panel.name}: mesh, modes, enrichment, tensors")
            with np.errstate(all="ignore"):     # a non-finite motion is reported online
                cases[panel.name] = active_scalars(scene, panel, t_end)
            bases[panel.name] = nonlinear_operators(panel, n_modes(panel, opts), cases[panel.name],
                                                    options, use_cache=opts.use_cache,
                                                    solver=opts.solver)
    prepare()
    return bases, cases, time.perf_counter() - t0


def output_times(t_end: float, dt: float | None, output_dt: float | None) -> np.ndarray:
    """Output times: on the step grid with a fixed dt (``run.output_every``), else every
    ``output_dt`` (default t_end / 2000); t = 0 and t_end always."""
    if dt:
        steps = step_count(t_end, dt)
        h = t_end / steps
        every = output_every(h, t_end, output_dt)
        t = h * np.arange(0, steps, every)
    else:
        interval = output_dt or t_end / 2000
        t = np.arange(0.0, t_end * (1 - 1e-12), interval)
    return np.append(t, t_end)


def basis_options(opts: RunOptions) -> BasisOptions:
    """The basis options of a run (``--modal-derivatives``; default ``BasisOptions``)."""
    if opts.modal_derivatives is None:
        return BasisOptions()
    return replace(BasisOptions(), modal_derivatives=opts.modal_derivatives)


def run_nl_options(scene: Scene, opts: RunOptions) -> RunResult:
    """:func:`run_nl` with the basis options taken from ``opts`` (``--modal-derivatives``)."""
    return run_nl(scene, opts, basis_options(opts))


def run_nl(scene: Scene, opts: RunOptions, basis_options: BasisOptions = BasisOptions(),
           control: StepControl = StepControl()) -> RunResult:
    """Offline and online stages of the nl model; writes the run directory like the other
    models (:mod:`flexdyn.driver`) and ``modal_PANEL.npz`` (``flexdyn render``). A failed
    panel (Newton, runaway, non-finite motion) gives ``stable: false``, its NumericalError
    text as the reason, and status 3; the rows every panel reached are kept. Adaptive
    steps unless a dt is given without ``--rtol``, at the tolerance of ``--rtol`` or the
    scene's ``rtol`` (else ``control``'s)."""
    setup = driver.begin(scene, replace(opts, model="nl"))
    if setup.rtol is not None:
        control = replace(control, tolerance=setup.rtol)
    t_end = setup.t_end
    dt = None if setup.rtol is not None else (opts.dt or scene.dt)
    bases, cases, t_offline = offline_nl(scene, opts, t_end, basis_options)
    times = output_times(t_end, dt, opts.output_dt or scene.output_dt)

    t1 = time.perf_counter()
    trajectories, blocks, clamp = {}, [], {}
    for panel in scene.panels.values():
        system = NonlinearPanel(bases[panel.name], scene, panel)
        traj = system.integrate(t_end, times, dt, setup.rho_inf, control)
        trajectories[panel.name] = traj
        blocks.append(traj.q @ system.monitor_matrix().T)
        clamp[panel.name] = panel_clamp_loads(scene, panel, bases[panel.name], traj)
    t_online = time.perf_counter() - t1

    data = history_rows(scene, times, blocks, clamp)
    columns = output.monitor_columns(scene.panels.values()) + loads.load_columns(scene)
    driver.write_history(setup.out, columns, data)
    summary = _summary(scene, opts, bases, cases, trajectories, blocks, data, columns,
                       setup.rho_inf, t_end, dt, (t_offline, t_online), basis_options)
    summary["warnings"] += _write_coordinates(scene, opts, setup.out, bases, trajectories,
                                              basis_options, float(data[-1, 0]))
    return driver.finish(scene, replace(opts, model="nl"), setup.out, summary, columns, data)


def panel_clamp_loads(scene: Scene, panel: Panel, basis, traj: PanelTrajectory) -> np.ndarray:
    """Clamp loads (rows, 6) of one panel at its output rows (FORMULATION.md section 7):
    the inertia of (W) is linear in u, so on the basis they are the section-4 load operators
    applied to q, q_dot, q_ddot (``loads.clamp_loads``)."""
    m = panel_motion(scene, panel, traj.t) if len(traj.t) else None
    if m is None:
        return np.zeros((0, 6))
    return loads.clamp_loads(basis, panel, m.omega, m.scalars(), traj.q, traj.v, traj.a)


def history_rows(scene: Scene, times: np.ndarray, blocks: list, clamp: dict) -> np.ndarray:
    """``history.csv``'s rows up to the last output time any panel reached; each panel has
    the leading rows it reached (:func:`loads.history_table`)."""
    t = times[:max(len(b) for b in blocks)]
    return loads.history_table(scene, t, [(np.arange(len(b)), b, clamp[p])
                                          for p, b in zip(scene.panels, blocks)])


def _write_coordinates(scene: Scene, opts: RunOptions, out, bases: dict, trajectories: dict,
                       options: BasisOptions, t_stop: float) -> list:
    """``modal_PANEL.npz`` (q and how to rebuild V: ``flexdyn render``) and, with
    ``--fields``, ``fields_PANEL.xdmf`` (u = V q); the fields' warnings."""
    from .fields import modal_path, panel_field, read_modal, write_modal

    warnings = []
    for name, tr in trajectories.items():
        b = bases[name]
        write_modal(out, b, tr.t, tr.q, eigenvalues=np.diag(b.stiffness).copy(),
                    basis={"n_modes": b.n_modes, "load_cases": list(b.load_cases),
                           "options": asdict(options)})
        if opts.fields:
            modal = read_modal(modal_path(out, name)) if output.is_root() else None
            from mpi4py import MPI
            modal = MPI.COMM_WORLD.bcast(modal, root=0)
            warnings.append(panel_field(scene, name, modal, out, t_stop))
    return [w for w in warnings if w]


RANGE = 0.3  # deflection / length beyond which the cubic model on its basis is stretched


def range_warning(panel: Panel, peak: float) -> list:
    """A warning when the monitored deflection exceeds ``RANGE`` of the panel's length: the
    basis (modes and derivatives of the undeformed panel) and a cubic force represent
    moderate rotations (0.19 L within 0.1 % of the full model, tests/test_nl.py), not
    arbitrarily large ones."""
    if peak <= RANGE * panel.length:
        return []
    return [f"panel {panel.name}: peak monitored displacement {peak:.3g} m is "
            f"{100 * peak / panel.length:.0f} % of its length; the nl basis, built about the "
            "undeformed panel, is stretched there (compare with --model full)"]


def _summary(scene, opts, bases, cases, trajectories, blocks, data, columns, rho_inf, t_end, dt,
             wall, basis_options) -> dict:
    """summary.json of an nl run: run_reduced's fields plus per-panel basis and stepping."""
    reasons = [str(tr.error) for tr in trajectories.values() if tr.error is not None]
    warnings = [w for tr in trajectories.values() for w in tr.warnings]
    for panel, block in zip(scene.panels.values(), blocks):
        if block.size and np.isfinite(block).all():
            warnings += range_warning(panel, float(np.abs(block).max()))
    steps = sum(tr.stats["steps"] for tr in trajectories.values())
    panels = {p: {"stable": tr.error is None, "reason": str(tr.error or ""),
                  "t_reached": tr.t_reached} for p, tr in trajectories.items()}
    summary = driver.summary_core(
        scene, "nl", panels, wall, warnings=warnings,
        n_modes={p: b.n_modes for p, b in bases.items()},
        dt=dt if dt else float(data[-1, 0]) * len(trajectories) / max(steps, 1),
        t_end=t_end, t_reached=float(data[-1, 0]), rho_inf=rho_inf,
        load_cases={p: list(c) for p, c in cases.items()})
    summary.update({
        "rtol": None if dt else control_tolerance(trajectories),
        "time_steps": {p: {"steps": tr.stats["steps"], "rejected_steps": tr.stats["rejected"],
                         "smallest_step": tr.stats["dt_min"], "largest_step": tr.stats["dt_max"]}
                     for p, tr in trajectories.items()},
        "frequencies_hz": {p: b.frequencies_hz.tolist() for p, b in bases.items()},
        "operators_from_cache": {p: b.from_cache for p, b in bases.items()},
        **loads.summary_peaks(scene, columns, data),  # peaks, load_peaks, peak_drive_torque
        "basis": {p: b.report for p, b in bases.items()},
        "basis_options": asdict(basis_options),
        "integration": {p: tr.stats for p, tr in trajectories.items()},
    })
    summary["reason"] = "; ".join(reasons)
    return summary


def control_tolerance(trajectories: dict) -> float | None:
    """The tolerance the adaptive steps ran at (the same for every panel)."""
    return next((tr.stats["tolerance"] for tr in trajectories.values()), None)
