"""The fixed-step time grid of a run, the one step-count and default-step rules of every
model, and the state a run continues from."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass
class State:
    """Everything needed to continue a run exactly (checkpoint/resume).

    Attributes
    ----------
    t, step
        Time and index of the step on the time grid t_k = t0 + k dt.
    d, v, a
        Displacement, velocity and the generalized-alpha acceleration (n,). In
        generalized-alpha a_k is part of the state: it does not satisfy the balance at t_k.
    dt, t0
        The time grid the state was computed on (None for a state made by hand). Resuming
        with the same step size keeps this grid exactly.
    """

    t: float
    step: int
    d: np.ndarray
    v: np.ndarray
    a: np.ndarray
    dt: float | None = None
    t0: float | None = None


def step_count(span: float, dt: float) -> int:
    """Number of steps of size about dt covering span exactly (a step may shrink, never grow):
    the one step-count rule of every model (and of the output grid)."""
    return max(1, math.ceil(span / dt - 1e-9))


STEPS_PER_PERIOD = 20     # default dt: this many steps per period of the fastest mode kept
MIN_STEPS = 200           # ... and at least this many steps per run


def default_dt(omega_max: float, t_end: float) -> float:
    """The default step when neither ``--dt`` nor the scene's ``dt`` is given: a
    twentieth of the period 2 pi / omega_max of the fastest retained mode (rad/s), at most
    t_end / 200 (and t_end / 200 when omega_max <= 0). The one default-dt rule of every
    model."""
    dt = t_end / MIN_STEPS
    if omega_max > 0:
        dt = min(dt, 2 * math.pi / omega_max / STEPS_PER_PERIOD)
    return float(dt)


@dataclass(frozen=True)
class TimeGrid:
    """The fixed-step grid t_k = origin + k h of a run over the steps first..last.

    Attributes
    ----------
    t_start, t_end
        Where the run starts (t0 or the resumed state's time) and ends.
    h, origin
        Step and the time of step 0.
    first, last
        Step indices of t_start and of the last step.
    exact_end
        Whether h divides the span exactly, so the last output time is t_end itself
        (False only when a resumed run keeps its state's grid).
    """

    t_start: float
    t_end: float
    h: float
    origin: float
    first: int
    last: int
    exact_end: bool

    def time(self, k):
        """t_k = origin + k h (scalars or arrays of k)."""
        return self.origin + k * self.h


def time_grid(t_end: float, dt: float, *, t0: float = 0.0, start: State | None = None) -> TimeGrid:
    """The time grid of a fresh run from t0, or of a run resumed from ``start``.

    The step is span / step_count(span, dt), so an integer number of steps ends on t_end;
    a resumed run whose state carries a grid with that step (within 1e-9 relative) keeps
    that grid exactly, which makes the resumed run equal the uninterrupted one.
    """
    t_start = float(t0) if start is None else float(start.t)
    span = float(t_end) - t_start
    if not span > 0:
        raise ValueError(f"t_end = {t_end} must exceed the start time {t_start}")
    m = step_count(span, dt)
    h, first = span / m, 0 if start is None else int(start.step)
    origin = t_start - first * h
    if start is not None and start.dt is not None and start.t0 is not None \
            and abs(span / m - start.dt) <= 1e-9 * start.dt:
        h, origin = float(start.dt), float(start.t0)
    return TimeGrid(t_start, float(t_end), h, origin, first, first + m, h == span / m)


def output_steps(grid: TimeGrid, every: int) -> tuple[np.ndarray, np.ndarray]:
    """Output step indices and times: the first step, multiples of ``every``, the last."""
    inner = np.arange((grid.first // every + 1) * every, grid.last, every)
    steps = np.concatenate(([grid.first], inner, [grid.last]))
    times = grid.time(steps)
    times[0] = grid.t_start
    if grid.exact_end:
        times[-1] = grid.t_end
    return steps, times


def chunk_bounds(first: int, last: int, size: int) -> list[tuple[int, int]]:
    """Steps [k_a, k_b) of each chunk: boundaries at the multiples of size from step 0."""
    edges = [first] + list(range((first // size + 1) * size, last, size)) + [last]
    return list(zip(edges[:-1], edges[1:]))
