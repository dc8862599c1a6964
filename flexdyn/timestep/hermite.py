"""Cubic Hermite output between the ends of a step: d from (d, v) at both ends, v from its
derivative, a linearly (every model's outputs between step ends)."""

from __future__ import annotations

from flexdyn.timestep.jit import kernel


@kernel
def hermite_weights(s, h):  # pragma: no cover - compiled by numba
    """(h00, h10 h, h01, h11 h) of d and (g00, g10, g01, g11) of v at s = (t - t_k) / h:
    d(t) = h00 d0 + h10 h v0 + h01 d1 + h11 h v1, v(t) = g00 d0 + g10 v0 + g01 d1 + g11 v1."""
    s2, s3 = s * s, s * s * s
    h00, h10, h01, h11 = 2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, 3 * s2 - 2 * s3, s3 - s2
    g00, g10, g01, g11 = (6 * s2 - 6 * s) / h, 3 * s2 - 4 * s + 1, (6 * s - 6 * s2) / h, \
        3 * s2 - 2 * s
    return h00, h10 * h, h01, h11 * h, g00, g10, g01, g11


@kernel
def hermite_into(s, h, d0, v0, a0, d1, v1, a1, out_d, out_v, out_a):  # pragma: no cover
    """out_d, out_v, out_a at s = (t - t_k) / h of the step (d0, v0, a0) -> (d1, v1, a1)."""
    w0, w1, w2, w3, g0, g1, g2, g3 = hermite_weights(s, h)
    for i in range(d0.shape[0]):
        out_d[i] = w0 * d0[i] + w1 * v0[i] + w2 * d1[i] + w3 * v1[i]
        out_v[i] = g0 * d0[i] + g1 * v0[i] + g2 * d1[i] + g3 * v1[i]
        out_a[i] = (1.0 - s) * a0[i] + s * a1[i]
