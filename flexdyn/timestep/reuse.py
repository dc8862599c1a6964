"""When a modified Newton refreshes its Jacobian: the one rule of the full model's steps
(:mod:`flexdyn.fem.newton`), of the coupled steps of a carrier that answers back
(:mod:`flexdyn.timestep.coupled`, its compiled copy ``models.hinge_loop``) and of the full
model's bordered steps under such a carrier (``models.full_carrier``).

A Newton kept on an old Jacobian converges linearly: each increment is about the ratio
||du_k|| / ||du_k-1|| of the one before. The Jacobian is refreshed when that ratio exceeds
``max_ratio`` (the iteration contracts too slowly, or not at all), when ``after``
iterations have been taken on it, or when the ratio observed predicts that the increment
falls below the tolerance only after more than ``after`` iterations on it. Each solver sets
the two numbers by what its Jacobian costs against an iteration. Both functions are compiled
kernels, callable from the compiled loops (``models.hinge_loop``) and from Python.
"""

from __future__ import annotations

import math

from flexdyn.timestep.jit import kernel


@kernel
def iterations_left(du_norm: float, tol: float, ratio: float) -> float:
    """Iterations still needed at the contraction ``ratio`` (linear convergence) for the
    increment to fall from ``du_norm`` below ``tol``; 0 before a ratio is known."""
    if ratio <= 0.0:
        return 0.0
    if ratio >= 1.0:
        return math.inf
    return float(math.ceil(math.log(tol / du_norm) / math.log(ratio)))


@kernel
def refresh_due(du_norm: float, previous: float, tol: float, on_jacobian: int,
                max_ratio: float, after: int) -> bool:
    """Whether to refresh the Jacobian after an increment ``du_norm`` (``previous``: the one
    before on the same Jacobian, 0 after a refresh), ``on_jacobian`` iterations having been
    taken on it (module docstring)."""
    ratio = du_norm / previous if previous > 0.0 else 0.0
    return (ratio > max_ratio or on_jacobian >= after
            or on_jacobian + iterations_left(du_norm, tol, ratio) > after)
