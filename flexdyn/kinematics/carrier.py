"""A carrier that answers back (FORMULATION.md section 10): frames whose hinge is driven by
a torque, the panels each couples, and the motion a run records.

A torque-driven hinge's angle theta(t) is an unknown of the run. Its group is the frame and
every panel in its subtree (their loads pass through its hinge); the panels elsewhere keep
their prescribed motion. After the run the recorded theta, theta_dot, theta_ddot on the
output grid make the hinge prescribed again (:class:`RecordedAngle`, :func:`recorded_scene`),
so the clamp loads, drive torques, fields, pictures and reports read the motion actually run
through the same code as a prescribed one.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from flexdyn.input.scene import GROUND, Scene


def under(scene: Scene, frame: str, name: str) -> bool:
    """Whether frame ``name`` is ``frame`` or one of its descendants."""
    while name != GROUND:
        if name == frame:
            return True
        name = scene.frames[name].parent
    return False


@dataclass(frozen=True)
class CarrierGroup:
    """A torque-driven frame and the panels it carries (in scene order)."""

    frame: str
    panels: tuple


def carrier_groups(scene: Scene) -> list[CarrierGroup]:
    """One group per torque-driven frame."""
    return [CarrierGroup(f, tuple(p for p, panel in scene.panels.items()
                                  if under(scene, f, panel.frame)))
            for f in scene.dynamic_frames]


def coupled_panels(scene: Scene) -> set:
    """The panels whose motion is not prescribed."""
    return {p for g in carrier_groups(scene) for p in g.panels}


# --- the recorded motion -------------------------------------------------------------------

# quintic Hermite: power coefficients in s of the basis of (y0, h y0', h^2 y0'', y1, h y1',
# h^2 y1'') on [0, 1]
_QUINTIC = np.array([
    [1, 0, 0, -10, 15, -6],
    [0, 1, 0, -6, 8, -3],
    [0, 0, 0.5, -1.5, 1.5, -0.5],
    [0, 0, 0, 10, -15, 6],
    [0, 0, 0, -4, 7, -3],
    [0, 0, 0, 0.5, -1, 0.5],
])


class RecordedAngle:
    """A hinge angle given by samples of theta, theta_dot, theta_ddot: the quintic Hermite
    interpolant through them (exact at the samples, C2 between); the interface of a
    prescribed ``expr.Expr`` (``derivatives``, ``value``, ``is_constant``)."""

    text = "recorded"

    def __init__(self, t: np.ndarray, theta: np.ndarray, rate: np.ndarray, acc: np.ndarray):
        self.t = np.asarray(t, float)
        self.samples = np.column_stack([theta, rate, acc]).astype(float)

    def derivatives(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = np.asarray(t, float)
        if len(self.t) == 1:
            y = self.samples[0]
            return tuple(np.full(t.shape, y[k]) for k in range(3))
        i = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, len(self.t) - 2)
        h = self.t[i + 1] - self.t[i]
        s = (t - self.t[i]) / h
        y0, y1 = self.samples[i], self.samples[i + 1]
        ends = np.stack([y0[..., 0], h * y0[..., 1], h * h * y0[..., 2],
                         y1[..., 0], h * y1[..., 1], h * h * y1[..., 2]], axis=-1)
        c = ends @ _QUINTIC                              # (..., 6) powers of s
        powers = np.stack([s ** k for k in range(6)], axis=-1)
        d1 = np.stack([k * s ** max(k - 1, 0) for k in range(6)], axis=-1)
        d2 = np.stack([k * (k - 1) * s ** max(k - 2, 0) for k in range(6)], axis=-1)
        return ((c * powers).sum(-1), (c * d1).sum(-1) / h, (c * d2).sum(-1) / (h * h))

    def value(self, t) -> np.ndarray:
        return self.derivatives(t)[0]

    def is_constant(self) -> bool:
        return False


def applied_torques(scene: Scene, recorded: dict) -> np.ndarray:
    """(rows, frames) the applied torques tau(t, theta, theta_dot) along the recorded motion
    (the scene's driven hinges, before :func:`recorded_scene`)."""
    return np.column_stack([scene.frames[f].hinge.torque.partials(t, th, thd)[0]
                            for f, (t, th, thd, _) in recorded.items()]) if recorded else None


def recorded_scene(scene: Scene, recorded: dict) -> Scene:
    """The scene with each driven hinge in ``recorded`` (frame -> (t, theta, theta_dot,
    theta_ddot)) prescribed by its :class:`RecordedAngle`."""
    if not recorded:
        return scene
    frames = dict(scene.frames)
    for name, (t, th, thd, thdd) in recorded.items():
        hinge = dataclasses.replace(frames[name].hinge, angle=RecordedAngle(t, th, thd, thdd),
                                    rate=None, torque=None)
        frames[name] = dataclasses.replace(frames[name], hinge=hinge)
    return dataclasses.replace(scene, frames=frames)


STATE_COLUMNS = ("theta", "theta_dot", "theta_ddot")


def state_columns(frames) -> list[str]:
    """``FRAME.theta``, ``.theta_dot``, ``.theta_ddot`` of each driven frame."""
    return [f"{f}.{c}" for f in frames for c in STATE_COLUMNS]


def state_block(recorded: dict, t: np.ndarray) -> np.ndarray:
    """(nt, 3 per frame) the recorded hinge states at the times t (NaN beyond the run)."""
    blocks = []
    for _, (tr, th, thd, thdd) in recorded.items():
        values = np.column_stack(RecordedAngle(tr, th, thd, thdd).derivatives(t))
        values[np.asarray(t) > tr[-1] * (1 + 1e-12)] = np.nan
        blocks.append(values)
    return np.hstack(blocks) if blocks else np.zeros((len(t), 0))


def recorded_from_history(scene: Scene, columns: list, data: np.ndarray) -> dict:
    """The driven hinges' recorded motion (frame -> samples) from a run's ``history.csv``
    (its ``FRAME.theta...`` columns, rows where they are finite)."""
    from flexdyn.errors import InputError

    recorded = {}
    for frame in scene.dynamic_frames:
        names = [f"{frame}.{c}" for c in STATE_COLUMNS]
        if not set(names) <= set(columns):
            raise InputError(f"{frame}.theta", "the run's history has no recorded motion of "
                             "this torque-driven hinge (a run of another scene?)")
        block = data[:, [0] + [columns.index(c) + 1 for c in names]]   # data[:, 0] is t
        block = block[np.isfinite(block).all(axis=1)]
        recorded[frame] = tuple(block.T)
    return recorded


def replayed_scene(scene: Scene, directory) -> Scene:
    """The scene of a run directory with its driven hinges as they were run."""
    if not scene.dynamic_frames:
        return scene
    from pathlib import Path

    from flexdyn.output import read_history

    columns, data = read_history(Path(directory) / "history.csv")
    return recorded_scene(scene, recorded_from_history(scene, list(columns), data))


def initial_scene(scene: Scene, t_end: float) -> Scene:
    """The scene with each driven hinge turning steadily at its initial rate from theta0:
    the motion a report made before any run (``flexdyn check``) can assume."""
    recorded = {}
    for frame in scene.dynamic_frames:
        h = scene.frames[frame].hinge
        t = np.array([0.0, max(t_end, 1e-9)])
        recorded[frame] = (t, h.theta0 + h.theta_dot0 * t, np.full(2, h.theta_dot0),
                           np.zeros(2))
    return recorded_scene(scene, recorded)
