"""Cubic interpolation of sampled coefficients: the motion and operator coefficients of a
run, sampled once (vectorized) on a uniform grid fine enough, are interpolated at any step's
time inside the compiled loops."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flexdyn.timestep.jit import kernel


def _cubic_weights(s):
    """Weights of the cubic through samples 0..3 at local coordinate s (scalar or array)."""
    return (-(s - 1.0) * (s - 2.0) * (s - 3.0) / 6.0, s * (s - 2.0) * (s - 3.0) / 2.0,
            -s * (s - 1.0) * (s - 3.0) / 2.0, s * (s - 1.0) * (s - 2.0) / 6.0)


_cubic_weights_kernel = kernel(_cubic_weights)


def interpolate_rows(values: np.ndarray, t0: float, h: float, t: np.ndarray) -> np.ndarray:
    """Piecewise-cubic interpolation (4 nearest samples) of values (N+1, m) sampled at
    t0 + k h, at the times t; the numpy twin of :func:`interpolate_row_into`."""
    x = (t - t0) / h
    j = np.clip(np.floor(x).astype(np.int64) - 1, 0, len(values) - 4)
    w = _cubic_weights(x - j)
    return sum(w[i][:, None] * values[j + i] for i in range(4))


@kernel
def interpolate_row_into(values, t0, h, t, out):  # pragma: no cover - compiled by numba
    """out (m,) = the cubic interpolation of :func:`interpolate_rows` at the time t."""
    x = (t - t0) / h
    j = min(max(int(math.floor(x)) - 1, 0), values.shape[0] - 4)
    w0, w1, w2, w3 = _cubic_weights_kernel(x - j)
    for c in range(values.shape[1]):
        out[c] = w0 * values[j, c] + w1 * values[j + 1, c] + w2 * values[j + 2, c] \
            + w3 * values[j + 3, c]


TABLE_START = 512        # intervals of the first coefficient table
TABLE_MAX = 1 << 18      # and at most


@dataclass
class CoefficientTable:
    """The coefficients [kc, cc, qc] sampled at t0 + k h, k = 0..N (values (N+1, m)), so
    that the compiled stepper interpolates them (cubic) at any step's time."""

    t0: float
    h: float
    values: np.ndarray
    error: float             # largest relative interpolation error found at midpoints


def coefficient_table(system, t_a: float, t_b: float,
                      tol: float) -> CoefficientTable:
    """Sample the system's coefficients on [t_a, t_b], doubling the samples until the cubic
    interpolation is within tol of the exact values at every midpoint (relative to each
    coefficient's largest value), or TABLE_MAX intervals; the midpoints join the table."""
    def sample(t):
        return np.concatenate([np.asarray(c, float).reshape(len(t), -1)
                               for c in system.coefficients(t)], axis=1)

    N = TABLE_START
    values = sample(np.linspace(t_a, t_b, N + 1))
    while True:
        h = (t_b - t_a) / N
        mids = t_a + (np.arange(N) + 0.5) * h
        exact = sample(mids)
        with np.errstate(invalid="ignore"):
            miss = np.abs(interpolate_rows(values, t_a, h, mids) - exact)
        merged = np.empty((2 * N + 1, values.shape[1]))
        merged[0::2], merged[1::2] = values, exact
        finite = np.where(np.isfinite(merged), np.abs(merged), 0.0)
        scale = np.maximum(finite.max(axis=0), 1e-300)
        error = float((np.where(np.isfinite(miss), miss, 0.0) / scale).max(initial=0.0))
        if error <= tol or 2 * N >= TABLE_MAX:
            return CoefficientTable(float(t_a), h / 2, merged, error)
        values, N = merged, 2 * N
