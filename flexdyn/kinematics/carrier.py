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
    """A dynamic frame and the panels it carries (in scene order)."""

    frame: str
    panels: tuple


def carrier_groups(scene: Scene) -> list[CarrierGroup]:
    """One group per dynamic frame (a torque-driven hinge or a free body)."""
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
    """A quantity given by samples of its value, rate and (optionally) second rate: the
    quintic Hermite interpolant through them (cubic without the second rate; exact at the
    samples); the interface of a prescribed ``expr.Expr`` (``derivatives``, ``value``,
    ``is_constant``), so that a recorded hinge angle or body rate replays as a prescribed
    one."""

    text = "recorded"

    def __init__(self, t: np.ndarray, value: np.ndarray, rate: np.ndarray,
                 acc: np.ndarray | None = None):
        self.t = np.asarray(t, float)
        self.cubic = acc is None
        acc = np.zeros_like(np.asarray(value, float)) if acc is None else acc
        self.samples = np.column_stack([value, rate, acc]).astype(float)

    def derivatives(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = np.asarray(t, float)
        if len(self.t) == 1:
            y = self.samples[0]
            return tuple(np.full(t.shape, y[k]) for k in range(3))
        i = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, len(self.t) - 2)
        h = self.t[i + 1] - self.t[i]
        s = (t - self.t[i]) / h
        y0, y1 = self.samples[i], self.samples[i + 1]
        if self.cubic:
            ends = np.stack([y0[..., 0], h * y0[..., 1], y1[..., 0], h * y1[..., 1]], axis=-1)
            c = ends @ _CUBIC
        else:
            ends = np.stack([y0[..., 0], h * y0[..., 1], h * h * y0[..., 2],
                             y1[..., 0], h * y1[..., 1], h * h * y1[..., 2]], axis=-1)
            c = ends @ _QUINTIC                          # (..., 6) powers of s
        k = np.arange(c.shape[-1])
        sk = s[..., None] ** k
        d1 = k * s[..., None] ** np.maximum(k - 1, 0)
        d2 = k * (k - 1) * s[..., None] ** np.maximum(k - 2, 0)
        return ((c * sk).sum(-1), (c * d1).sum(-1) / h, (c * d2).sum(-1) / (h * h))

    def value(self, t) -> np.ndarray:
        return self.derivatives(t)[0]

    def is_constant(self) -> bool:
        return False


_CUBIC = np.array([[1, 0, -3, 2], [0, 1, -2, 1], [0, 0, 3, -2], [0, 0, -1, 1]], float)


# --- what a run records of its dynamic frames ----------------------------------------------

HINGE_COLUMNS = ("theta", "theta_dot", "theta_ddot")
FREE_COLUMNS = ("omega1", "omega2", "omega3", "alpha1", "alpha2", "alpha3",
                "q0", "q1", "q2", "q3", "x1", "x2", "x3",
                "v1", "v2", "v3", "vdot1", "vdot2", "vdot3")


@dataclass
class Recorded:
    """A dynamic frame's motion on a run's output rows: t and the columns of its kind
    (:data:`HINGE_COLUMNS`: the hinge's state; :data:`FREE_COLUMNS`: a free body's omega,
    its rate, the attitude quaternion (body to ground), the origin's ground position, its
    velocity V and dV/dt in body components)."""

    t: np.ndarray
    values: np.ndarray       # (rows, columns)
    free: bool

    @property
    def names(self) -> tuple:
        return FREE_COLUMNS if self.free else HINGE_COLUMNS

    def column(self, name: str) -> np.ndarray:
        return self.values[:, self.names.index(name)]


def quaternion(R: np.ndarray) -> np.ndarray:
    """The unit quaternion (q0 >= 0, vector part) of a rotation matrix (Shepperd 1978)."""
    m = np.asarray(R, float)
    tr = np.trace(m)
    w = np.array([tr, m[0, 0], m[1, 1], m[2, 2]])
    k = int(np.argmax(w))
    if k == 0:
        q = np.array([1 + tr, m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])
    else:
        i, j, l = k - 1, k % 3, (k + 1) % 3
        q = np.empty(4)
        q[0] = m[l, j] - m[j, l]
        q[1 + i] = 1 + 2 * m[i, i] - tr
        q[1 + j] = m[j, i] + m[i, j]
        q[1 + l] = m[l, i] + m[i, l]
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def record_row(record: tuple) -> np.ndarray:
    """The state columns' values of one record of a frame's coordinates
    (``carrier_equations``: (t, theta, theta_dot, theta_ddot) or (t, R, x, omega, alpha,
    V, dV/dt))."""
    if len(record) == 4:
        return np.array(record[1:], float)
    _, R, x, w, al, v, vd = record
    return np.concatenate([w, al, quaternion(R), x, v, vd])


def recorded_motion(carrier, records: list) -> Recorded:
    """A frame's :class:`Recorded` from its coordinates' records."""
    t = np.array([r[0] for r in records])
    free = carrier.size == 6
    width = len(FREE_COLUMNS if free else HINGE_COLUMNS)
    return Recorded(t, np.array([record_row(r) for r in records]).reshape(len(t), width), free)


def _replayed_frame(frame, rec: Recorded):
    """The frame prescribed by its recorded motion."""
    if not rec.free:
        hinge = dataclasses.replace(frame.hinge, angle=RecordedAngle(rec.t, *rec.values.T),
                                    rate=None, torque=None)
        return dataclasses.replace(frame, hinge=hinge)
    return dataclasses.replace(frame, free=None, recorded=RecordedPose(rec))


class RecordedPose:
    """A free body's recorded motion at any time: omega and V by cubic Hermite interpolation
    of their samples and rates, the attitude by normalized linear interpolation of the
    recorded quaternions and the position linearly (both exact at the samples, where the
    reports read them)."""

    def __init__(self, rec: Recorded):
        self.rec = rec
        self.omega = [RecordedAngle(rec.t, rec.column(f"omega{k}"), rec.column(f"alpha{k}"))
                      for k in (1, 2, 3)]
        self.velocity = [RecordedAngle(rec.t, rec.column(f"v{k}"), rec.column(f"vdot{k}"))
                         for k in (1, 2, 3)]

    def state(self, t: np.ndarray):
        from flexdyn.kinematics.motion import FreeState

        t = np.asarray(t, float)
        w = [e.derivatives(t) for e in self.omega]
        v = [e.derivatives(t) for e in self.velocity]
        q = np.column_stack([np.interp(t, self.rec.t, self.rec.column(f"q{k}"))
                             for k in range(4)])
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        x = np.column_stack([np.interp(t, self.rec.t, self.rec.column(f"x{k}"))
                             for k in (1, 2, 3)])
        return FreeState(rotation_of(q), x, np.column_stack([d[0] for d in w]),
                         np.column_stack([d[1] for d in w]), np.column_stack([d[0] for d in v]),
                         np.column_stack([d[1] for d in v]))


def rotation_of(q: np.ndarray) -> np.ndarray:
    """(nt, 3, 3) rotation matrices of unit quaternions (nt, 4) (scalar first)."""
    w, x, y, z = np.asarray(q, float).T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)],
        axis=1)


def recorded_scene(scene: Scene, recorded: dict) -> Scene:
    """The scene with each dynamic frame in ``recorded`` (frame -> :class:`Recorded`)
    prescribed by its recorded motion (a free body's attitude then follows from its
    recorded omega, ``motion.attitude``)."""
    if not recorded:
        return scene
    frames = dict(scene.frames)
    for name, rec in recorded.items():
        frames[name] = _replayed_frame(frames[name], rec)
    return dataclasses.replace(scene, frames=frames)


def applied_loads(scene: Scene, recorded: dict) -> np.ndarray | None:
    """(rows, frames) the magnitude of what is applied to each dynamic frame along the
    recorded motion: a hinge's tau(t, theta, theta_dot), a free body's |F| + |T| (the scene
    before :func:`recorded_scene`)."""
    if not recorded:
        return None
    columns = []
    for name, rec in recorded.items():
        f = scene.frames[name]
        if rec.free:
            F = np.column_stack([e.value(rec.t) for e in f.free.force])
            T = np.column_stack([e.value(rec.t) for e in f.free.torque])
            columns.append(np.linalg.norm(F, axis=1) + np.linalg.norm(T, axis=1))
        else:
            th, thd = rec.column("theta"), rec.column("theta_dot")
            columns.append(f.hinge.torque.partials(rec.t, th, thd)[0])
    return np.column_stack(columns)


def state_columns(scene: Scene, frames=None) -> list[str]:
    """``FRAME.theta, .theta_dot, .theta_ddot`` of each torque-driven hinge and
    ``FRAME.omega1...`` (:data:`FREE_COLUMNS`) of each free body."""
    frames = scene.dynamic_frames if frames is None else frames
    return [f"{f}.{c}" for f in frames
            for c in (FREE_COLUMNS if scene.frames[f].is_free else HINGE_COLUMNS)]


def state_block(recorded: dict, t: np.ndarray) -> np.ndarray:
    """(nt, columns) the recorded states at the times t (the recorded rows; linear between
    them; NaN beyond the run)."""
    t = np.asarray(t, float)
    blocks = []
    for rec in recorded.values():
        values = np.column_stack([np.interp(t, rec.t, col) for col in rec.values.T])
        values[t > rec.t[-1] * (1 + 1e-12)] = np.nan
        blocks.append(values)
    return np.hstack(blocks) if blocks else np.zeros((len(t), 0))


def recorded_from_history(scene: Scene, columns: list, data: np.ndarray) -> dict:
    """The dynamic frames' :class:`Recorded` motion from a run's ``history.csv`` (their
    state columns, rows where they are finite)."""
    from flexdyn.errors import InputError

    recorded = {}
    for frame in scene.dynamic_frames:
        names = state_columns(scene, [frame])
        if not set(names) <= set(columns):
            raise InputError(f"{frame}", "the run's history has no recorded motion of this "
                             "dynamic frame (a run of another scene?)")
        block = data[:, [0] + [columns.index(c) + 1 for c in names]]   # data[:, 0] is t
        block = block[np.isfinite(block).all(axis=1)]
        recorded[frame] = Recorded(block[:, 0], block[:, 1:], scene.frames[frame].is_free)
    return recorded


def replayed_scene(scene: Scene, directory) -> Scene:
    """The scene of a run directory with its dynamic frames as they were run."""
    if not scene.dynamic_frames:
        return scene
    from pathlib import Path

    from flexdyn.output import read_history

    columns, data = read_history(Path(directory) / "history.csv")
    return recorded_scene(scene, recorded_from_history(scene, list(columns), data))


def initial_scene(scene: Scene, t_end: float) -> Scene:
    """The scene with each dynamic frame moving steadily from its initial state (a hinge
    turning at theta_dot0 from theta0, a free body at omega0, velocity0): the motion a
    report made before any run (``flexdyn check``) can assume."""
    recorded = {}
    t = np.array([0.0, max(t_end, 1e-9)])
    for name in scene.dynamic_frames:
        f = scene.frames[name]
        if f.is_free:
            row = np.concatenate([f.free.omega0, np.zeros(3), quaternion(f.rotation), f.origin,
                                  f.free.velocity0, np.zeros(3)])
            recorded[name] = Recorded(t, np.array([row, row]), True)
        else:
            h = f.hinge
            recorded[name] = Recorded(t, np.column_stack([h.theta0 + h.theta_dot0 * t,
                                                          np.full(2, h.theta_dot0),
                                                          np.zeros(2)]), False)
    return recorded_scene(scene, recorded)
