"""The one error control of every model (FORMULATION.md section 9).

- Estimate: the local error of a generalized-alpha step h, by the predictor-corrector
  difference of Zienkiewicz & Xie (1991), e = h^2 (beta - 1/6) (a_{k+1} - a_k).
- Norm: the mass norm of the response, ``||q||_2`` in mass-normalized coordinates (the
  reduced models' modes or basis), the same norm of the field's part in the panel's lowest
  modes in the full model; e and the response are measured alike.
- Tolerance rule: ``||e|| <= (atol + rtol * peak) * h / span`` with ``peak`` the largest
  response so far and span the run's length: an error per unit step, so that the local
  errors of a whole run add up to about rtol times the peak response. ``rtol`` means the
  same in every model: a global error of about rtol relative to the response (at most:
  errors that damping removes do not add up). ``atol`` defaults to
  :func:`default_atol` in every model.
- Controller: the ratio r = ||e|| / tolerance (~ h^2) accepts a step at r <= 1; the next
  step is h safety r_k^-0.35 r_{k-1}^0.2 (PI control, Gustafsson 1991) within
  [0.2 h, 2 h]; a rejected step is redone at h max(0.2, safety r^-1/2).

Every function here is a compiled kernel, callable from the compiled loops and from Python.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flexdyn.timestep.jit import kernel

GROWTH = 2.0       # largest growth of the step from one step to the next
SHRINK = 0.2       # largest shrink
SAFETY = 0.9
K_NOW, K_BEFORE = 0.35, 0.2   # PI exponents of r_k and r_{k-1} (Gustafsson 1991)
ORDER = 2.0        # r ~ h^ORDER: local error ~ h^3 against a tolerance ~ h


ATOL_LENGTHS = 1e-3   # default atol: rtol times this fraction of the panel's length


ATOL_CARRIER = 1e-3  # a carrier's atol: rtol times this fraction of sqrt(its largest inertia)


def carrier_atol(rtol: float, inertia: np.ndarray) -> float:
    """The error control's atol of a dynamic frame's coordinates, in every model: rtol times
    ATOL_CARRIER times the square root of the largest of its k inertias (the diagonal of
    the carrier's block of dR/da at rest: its coordinates' scale in the models' norm)."""
    return rtol * ATOL_CARRIER * float(np.sqrt(np.abs(inertia)).max())


def newton_noise(beta: float, increment: float) -> float:
    """What a converged Newton's last increment ||du|| leaves in the local error estimate,
    4 |1 - 1/(6 beta)| ||du||: a tolerance below it cannot be met (the full model's steps,
    alone and under a dynamic frame, raise theirs to it)."""
    return 4.0 * abs(1 - 1 / (6 * beta)) * increment


def default_atol(rtol: float, length: float, mode_peak: float) -> float:
    """The default absolute tolerance of every model, in the norm's units (mass-normalized
    coordinates): rtol times the coordinate of a mode whose largest displacement is 1e-3 of
    the panel's length (``mode_peak``: the largest |phi_i| of the mass-normalized modes)."""
    return rtol * ATOL_LENGTHS * length / max(mode_peak, 1e-300)


@kernel
def local_error(h, beta, da_norm):  # pragma: no cover - compiled by numba
    """||e|| = h^2 |beta - 1/6| ||a_{k+1} - a_k|| (Zienkiewicz & Xie 1991)."""
    return h * h * abs(beta - 1.0 / 6.0) * da_norm


@kernel
def tolerance(rtol, atol, peak, h, span):  # pragma: no cover - compiled by numba
    """The tolerance of a step h: (atol + rtol peak) h / span (module docstring)."""
    return (atol + rtol * peak) * h / span


@kernel
def error_ratio(err, tol):  # pragma: no cover - compiled by numba
    """r = err / tol (0 for no error, inf for an error against a zero tolerance)."""
    if tol > 0:
        return err / tol
    return 0.0 if err == 0 else math.inf


@kernel
def retry_factor(r):  # pragma: no cover - compiled by numba
    """The factor on a rejected step (r > 1): max(0.2, safety r^-1/2)."""
    return max(SHRINK, SAFETY / math.sqrt(r))


@kernel
def next_factor(r, r_prev, growth):  # pragma: no cover - compiled by numba
    """The factor on the step after an accepted one: PI control, within [0.2, growth]."""
    factor = SAFETY * max(r, 1e-10) ** (-K_NOW) * max(r_prev, 1e-10) ** K_BEFORE
    return min(growth, max(SHRINK, factor))


@dataclass(frozen=True)
class ErrorControl:
    """Tolerances and step bounds of an error-controlled run: ``rtol`` (module docstring),
    ``atol`` in the units of the response (None: the model's default), ``dt_min``, ``dt_max``
    (None: the model's default)."""

    rtol: float
    atol: float | None = None
    dt_min: float | None = None
    dt_max: float | None = None

    def check(self) -> None:
        """One ValueError naming the bad argument."""
        if not (math.isfinite(self.rtol) and self.rtol > 0):
            raise ValueError(f"rtol must be positive and finite, got {self.rtol}")
        if self.atol is not None and not (math.isfinite(self.atol) and self.atol >= 0):
            raise ValueError(f"atol must be >= 0 and finite, got {self.atol}")
        for name in ("dt_min", "dt_max"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive and finite, got {value}")
        if self.dt_min is not None and self.dt_max is not None and self.dt_min > self.dt_max:
            raise ValueError(f"dt_min = {self.dt_min} exceeds dt_max = {self.dt_max}")
