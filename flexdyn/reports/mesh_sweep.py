"""``compare --meshes``: the mesh as a knob of error against run time (FORMULATION.md
sections 6 and 11).

On every mesh of the sequence (each entry sets every box's ``mesh.nx`` and ``mesh.ny``, or
every drawing's ``mesh.size``, or refines every panel's own mesh by a factor, through the
scene loader's overrides, as ``flexdyn converge`` does), ``compare``'s runs:
the full-order reference and every reduced configuration, each reduced run judged against
``full`` on its own mesh (the model error). Beside it, ``full``'s estimated discretization
error on that mesh, from the sequence of ``full``'s results over the meshes
(:mod:`flexdyn.reports.convergence`):

- three meshes or more refined by one ratio r (nx and ny both; sizes; factors; a drawing's
  ratio is nominal, gmsh meshing it afresh at each size): per monitored component
  the L2 norm of ``full``'s history gives the observed order p and whether the sequence is
  asymptotic; an asymptotic component's history is extrapolated point by point in time,
  u_inf(t) = u_K(t) + (u_K(t) - u_{K-1}(t)) / (r^p - 1) (Richardson at that order), and
  every run's error against u_inf is its total error, measured as the model error is
  (relative L2 over the history of each monitor's dominant component);
- two meshes (or no common ratio): only the difference of each coarser mesh's ``full`` from
  the finest, labelled as such, and no extrapolated value;
- a sequence that is not monotone or whose differences do not shrink: "not asymptotic".

Every mesh runs on the first mesh's end time and (without error control) its time step, so
that only the mesh changes. Writes each mesh's own comparison in ``mesh-LABEL/``
(``mesh-10x6``, ``mesh-size0.05``, ``mesh-x2``) and the
sweep's ``report.json``, ``report.md`` and ``error_vs_runtime.png`` in the output directory.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import NamedTuple

import numpy as np

from flexdyn import models as registry
from flexdyn import output
from flexdyn.reports.compare import history_errors, monitor_verdicts, run_comparison, write_report
from flexdyn.reports.converge import column_values, common_grid, mesh_overrides
from flexdyn.reports.convergence import estimate, not_asymptotic, richardson
from flexdyn.errors import InputError
from flexdyn.fem.mesh import refinement
from flexdyn.columns import column_quantity
from flexdyn.input.scene import Scene, load_scene
from flexdyn.reports.sweep import main_error

class Grid(NamedTuple):
    """``NXxNY``: every panel's ``mesh.nx`` and ``mesh.ny`` (boxes only)."""

    nx: int
    ny: int

    def label(self) -> str:
        return f"{self.nx}x{self.ny}"

    def fineness(self) -> tuple:
        return (self.nx, self.ny)

    def keys(self, panel) -> dict:
        if panel.geometry is not None:
            raise InputError("--meshes", f"NXxNY sets a box's nx and ny; panel {panel.name} is "
                             "drawn (geometry): give size=S1,S2,... or factor=1,2,...")
        return {"nx": self.nx, "ny": self.ny}


class Size(NamedTuple):
    """``size=S``: every drawn panel's target element size ``mesh.size`` (drawings only)."""

    size: float

    def label(self) -> str:
        return f"size{self.size:g}"

    def fineness(self) -> tuple:
        return (1.0 / self.size,)

    def keys(self, panel) -> dict:
        if panel.geometry is None:
            raise InputError("--meshes", f"size= sets a drawing's mesh.size; panel {panel.name} "
                             "is a box: give NXxNY,... or factor=1,2,...")
        if panel.mesh.size is None:
            raise InputError("--meshes", f"panel {panel.name} is the mesh file "
                             f"{panel.geometry.path.name}, meshed as given: it has no size")
        return {"size": self.size}


class Factor(NamedTuple):
    """``factor=F``: every panel's own mesh refined F times (``fem.mesh.refinement``: a
    box's nx, ny times F, a drawing's size over F)."""

    factor: int

    def label(self) -> str:
        return f"x{self.factor}"

    def fineness(self) -> tuple:
        return (self.factor,)

    def keys(self, panel) -> dict:
        try:
            return refinement(panel, self.factor)
        except ValueError as err:
            raise InputError("--meshes", str(err)) from None


def _numbers(text: str, kind: type, what: str) -> list:
    try:
        values = [kind(v) for v in text.split(",") if v.strip()]
        if any(not math.isfinite(v) or v <= 0 for v in values):
            raise ValueError
    except ValueError:
        raise InputError("--meshes", f"expected {what}, comma-separated, not {text!r}") from None
    return values


def parse_meshes(text: str) -> list:
    """The mesh sequence of ``--meshes``: ``10x6,20x12`` ->
    [Grid(10, 6), Grid(20, 12)] (equal to the tuples (10, 6), (20, 12)), ``size=0.1,0.05``
    -> [Size(0.1), Size(0.05)], ``factor=1,2`` -> [Factor(1), Factor(2)]. At least two
    meshes, each refining the one before (nx and ny no smaller and one larger; a smaller
    size; a larger factor); else InputError naming ``--meshes``."""
    head, _, rest = text.strip().partition("=")
    if rest and head.strip().lower() == "size":
        meshes = [Size(v) for v in _numbers(rest, float, "positive sizes (m) after size=")]
    elif rest and head.strip().lower() == "factor":
        meshes = [Factor(v) for v in _numbers(rest, int, "positive whole factors after factor=")]
    else:
        try:
            meshes = [Grid(*(int(v) for v in item.strip().lower().split("x")))
                      for item in text.split(",") if item.strip()]
            if any(min(m) < 1 for m in meshes):
                raise ValueError
        except (ValueError, TypeError):
            raise InputError("--meshes", f"expected NXxNY entries (positive whole numbers), "
                             f"comma-separated, such as 10x6,20x12, or size=0.1,0.05, or "
                             f"factor=1,2,4, not {text!r}") from None
    if len(meshes) < 2:
        raise InputError("--meshes", f"give at least two meshes (a discretization error "
                         f"needs a finer one), not {text!r}")
    for a, b in zip(meshes[:-1], meshes[1:]):
        fa, fb = a.fineness(), b.fineness()
        if any(y < x for x, y in zip(fa, fb)) or fb == fa:
            raise InputError("--meshes", f"each mesh must refine the one before it: "
                             f"{label(b)} after {label(a)}")
    return meshes


def label(mesh) -> str:
    """``10x6``, ``size0.05``, ``x2``: a mesh's name (its directory ``mesh-LABEL/``)."""
    return mesh.label()


def common_ratio(meshes: list[tuple]) -> float | None:
    """The refinement ratio r shared by every step of the sequence, or None if there is
    none: each entry's fineness (nx, ny; 1 / size; the factor) refined by r at every step
    (to 1e-9), or a direction kept throughout (a beam's ny = 1: then the estimate is of
    the other direction's error only)."""
    meshes = [tuple(m.fineness()) if hasattr(m, "fineness") else tuple(m) for m in meshes]
    kept = [all(m[k] == meshes[0][k] for m in meshes) for k in range(len(meshes[0]))]
    ratios = [b[k] / a[k] for a, b in zip(meshes[:-1], meshes[1:])
              for k in range(len(a)) if not kept[k]]
    if not ratios or any(abs(r / ratios[0] - 1) > 1e-9 for r in ratios):
        return None
    return float(np.mean(ratios))


def mesh_scenes(scene: Scene, meshes: list) -> list[Scene]:
    """The scene on every mesh (each panel's keys from the entry), all loaded and validated
    before anything runs."""
    return [load_scene(scene.path, overrides=mesh_overrides(
        {name: mesh.keys(panel) for name, panel in scene.panels.items()})) for mesh in meshes]


def compare_meshes(scene: Scene, meshes: list, models: list[str],
                   mode_counts: list[int], out: Path, t_end: float | None = None,
                   dt: float | None = None, use_cache: bool = True, quiet: bool = False,
                   rtols: list[float] | None = None, solver: str = "auto") -> dict:
    """``compare`` on every mesh, and the sweep's report (see the module's docstring)."""
    from flexdyn.reports.mesh_report import write_mesh_report

    scenes = mesh_scenes(scene, meshes)
    out = output.prepare_output_dir(out)
    runs = []
    for mesh, s in zip(meshes, scenes):
        report, ref, overlays = run_comparison(s, models, mode_counts, out / f"mesh-{label(mesh)}",
                                               t_end, dt, use_cache, quiet, rtols, None, solver)
        write_report(report, out / f"mesh-{label(mesh)}", ref, overlays)
        runs.append((report, ref))
        t_end = t_end or ref.summary["t_end"]     # only the mesh changes from here on
        if dt is None and not rtols and math.isfinite(ref.summary.get("dt") or math.nan):
            dt = ref.summary["dt"]
    report = mesh_sweep_report(scenes[0], meshes, runs, out)
    write_mesh_report(report, out, runs[-1][0])
    return report


def full_convergence(refs: list, ratio: float | None) -> tuple[dict, list[str], np.ndarray]:
    """Per monitored component, ``full``'s convergence over the meshes (its history's L2
    norm and peak per mesh, the estimate, the status) and the extrapolated histories
    (columns, rows of t and values) of the components that have one."""
    if any(len(r.history) == 0 for r in refs):   # a full run that stopped at once
        return {}, [], np.zeros((0, 1))
    t = common_grid(refs)
    columns, ext, rows = {}, [], [t]
    for column in [c for c in refs[-1].columns if column_quantity(c) == "displacement"]:
        values = [column_values(r, column, t) for r in refs]
        norms = [math.nan if v["l2"] is None else v["l2"] for v in values]
        entry = {"l2": norms, "peak": [v["peak"] for v in values], "estimate": None}
        if len(refs) >= 3 and ratio is not None:
            est = estimate(norms, ratio)
            entry.update(estimate=est.to_json(), status="richardson" if est.asymptotic
                         else "not asymptotic", reason=est.reason, order=est.order)
            if est.asymptotic:
                u = [np.interp(t, r.history[:, 0], r.history[:, r.columns.index(column) + 1])
                     for r in refs[-2:]]
                ext.append(column)
                rows.append(richardson(u[0], u[1], est.order, ratio))
        else:
            reason = not_asymptotic(np.diff(norms), max(abs(x) for x in norms)) \
                if len(refs) >= 3 and all(map(math.isfinite, norms)) else ""
            entry.update(status="not asymptotic" if reason else "difference", reason=reason
                         or "meshes not refined by one ratio, or two: the difference from "
                         "the finest", order=None)
        columns[column] = entry
    return columns, ext, np.column_stack(rows)


def worst_over(errors: dict, verdicts: dict) -> float | None:
    """Largest relative L2 error in ``errors`` over the moving monitors' dominant
    components of ``verdicts`` (an entry's ``monitors``), or None if one of them has
    none there (no extrapolated value)."""
    worst = []
    for key, v in verdicts.items():
        if v["status"] == "ok":
            err = errors.get(f"{key}.{v['component']}", {}).get("rel_l2")
            if err is None:
                return None
            worst.append(err)
    return max(worst, default=None)


class Judge:
    """A run's errors against ``full`` on the finest mesh and against the extrapolated
    histories, each over the dominant components a verdict picks."""

    def __init__(self, finest, ext_columns: list[str], ext: np.ndarray):
        self.finest, self.ext_columns, self.ext = finest, ext_columns, ext

    def __call__(self, columns: list[str], history: np.ndarray, verdicts: dict) -> dict:
        vs_finest = history_errors(columns, history, self.finest.columns, self.finest.history)
        vs_ext = history_errors(columns, history, self.ext_columns, self.ext) \
            if self.ext_columns else {}
        return {"vs_finest": worst_over(vs_finest, verdicts),
                "vs_extrapolated": worst_over(vs_ext, verdicts) if vs_ext else None}


def mesh_sweep_report(scene: Scene, meshes: list, runs: list, out: Path) -> dict:
    """``report.json`` of the sweep: per mesh ``full``'s run and its discretization error,
    per component ``full``'s convergence, and an entry per run (``full`` and every
    reduced configuration) on each mesh with its model error (against ``full`` on the
    same mesh), ``full``'s discretization error there and its total error."""
    ratio = common_ratio(meshes)
    refs = [ref for _, ref in runs]
    columns, ext_columns, ext = full_convergence(refs, ratio)
    judge = Judge(refs[-1], ext_columns, ext)
    lengths = {p.name: p.length for p in scene.panels.values()}
    levels, entries = [], []
    for mesh, (report, ref) in zip(meshes, runs):
        level, runs_there = mesh_entries(mesh, report, ref, judge, lengths, out)
        levels.append(level)
        entries += runs_there
    return {"scene": scene.name, "meshes": levels, "ratio": ratio,
            "drawn_panels": [p.name for p in scene.panels.values() if p.geometry is not None],
            "method": _method(len(meshes), ratio, columns), "columns": columns,
            "extrapolated": ext_columns, "entries": entries}


def mesh_entries(mesh, report: dict, ref, judge: Judge, lengths: dict,
                 out: Path) -> tuple[dict, list[dict]]:
    """One mesh of the sweep: ``full``'s level (its cost and discretization error) and the
    entries of ``full`` and every reduced configuration there (``report``: the mesh's own
    comparison, ``ref``: its ``full`` run)."""
    where = f"mesh-{label(mesh)}"
    own = history_errors(ref.columns, ref.history, judge.finest.columns, judge.finest.history)
    reference = registry.reference().name
    full_errors = judge(ref.columns, ref.history,
                        monitor_verdicts(own, reference, lengths, ref.summary["panels"]))
    entries = [_entry(reference, None, report["reference"], label(mesh), None, full_errors,
                      full_errors, ref.summary["stable"],
                      f"{where}/{report['reference']['history']}")]
    for e in report["entries"]:
        cols, hist = output.read_history(out / where / e["history"])
        entries.append(_entry(e["model"], e, e, label(mesh), main_error(e),
                              judge(cols, hist, e["monitors"]),
                              judge(ref.columns, ref.history, e["monitors"]), e["stable"],
                              f"{where}/{e['history']}"))
    return _mesh_level(mesh, where, ref, full_errors, ref is judge.finest), entries


def _method(count: int, ratio: float | None, columns: dict) -> str:
    if count >= 3 and ratio is not None:
        return "richardson" if any(c["status"] == "richardson" for c in columns.values()) \
            else "not asymptotic"
    return "difference"


def _mesh_level(mesh, where: str, ref, errors: dict, finest: bool) -> dict:
    """One mesh of the sweep: where its runs are, ``full``'s cost and discretization error."""
    s = ref.summary
    return {"mesh": label(mesh), **mesh._asdict(), "out": where,
            "report": f"{where}/report.json", "n_dofs": s.get("n_dofs"),
            "full_wall_time_s": s["wall_time_s"], "full_stable": s["stable"],
            "discretization_error": errors["vs_extrapolated"],
            "difference_to_finest": None if finest else errors["vs_finest"]}


def _entry(model: str, config: dict | None, run: dict, mesh: str, model_error,
           errors: dict, full_errors: dict, stable: bool, history: str) -> dict:
    """One run of the sweep on one mesh, with its three errors (``run`` has the wall
    times; ``config`` the mode count and step knob, None for ``full``)."""
    config = config or {}
    return {"model": model, "mesh": mesh, "n_modes": config.get("n_modes"),
            "label": config.get("label", "reference"), "rtol": config.get("rtol"),
            "dt": config.get("dt"), "stable": stable, "wall_time_s": run["wall_time_s"],
            "history": history,
            "model_error": model_error if stable else None,
            "discretization_error": full_errors["vs_extrapolated"],
            "full_difference_to_finest": full_errors["vs_finest"],
            "total_error": errors["vs_extrapolated"] if stable else None,
            "error_vs_finest_full": errors["vs_finest"] if stable else None}
