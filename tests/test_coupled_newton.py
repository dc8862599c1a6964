"""The coupled Newton's convergence measure (``timestep.coupled.increment_ratio``): each
block, the panels' and the carrier's, against its own size, as the full model's Newton
measures each panel; written again here in numpy."""

from __future__ import annotations

import numpy as np
import pytest

from flexdyn.timestep.coupled import NEWTON_FLOOR, NEWTON_RTOL, increment_ratio


def ratio_here(da, d1, scale, split, factor):
    x, y = d1 * scale, da * scale * factor
    whole = np.linalg.norm(x)
    out = []
    for part in (slice(0, split), slice(split, None)):
        tol = NEWTON_RTOL * (np.linalg.norm(x[part]) + NEWTON_FLOOR * whole) + 1e-300
        out.append(np.linalg.norm(y[part]) / tol)
    return max(out)


@pytest.mark.parametrize("seed", range(4))
def test_the_ratio_is_the_worst_block_against_its_own_size(seed):
    rng = np.random.default_rng(seed)
    n = 9
    d1, da = rng.standard_normal(n), rng.standard_normal(n) * 1e-12
    d1[-1] = 40.0 * (1 + seed)                       # the carrier's angle, large
    scale = np.abs(rng.standard_normal(n)) + 0.5
    factor = 0.3 * 0.04 ** 2
    assert increment_ratio(da, d1, scale, n - 1, factor) == pytest.approx(
        ratio_here(da, d1, scale, n - 1, factor), rel=1e-12)


def test_small_panels_are_not_measured_against_the_hub_angle():
    """Panels at 2e-3 of the state's norm, their increment 2e-10 of their own size: not
    converged; a norm of the whole state would call it converged a hundred times over."""
    d1 = np.array([1e-3, -2e-3, 5e-4, 1.0])
    da = 2e-10 * d1
    da[-1] = 0.0
    ratio = increment_ratio(da, d1, np.ones(4), 3, 1.0)
    assert 1.5 < ratio < 2.0
    whole = np.linalg.norm(da) / (NEWTON_RTOL * np.linalg.norm(d1))
    assert whole < 1e-2


def test_a_block_at_rest_is_measured_against_the_floor():
    """A panel block exactly at rest: its tolerance is NEWTON_FLOOR of the whole state's
    size (no chase of round-off), and an exact zero increment converges."""
    d1 = np.array([0.0, 0.0, 2.0])
    assert increment_ratio(np.zeros(3), d1, np.ones(3), 2, 1.0) == 0.0
    da = np.array([NEWTON_RTOL * NEWTON_FLOOR * 2.0 * 0.5, 0.0, 0.0])
    assert increment_ratio(da, d1, np.ones(3), 2, 1.0) == pytest.approx(0.5, rel=1e-9)
