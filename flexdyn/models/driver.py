"""One run driver for every model: options, result, set-up, the run directory's files.

The driver owns the sequence of a run (:func:`run_model`): :func:`begin` (t_end, the
step-count check, rho_inf, the run directory), the model's ``offline`` stage (an
:class:`Offline`), its ``online`` stage (one :class:`PanelTrajectory` per panel, the one
trajectory type), then ``history.csv`` (:func:`history_rows`), the model's coordinates and
fields, the summary core of :func:`summary_core` plus the model's own fields, and
:func:`finish` (``summary.json``, ``plots/``). One status policy: a run whose panels did
not all reach t_end ends with status 3 and keeps every row it wrote (:func:`failed_result`
for a model that raised a NumericalError). A model that streams its rows as it goes (the
full model: checkpoints, resume) runs its own ``run`` on the same pieces.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flexdyn import output
from flexdyn.errors import InputError, NumericalError
from flexdyn.input.scene import Scene


@dataclass
class RunOptions:
    """Options of one run (command line ``flexdyn run``; None: the scene's value).

    ``rtol`` asks for error-controlled steps (FORMULATION.md section 9) in every model that
    has them; ``model_options`` holds the options a model declares with its registration
    (e.g. nl's ``modal_derivatives``); ``solver`` the method of the finite-element linear solves (Newton steps of the full model,
    modal and static solves of the offline stages; ``schema.SOLVER_METHODS``).
    """

    model: str = "kg"
    n: int | None = None
    dt: float | None = None
    t_end: float | None = None
    out: Path | None = None
    use_cache: bool = True
    rho_inf: float | None = None
    output_dt: float | None = None
    quiet: bool = False
    plots: bool = True
    fields: bool = False
    resume: bool = False
    rtol: float | None = None
    solver: str = "auto"    # linear solves: auto, direct or iterative (compat.linear_solver)
    model_options: dict = field(default_factory=dict)   # the models' own (models.ModelOption)

    def option(self, name: str):
        """A model's own option (``models.ModelOption``), None when not given."""
        return self.model_options.get(name)


@dataclass
class RunResult:
    summary: dict
    out: Path
    status: int = 0
    columns: list = field(default_factory=list)
    history: np.ndarray | None = None


def default_out(scene: Scene, model: str) -> Path:
    return Path("results") / f"{scene.name}-{model}"


def n_modes(panel, opts: RunOptions) -> int:
    return opts.n if opts.n is not None else panel.n_modes


MAX_STEPS = 100_000_000
PROFILE_PANEL = 0.05  # s: the hinge-angle quadrature's panel (motion._integral)


def check_step_count(scene: Scene, t_end: float, dt: float | None, key: str) -> None:
    """Refuse, up front, runs whose step count (or profile quadrature) is absurd."""
    for step, what in ((dt, "time steps"), (PROFILE_PANEL, "quadrature panels of the motion")):
        if step is None:
            continue
        count = t_end / step
        if not np.isfinite(count) or count > MAX_STEPS:
            raise InputError(f"{scene.path}: {key}",
                             f"t_end / {'dt' if step is dt else 'step'} = {count:.3g} {what}, "
                             f"more than the limit {MAX_STEPS:.0e}")


def output_every(dt: float, t_end: float, output_dt: float | None) -> int:
    """Steps between outputs: the requested interval, else about 2000 rows per run."""
    from flexdyn.timestep.grid import step_count

    interval = output_dt if output_dt else max(dt, t_end / 2000)
    return max(1, int(round(min(interval / dt, step_count(t_end, dt)))))


@dataclass
class Setup:
    """What every run fixes before its offline stage."""

    t_end: float
    rho_inf: float
    rtol: float | None
    out: Path


def begin(scene: Scene, opts: RunOptions) -> Setup:
    """t_end, the step-count check, rho_inf, rtol and the (prepared) run directory."""
    from flexdyn.kinematics.motion import check_finite_motion

    t_end = opts.t_end or scene.t_end
    check_step_count(scene, t_end, opts.dt or scene.dt, "--dt" if opts.dt else "dt")
    check_finite_motion(scene)
    rho_inf = opts.rho_inf if opts.rho_inf is not None else scene.rho_inf
    out = output.prepare_output_dir(opts.out or default_out(scene, opts.model))
    return Setup(t_end, rho_inf, step_tolerance(scene, opts), out)


def step_tolerance(scene: Scene, opts: RunOptions) -> float | None:
    """``--rtol``, else the scene's ``rtol``, else None (fixed steps). With a tolerance,
    dt (given or default) sets the output grid and the first step."""
    from_opts = opts.rtol is not None
    rtol = opts.rtol if from_opts else getattr(scene, "rtol", None)
    if rtol is not None and not (math.isfinite(rtol) and rtol > 0):
        raise InputError(f"{scene.path}: {'--rtol' if from_opts else 'rtol'}",
                         f"must be positive and finite, got {rtol}")
    return rtol


def summary_core(scene: Scene, model: str, panels: dict, wall: tuple[float, float], *,
                 warnings: list, n_modes: dict, dt: float, t_end: float, t_reached: float,
                 rho_inf: float, load_cases: dict) -> dict:
    """The keys every model's ``summary.json`` has. ``panels``: name -> {stable, reason,
    t_reached}; the run is stable when every panel is, its reason theirs joined."""
    reasons = [p["reason"] for p in panels.values() if not p["stable"] and p["reason"]]
    return {
        "scene": scene.name, "scene_path": str(Path(scene.path).resolve()), "model": model,
        "stable": all(p["stable"] for p in panels.values()), "reason": "; ".join(reasons),
        "warnings": warnings, "panels": panels, "n_modes": n_modes, "dt": dt, "t_end": t_end,
        "t_reached": t_reached, "rho_inf": rho_inf, "load_cases": load_cases,
        "wall_time_s": {"offline": wall[0], "online": wall[1]},
    }


SUMMARY_KEYS = ("scene", "scene_path", "model", "stable", "reason", "warnings", "panels",
                "n_modes", "dt", "t_end", "t_reached", "rho_inf", "load_cases", "wall_time_s")


def write_history(out: Path, columns: list[str], data: np.ndarray) -> None:
    """``history.csv`` of a run whose rows are all known at the end."""
    writer = output.HistoryWriter(out / "history.csv", columns)
    writer.append(data[:, 0], data[:, 1:])
    writer.close()


def finish(scene: Scene, opts: RunOptions, out: Path, summary: dict, columns: list[str],
           data: np.ndarray) -> RunResult:
    """``summary.json`` and ``plots/``; status 3 unless every panel reached t_end."""
    output.write_json_atomic(out / "summary.json", summary)
    if opts.plots and output.is_root() and data is not None and len(data):
        from flexdyn.plots import plot_histories
        plot_histories(columns, data, out / "plots", title=f"{scene.name}: {summary['model']}")
    return RunResult(summary, out, 0 if summary["stable"] else 3, columns, data)


def failed_result(scene: Scene, opts: RunOptions, exc: NumericalError) -> RunResult:
    """The one policy for a model that raised: status 3, the rows already in
    ``history.csv`` kept, and a ``summary.json`` saying where and why it stopped."""
    out = Path(opts.out or default_out(scene, opts.model))
    columns, data = [], np.zeros((0, 1))
    if (out / "history.csv").exists() and output.is_root():
        columns, data = output.read_history(out / "history.csv")
    t_reached = float(data[-1, 0]) if len(data) else 0.0
    panels = {p: {"stable": p != exc.panel, "reason": str(exc) if p == exc.panel else "",
                  "t_reached": t_reached} for p in scene.panels}
    summary = summary_core(scene, opts.model, panels, (math.nan, math.nan), warnings=[],
                           n_modes={}, dt=opts.dt or scene.dt or math.nan,
                           t_end=opts.t_end or scene.t_end, t_reached=t_reached,
                           rho_inf=opts.rho_inf if opts.rho_inf is not None else scene.rho_inf,
                           load_cases={})
    summary.update(stable=False, reason=str(exc))
    out.mkdir(parents=True, exist_ok=True)
    output.write_json_atomic(out / "summary.json", summary)
    return RunResult(summary, out, 3, list(columns), data)


# --- the sequence of a run ----------------------------------------------------------------


@dataclass
class Offline:
    """What a model's offline stage gives the driver: its per-panel operators (the model's
    own type), the load cases each panel's stiffness was built for, the coordinates per
    panel, the stage's wall time and warnings."""

    panels: dict
    cases: dict
    n_modes: dict
    wall: float = 0.0
    warnings: list = field(default_factory=list)


@dataclass
class PanelTrajectory:
    """One panel's online result on the run's output grid (the rows it reached): the one
    trajectory type of every model."""

    name: str
    steps: np.ndarray       # output row indices, comparable across the run's panels
    t: np.ndarray           # output times (s)
    q: np.ndarray           # (rows, m) the model's coordinates (its field basis)
    monitors: np.ndarray    # (rows, 3 * monitors) monitor displacements, panel axes (m)
    clamp: np.ndarray       # (rows, 6) clamp force and moment on the frame
    stable: bool
    reason: str
    warnings: list
    dt: float               # the step (mean step of an error-controlled run)
    stepping: dict = field(default_factory=dict)   # steps, rejected_steps, smallest, largest
    details: dict = field(default_factory=dict)    # the model's own per-panel statistics
    stopped_at: float | None = None   # where a failed run stopped, if not at its last row
    carrier: dict | None = None   # torque-driven hinges' recorded motion (kinematics.carrier)
    q_dot: np.ndarray | None = None   # (rows, m) the coordinates' rates, where the model gives them
    strain_energy: np.ndarray | None = None   # (rows,) the panel's, where the model gives it

    @property
    def t_reached(self) -> float:
        if self.stopped_at is not None:
            return float(self.stopped_at)
        return float(self.t[-1]) if len(self.t) else 0.0

    def state(self) -> dict:
        """``summary.json``'s per-panel entry."""
        return {"stable": self.stable, "reason": self.reason, "t_reached": self.t_reached}


def history_rows(scene: Scene, runs: list) -> np.ndarray:
    """``history.csv``'s rows: every output row some panel reached, matched by row index
    (``loads.history_table``; a panel that stopped leaves its later cells empty)."""
    from flexdyn.kinematics import loads

    steps, index = np.unique(np.concatenate([r.steps for r in runs]), return_index=True)
    times = np.concatenate([r.t for r in runs])[index]
    return loads.history_table(scene, times, [(np.searchsorted(steps, r.steps), r.monitors,
                                               r.clamp) for r in runs])


def recorded_carriers(runs: dict) -> dict:
    """The torque-driven hinges' recorded motion (frame -> samples) of a run's panels."""
    recorded = {}
    for r in runs.values():
        recorded.update(r.carrier or {})
    return recorded


def carrier_columns(scene: Scene, offline: Offline, runs: dict, recorded: dict,
                    applied: np.ndarray, state_names: list, data: np.ndarray,
                    columns: list) -> tuple:
    """History columns of a run with dynamic frames: their recorded states, a driven hinge's
    applied torque as its ``FRAME.torque`` and, where the model gives the coordinates'
    rates, the system's angular momentum and energy (with their change over the rows nothing
    is applied to the frames, for ``summary.json``)."""
    from flexdyn.kinematics import carrier, momentum

    data = np.hstack([data, carrier.state_block(recorded, data[:, 0])])
    for k, (frame, rec) in enumerate(recorded.items()):   # a driven hinge's torque column:
        if not rec.free:                                  # the torque applied
            data[:, 1 + columns.index(f"{frame}.torque")] = np.interp(data[:, 0], rec.t,
                                                                      applied[:, k])
    columns = columns + state_names
    if any(r.q_dot is None or r.strain_energy is None for r in runs.values()) or len(runs) \
            and any(len(r.t) != len(data) for r in runs.values()):
        return data, columns, {}
    HE = momentum.system_invariants(scene, data[:, 0], {
        n: (offline.panels[n], r.q, r.q_dot, r.strain_energy) for n, r in runs.items()})
    free = momentum.free_rows(applied)
    extra = {"angular_momentum": momentum.drift(HE[:, :3], free),
             "energy": momentum.drift(HE[:, 3:], free, "E0")}
    return np.hstack([data, HE]), columns + list(momentum.COLUMNS), extra


def run_model(model, scene: Scene, opts: RunOptions) -> RunResult:
    """The sequence of a run of ``model`` (``models.Model``; module docstring)."""
    import time

    from flexdyn.kinematics import carrier, loads

    setup = begin(scene, opts)
    t0 = time.perf_counter()
    offline = model.offline(scene, opts, setup)
    t1 = time.perf_counter()
    runs = model.online(scene, opts, setup, offline)
    wall = (offline.wall or t1 - t0, time.perf_counter() - t1)
    recorded = recorded_carriers(runs)
    applied = carrier.applied_loads(scene, recorded)
    state_names = carrier.state_columns(scene, list(recorded))
    scene = carrier.recorded_scene(scene, recorded)     # the motion actually run
    data = history_rows(scene, list(runs.values()))
    columns = output.monitor_columns(scene.panels.values()) + loads.load_columns(scene)
    extra = {}
    if recorded:
        data, columns, extra = carrier_columns(scene, offline, runs, recorded, applied,
                                               state_names, data, columns)
    write_history(setup.out, columns, data)
    t_stop = float(data[-1, 0]) if len(data) else 0.0
    warnings = offline.warnings + [w for r in runs.values() for w in r.warnings]
    warnings += model.write_coordinates(scene, opts, setup.out, offline, runs, t_stop)
    summary = summary_core(
        scene, opts.model, {n: r.state() for n, r in runs.items()}, wall, warnings=warnings,
        n_modes=offline.n_modes, dt=next(iter(runs.values())).dt, t_end=setup.t_end,
        t_reached=t_stop, rho_inf=setup.rho_inf,
        load_cases={p: list(c) for p, c in offline.cases.items()})
    summary.update({"rtol": setup.rtol,
                    "time_steps": {n: r.stepping for n, r in runs.items()},
                    **loads.summary_peaks(scene, columns, data)})
    summary.update(model.summary(scene, opts, setup, offline, runs))
    summary.update(extra)
    return finish(scene, opts, setup.out, summary, columns, data)
