"""The motion ``flexdyn check`` checks a dynamic frame over (FORMULATION.md section 10).

A torque-driven hinge's or a free body's motion is known only after a run. ``check`` takes
it from one of three places:

- by default, its initial state moving steadily (``carrier.initial_scene``);
- ``--run DIR``: the motion a finished run of the scene recorded in ``DIR/history.csv``,
  replayed as a prescribed frame (``carrier.recorded_scene``; ``render`` and the fields
  replay a run so too, ``carrier.replayed_scene``), after checking that DIR is a run of
  this scene (:func:`run_motion`);
- ``--omega-max W`` / ``--alpha-max A``: a bound on the frame's rates, checked before any
  run by the same definiteness rule at every state the bound allows (``check.bound_entry``):
  a hinge at any rate |theta_dot| <= W and angular acceleration |theta_ddot| <= A about
  its axis, at any angle; a free body spinning at |omega| <= W about any direction with
  |alpha| <= A about any direction, its origin in free fall (its translational
  acceleration, which the applied force and the panels set, is not bounded).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flexdyn.errors import InputError
from flexdyn.input.scene import Scene
from flexdyn.kinematics.carrier import carrier_groups, recorded_from_history, \
    recorded_scene, state_columns
from flexdyn.kinematics.motion import FreeState, active_scalars, panel_motion, with_applied
from flexdyn.models.modal_system import ReducedSystem, symmetric_lowest

# --- the motion a run recorded -------------------------------------------------------------


@dataclass
class RunMotion:
    """A run's recorded motion of the scene's dynamic frames."""

    scene: Scene             # the dynamic frames prescribed by their recorded motion
    t_end: float             # the last row every dynamic frame has
    info: dict               # what the report says of the run
    warnings: list


def _summary(directory: Path) -> dict:
    path = directory / "summary.json"
    if not path.is_file():
        raise InputError(str(directory), "not a run directory (no summary.json): give the "
                         "directory of a finished flexdyn run of this scene")
    try:
        summary = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise InputError(str(path), f"unreadable ({exc})") from None
    if not isinstance(summary, dict):
        raise InputError(str(path), "not a run's summary (no keys)")
    return summary


def _same_scene(scene: Scene, summary: dict, where: str) -> None:
    """The run's scene file, model and panels are the scene's, or an InputError."""
    from flexdyn import models

    path = summary.get("scene_path")
    if path is None or Path(path).resolve() != Path(scene.path).resolve():
        raise InputError(f"{where}: scene_path", f"a run of {path}, not of "
                         f"{Path(scene.path).resolve()}")
    model = summary.get("model")
    if model not in models.names():
        raise InputError(f"{where}: model", f"{model!r} is none of the models "
                         f"({', '.join(models.names())})")
    panels = sorted(summary.get("panels") or {})
    if panels != sorted(scene.panels):
        raise InputError(f"{where}: panels", f"the run's panels ({', '.join(panels)}) are "
                         f"not the scene's ({', '.join(sorted(scene.panels))}): the scene "
                         "changed since the run (run it again)")


def _same_load_cases(scene: Scene, summary: dict, where: str) -> None:
    """The load cases a reduced run used are the scene's (a dynamic frame's freedom and the
    prescribed motion set them): else the scene changed since the run."""
    t_end = summary.get("t_end") or scene.t_end
    for name, cases in (summary.get("load_cases") or {}).items():
        now = list(active_scalars(scene, scene.panels[name], t_end))
        if sorted(cases) != sorted(now):
            raise InputError(f"{where}: load_cases", f"panel {name}'s load cases of the run "
                             f"({', '.join(cases) or '-'}) are not the scene's "
                             f"({', '.join(now) or '-'}): the scene changed since the run "
                             "(run it again)")


def run_motion(scene: Scene, directory) -> RunMotion:
    """The scene with its dynamic frames as run ``directory`` recorded them (exit 2, one
    line, for a directory that is not a finished run of this scene)."""
    directory = Path(directory)
    if not scene.dynamic_frames:
        raise InputError("--run", "the scene has no dynamic frame: its motion is prescribed "
                         "and checked as given (drop --run)")
    summary = _summary(directory)
    where = str(directory / "summary.json")
    _same_scene(scene, summary, where)
    _same_load_cases(scene, summary, where)
    history = directory / "history.csv"
    recorded = _recorded(scene, history)
    t_end = min(float(r.t[-1]) for r in recorded.values())
    warnings = []
    if not summary.get("stable", True):
        warnings.append(f"run {directory} stopped at t = {t_end:.4g} s "
                        f"({summary.get('reason') or 'no reason recorded'}): checked over "
                        "the motion it recorded")
    if Path(scene.path).stat().st_mtime > (directory / "summary.json").stat().st_mtime:
        warnings.append(f"{scene.path} changed after run {directory}: its recorded motion is "
                        "that of the scene as it was run")
    info = {"run": str(directory), "model": summary["model"], "t_recorded": t_end,
            "rows": min(len(r.t) for r in recorded.values()), "stable": summary.get("stable")}
    return RunMotion(recorded_scene(scene, recorded), t_end, info, warnings)


def _recorded(scene: Scene, history: Path) -> dict:
    """The dynamic frames' recorded motion in ``history`` (at least two rows)."""
    from flexdyn.output import read_history

    if not history.is_file():
        raise InputError(str(history), "missing: the run recorded no history")
    try:
        columns, data = read_history(history)
    except (OSError, ValueError, StopIteration) as exc:
        raise InputError(str(history), f"unreadable ({exc or 'empty'})") from None
    missing = [c for c in state_columns(scene) if c not in columns]
    if missing:
        raise InputError(str(history), f"no column {missing[0]}: not a run of this scene's "
                         "dynamic frames")
    recorded = recorded_from_history(scene, list(columns), data)
    for name, rec in recorded.items():
        if len(rec.t) < 2 or not rec.t[-1] > rec.t[0]:
            raise InputError(str(history), f"frame {name}'s motion has {len(rec.t)} row(s): "
                             "the run stopped before it recorded any motion")
    return recorded


# --- a bound on the motion -----------------------------------------------------------------

RATES = 33          # a hinge's theta_dot over [-W, W] (K is quadratic in it)
ANGLES = 8          # a hinge's angles over a turn, where the angle matters (gravity, parents)
DIRECTIONS = 64     # a free body's spin directions (hemisphere: K is even in omega), and alpha's
TIMES = 41          # the rest of the scene over [0, t_end], where its prescribed motion moves
CHUNK = 20000       # stiffness matrices formed at once


@dataclass(frozen=True)
class Bound:
    """``--omega-max`` (rad/s) and ``--alpha-max`` (rad/s^2) of every dynamic frame."""

    omega_max: float
    alpha_max: float = 0.0

    def text(self) -> str:
        return (f"|omega| <= {self.omega_max:.4g} rad/s, |alpha| <= {self.alpha_max:.4g} "
                "rad/s^2")


def fibonacci(n: int, hemisphere: bool) -> np.ndarray:
    """(n, 3) nearly uniform unit vectors on the sphere (the upper half: ``hemisphere``)."""
    k = np.arange(n) + 0.5
    z = 1 - k / n if hemisphere else 1 - 2 * k / n
    phi = np.pi * (3 - math.sqrt(5)) * k
    r = np.sqrt(1 - z * z)
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def _axes(n: int, hemisphere: bool) -> np.ndarray:
    """The frame's own axes, then :func:`fibonacci`'s directions."""
    eye = np.eye(3) if hemisphere else np.vstack([np.eye(3), -np.eye(3)])
    return np.vstack([eye, fibonacci(n, hemisphere)])


class BoundSamples:
    """The states a bound allows a dynamic frame (rows of ``values``: a hinge's theta,
    theta_dot, theta_ddot; a free body's omega and alpha, body components) and the times of
    the rest of the scene's prescribed motion (one where it does not move; a hinge's angle
    sampled only where it matters)."""

    def __init__(self, scene: Scene, frame: str, panel, red, bound: Bound, t_end: float):
        self.scene, self.frame, self.f = scene, frame, scene.frames[frame]
        self.panel, self.red, self.free = panel, red, self.f.is_free
        self.values = _free_values(bound) if self.free else _hinge_values(self.f, bound)
        self.times = np.linspace(0.0, t_end, TIMES)
        if _constant(self.scalars(np.repeat(self.values[-1:], TIMES, 0), self.times)[1]):
            self.times = self.times[:1]
        self.angles = not self.free      # the angle matters (the blocks of ANGLES differ)
        if not self.free:
            s = self.scalars(self.values, np.zeros(len(self.values)))[1]
            if _constant(s.reshape(ANGLES, -1)):
                self.values, self.angles = self.values[:len(self.values) // ANGLES], False
        self.values = np.unique(self.values, axis=0)     # a zero bound repeats its states

    def state(self, v: np.ndarray) -> dict:
        """``frame_motion``'s states of the frame at the sample values v (rows)."""
        if not self.free:
            return {self.frame: (v[:, 0], v[:, 1], v[:, 2])}
        nt = len(v)
        R = np.broadcast_to(self.f.rotation, (nt, 3, 3))
        g_b = np.broadcast_to(self.f.rotation.T @ self.scene.gravity, (nt, 3))
        # V = 0, dV/dt = g_B: the origin in free fall (a_O = dV/dt + omega x V - g_B = 0)
        return {self.frame: FreeState(R, np.broadcast_to(self.f.origin, (nt, 3)), v[:, :3],
                                      v[:, 3:], np.zeros((nt, 3)), g_b)}

    def scalars(self, v: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The panel's omega and motion scalars (then its applied loads' time functions,
        ``ReducedSystem.motion_scalars``) with the frame in the states v at times t."""
        return with_applied(panel_motion(self.scene, self.panel, t, self.state(v)),
                            self.panel, self.red.applied_names, t)

    def pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """Every (state row, time) sampled."""
        rows = np.arange(len(self.values))
        return np.tile(rows, len(self.times)), np.repeat(self.times, len(rows))

    def describe(self, row: int, t: float) -> dict:
        v = self.values[row]
        out = ({"omega": v[:3].tolist(), "alpha": v[3:].tolist()} if self.free else
               {"theta": float(v[0]), "theta_dot": float(v[1]), "theta_ddot": float(v[2])})
        return dict(out, t=float(t))

    def text(self, row: int) -> str:
        v = self.values[row]
        if self.free:
            return (f"omega = [{', '.join(f'{x + 0.0:.3g}' for x in v[:3])}] rad/s, alpha = "
                    f"[{', '.join(f'{x + 0.0:.3g}' for x in v[3:])}] rad/s^2")
        angle = f"theta = {v[0]:.4g} rad, " if self.angles else ""
        return f"{angle}theta_dot = {v[1]:.4g} rad/s, theta_ddot = {v[2]:.4g} rad/s^2"


def _constant(s: np.ndarray) -> bool:
    """Whether the rows of s are equal to round-off."""
    scale = np.abs(s).max()
    return bool(np.ptp(s, axis=0).max() <= 1e-12 * scale) if scale > 0 else True


def _hinge_values(f, bound: Bound) -> np.ndarray:
    """A hinge's (theta, theta_dot, theta_ddot) samples: every angle, rate and acceleration
    of the bound (the grid's corners included: K is linear in theta_ddot)."""
    accs = [0.0] if bound.alpha_max == 0 else [-bound.alpha_max, 0.0, bound.alpha_max]
    rates = np.linspace(-bound.omega_max, bound.omega_max, RATES)
    angles = f.hinge.theta0 + 2 * np.pi * np.arange(ANGLES) / ANGLES
    grid = np.meshgrid(angles, rates, accs, indexing="ij")
    return np.column_stack([g.ravel() for g in grid])


def _free_values(bound: Bound) -> np.ndarray:
    """A free body's (omega, alpha) samples: at rest and at |omega| = W about every
    direction, each with alpha = 0 and |alpha| = A about every direction."""
    spins = np.vstack([np.zeros(3), bound.omega_max * _axes(DIRECTIONS, True)])
    alphas = np.zeros((1, 3)) if bound.alpha_max == 0 else np.vstack(
        [np.zeros(3), bound.alpha_max * _axes(DIRECTIONS, False)])
    return np.hstack([np.repeat(spins, len(alphas), 0), np.tile(alphas, (len(spins), 1))])


def lowest(samples: BoundSamples, with_kg: bool) -> dict:
    """The lowest eigenvalue of the symmetric effective stiffness over the samples, the
    state and time it is at and the mode most involved."""
    system = ReducedSystem(samples.red, samples.scene, samples.panel, with_kg)
    rows, times = samples.pairs()
    best = (np.inf, 0, 0.0, 0)
    for k in range(0, len(rows), CHUNK):
        r, t = rows[k:k + CHUNK], times[k:k + CHUNK]
        K = system.operators(*samples.scalars(samples.values[r], t))[1]
        low, i, mode = symmetric_lowest(K)
        if low[i] < best[0]:
            best = (float(low[i]), int(r[i]), float(t[i]), mode)
    return {"min_eigenvalue": best[0], "state": samples.describe(best[1], best[2]),
            "state_text": samples.text(best[1]), "mode": best[3]}


def spin_axes(samples: BoundSamples) -> np.ndarray:
    """(k, 3) the axes, in panel components, about which a unit rate of the frame alone
    turns the panel at t = 0 (the rest of the scene's rates taken out): a hinge's axis, a
    free body's sampled directions."""
    if samples.free:
        dirs = _axes(DIRECTIONS, True)
        values = np.hstack([np.vstack([np.zeros((1, 3)), dirs]), np.zeros((len(dirs) + 1, 3))])
    else:
        theta0 = samples.f.hinge.theta0
        values = np.array([[theta0, 0.0, 0.0], [theta0, 1.0, 0.0]])
    omega = samples.scalars(values, np.zeros(len(values)))[0]
    return omega[1:] - omega[0]


def carrier_of(scene: Scene, panel: str) -> str | None:
    """The dynamic frame carrying the panel (one per frame tree), or None."""
    return next((g.frame for g in carrier_groups(scene) if panel in g.panels), None)
