"""Discretization error from a sequence of refined meshes (FORMULATION.md section 11).

A quantity v computed on meshes of size h, h/r, h/r^2, ... behaves, once the meshes are
fine enough to be in the asymptotic range, as v(h) = v_inf + C h^p. Three levels give the
observed order and the extrapolated value (Richardson extrapolation):

    p     = log_r(|v1 - v0| / |v2 - v1|)
    v_inf = v2 + (v2 - v1) / (r^p - 1)

and each level's estimated discretization error |v_k - v_inf| / |v_inf|. A sequence is
asymptotic only if its differences keep one sign (monotone) and shrink; otherwise
extrapolating it means nothing and no value is given.

Pure numpy: no finite elements, no runs (:mod:`flexdyn.reports.converge` runs the levels).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Sequence

import numpy as np

RATIO = 2.0   # refinement ratio between levels: h_k = h_0 / 2^k


@dataclass(frozen=True)
class Estimate:
    """The convergence of one quantity over the levels (coarsest first).

    Attributes
    ----------
    values
        The quantity on each level.
    differences
        v_{k+1} - v_k.
    asymptotic
        Monotone with shrinking differences, over three levels or more.
    reason
        Why it is not asymptotic (or, for two levels, why there is no order); "" if it is.
    order
        Observed order p of the finest three levels, or None.
    extrapolated
        Richardson's v_inf, or None.
    errors
        Per level |v_k - v_inf| / |v_inf| (None where there is no v_inf or it is 0).
    """

    values: tuple[float, ...]
    differences: tuple[float, ...]
    asymptotic: bool
    reason: str
    order: float | None = None
    extrapolated: float | None = None
    errors: tuple[float | None, ...] | None = None

    def to_json(self) -> dict:
        return asdict(self)


def observed_order(v0: float, v1: float, v2: float, ratio: float = RATIO) -> float:
    """p = log_r(|v1 - v0| / |v2 - v1|) of three successive levels (coarsest first)."""
    return math.log(abs(v1 - v0) / abs(v2 - v1)) / math.log(ratio)


def richardson(v1: float, v2: float, order: float, ratio: float = RATIO) -> float:
    """v_inf = v2 + (v2 - v1) / (r^p - 1): the finest two levels extrapolated to h = 0."""
    return v2 + (v2 - v1) / (ratio ** order - 1.0)


def relative_errors(values: Sequence[float], extrapolated: float) -> tuple[float | None, ...]:
    """|v_k - v_inf| / |v_inf| per level (None throughout if v_inf is 0)."""
    if extrapolated == 0:
        return tuple(None for _ in values)
    return tuple(abs(v - extrapolated) / abs(extrapolated) for v in values)


def not_asymptotic(differences: Sequence[float], scale: float) -> str:
    """Why a sequence with these successive differences is not in the asymptotic range
    ("" if it is): a difference that is zero (at round-off, relative to ``scale``),
    changes sign, or does not shrink."""
    d = np.asarray(differences, dtype=float)
    if np.any(np.abs(d) <= 1e-14 * scale):
        return "no change between two levels (at round-off)"
    if np.any(np.sign(d[1:]) != np.sign(d[:-1])):
        return "not monotone (the differences change sign)"
    if np.any(np.abs(d[1:]) >= np.abs(d[:-1])):
        return "the differences do not shrink"
    return ""


def estimate(values: Sequence[float], ratio: float = RATIO) -> Estimate:
    """The convergence of one quantity computed on levels refined by ``ratio`` (coarsest
    first, at least two).

    With three levels or more the whole sequence must be asymptotic (:func:`not_asymptotic`);
    the order and the extrapolated value come from the finest three. With two levels only
    the difference is given. A non-finite value (a failed level) is not asymptotic.
    """
    v = tuple(float(x) for x in values)
    if len(v) < 2:
        raise ValueError(f"a convergence estimate needs at least two levels, got {len(v)}")
    d = tuple(b - a for a, b in zip(v[:-1], v[1:]))
    if not all(math.isfinite(x) for x in v):
        return Estimate(v, d, False, "a level has no finite value")
    if len(v) == 2:
        return Estimate(v, d, False, "two levels: a difference, no order")
    reason = not_asymptotic(d, max(abs(x) for x in v))
    if reason:
        return Estimate(v, d, False, reason)
    p = observed_order(*v[-3:], ratio=ratio)
    v_inf = richardson(v[-2], v[-1], p, ratio=ratio)
    return Estimate(v, d, True, "", p, v_inf, relative_errors(v, v_inf))


def l2_norm(t: np.ndarray, u: np.ndarray) -> float:
    """||u|| = sqrt(int u^2 dt) by the trapezoidal rule (FORMULATION.md section 6)."""
    return float(np.sqrt(np.trapz(np.asarray(u) ** 2, np.asarray(t))))
