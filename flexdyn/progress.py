"""One-line progress on a terminal (stderr), silent under --quiet, off a terminal and on
MPI ranks other than 0."""

from __future__ import annotations

import sys
import time


def _shown(enabled: bool) -> bool:
    """The one rule: asked for, on a terminal, on rank 0."""
    from flexdyn.output import world

    return enabled and sys.stderr.isatty() and world().rank == 0


class Stage:
    """``with Stage("offline", total, enabled) as s: s.step("panel plate1")``."""

    def __init__(self, label: str, total: int, enabled: bool = True):
        self.label, self.total, self.done = label, total, 0
        self.enabled = _shown(enabled)
        self.t0 = time.perf_counter()

    def step(self, what: str) -> None:
        self.done += 1
        if self.enabled:
            elapsed = time.perf_counter() - self.t0
            sys.stderr.write(f"\r\033[K{self.label} [{self.done}/{self.total}] {what} "
                             f"({elapsed:.1f} s)")
            sys.stderr.flush()

    def __enter__(self) -> "Stage":
        return self

    def __exit__(self, *exc) -> None:
        if self.enabled:
            sys.stderr.write("\r\033[K")
            sys.stderr.flush()


class TimeProgress:
    """A time-stepping run's progress: ``begin(t0)``, ``update(t)`` per step (at most twice
    a second on screen: time, steps per second, time left), ``end()``."""

    def __init__(self, enabled: bool, t_end: float):
        self.enabled = _shown(enabled)
        self.t_end, self.t0 = t_end, 0.0
        self.start = time.perf_counter()
        self.last = 0.0
        self.steps = 0

    def begin(self, t0: float) -> None:
        self.t0 = t0
        self.start = time.perf_counter()

    def update(self, t: float, force: bool = False) -> None:
        self.steps += 1
        if not self.enabled:
            return
        now = time.perf_counter()
        if not force and now - self.last < 0.5:
            return
        self.last = now
        elapsed = now - self.start
        rate = self.steps / elapsed if elapsed > 0 else 0.0
        remaining = (self.t_end - t) / max(t - self.t0, 1e-300) * elapsed if t > self.t0 else 0
        sys.stderr.write(f"\r\033[Kt = {t:.4g} / {self.t_end:.4g} s, {rate:.1f} steps/s, "
                         f"~{remaining:.0f} s left")
        sys.stderr.flush()

    def end(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()
