"""``flexdyn converge``: one model on a sequence of meshes refined by 2, and the
discretization error each level's results carry (FORMULATION.md section 11).

Level 0 is the scene's own mesh; level k has every box's ``mesh.nx`` and ``mesh.ny`` times
2^k and every drawing's ``mesh.size`` over 2^k (layers and order kept;
``fem.mesh.refinement``), through the scene loader's overrides. A drawing is meshed afresh
at each size, so its refinement ratio is nominal: each level's cells and the effective
ratio (cells_k / cells_{k-1})^(1/d) (d = 3 for a solid drawing, else 2) are reported beside
it. Every level runs
at level 0's time step and output grid, so that only the mesh changes. Per panel, monitor
and displacement component, two quantities: the peak |u| over the run and the L2 norm of
the history on the common output grid; :mod:`flexdyn.reports.convergence` turns each one's
sequence into an observed order, an extrapolated value and each level's estimated error.
Cost per level: the finite-element dofs (where the model's ``summary.json`` has
``n_dofs``) and the offline and online wall time.

Writes ``converge.json``, ``converge.md`` and ``converge.png`` in the output directory and
each level's run directory as ``level-K`` below it. A level that fails (status 3) ends the
sequence: what was done is reported and written, and the status is 3.
"""

from __future__ import annotations

from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from flexdyn import models as registry
from flexdyn import output
from flexdyn.reports.compare import AT_REST, represents
from flexdyn.reports.convergence import RATIO, estimate, l2_norm
from flexdyn.models.driver import RunOptions
from flexdyn.errors import InputError
from flexdyn.fem.mesh import element_quality, mesh_text, refinement
from flexdyn.input.scene import Scene, load_scene

QUANTITIES = (("peak", "peak of abs(u) over the run (m)"),
              ("l2", "L2 norm of the history (m s^0.5)"))
MAX_LEVELS = 8


def parse_levels(text: str) -> int:
    """``--levels``: a whole number of levels, at least 2 (an order needs 3)."""
    try:
        levels = int(text)
    except ValueError:
        raise InputError("--levels", f"expected a whole number, not {text!r}") from None
    if not 2 <= levels <= MAX_LEVELS:
        raise InputError("--levels", f"must be between 2 and {MAX_LEVELS}, got {levels} "
                         "(a difference needs 2 levels, an observed order 3)")
    return levels


def mesh_overrides(keys: dict) -> dict:
    """Scene overrides that set panel NAME's mesh keys to ``keys[NAME]`` (``{"nx": 20,
    "ny": 12}`` or ``{"size": 0.05}``): the one way a mesh sequence is made (here and
    ``compare --meshes``)."""
    return {f"panels.{name}.mesh.{key}": value for name, panel in keys.items()
            for key, value in panel.items()}


def refinement_overrides(scene: Scene, factor: int) -> dict:
    """The scene overrides that refine every panel's mesh ``factor`` times
    (``fem.mesh.refinement``); a drawing given as a .msh file cannot be: InputError."""
    keys = {}
    for name, panel in scene.panels.items():
        try:
            keys[name] = refinement(panel, factor)
        except ValueError as err:
            raise InputError(f"{panel.geometry.where}.geometry", str(err)) from None
    return mesh_overrides(keys)


def level_overrides(scene: Scene, level: int) -> dict:
    """The scene overrides of ``level``: every panel refined 2^level times."""
    return refinement_overrides(scene, int(RATIO) ** level)


def level_scenes(path: Path, levels: int) -> list[Scene]:
    """The scene at each level, all loaded (and validated) before anything runs."""
    base = load_scene(path)
    return [base] + [load_scene(path, overrides=level_overrides(base, k))
                     for k in range(1, levels)]


def common_grid(results: list) -> np.ndarray:
    """Level 0's output times up to the earliest end among the levels."""
    t0 = results[0].history[:, 0]
    t_last = min(float(r.history[-1, 0]) for r in results)
    return t0[t0 <= t_last * (1 + 1e-12)]


def column_values(res, column: str, t: np.ndarray) -> dict:
    """``peak`` (over the run, on the level's own outputs) and ``l2`` (on the grid ``t``)
    of one history column of a run (``driver.RunResult``)."""
    u = res.history[:, res.columns.index(column) + 1]
    have = np.isfinite(u)
    if not have.any():
        return {"peak": None, "l2": None}
    peak = output.peaks([column], res.history[:, [0, res.columns.index(column) + 1]])
    return {"peak": peak[column]["value"],
            "l2": l2_norm(t, np.interp(t, res.history[have, 0], u[have]))}


def level_entry(scene: Scene, level: int, res) -> dict:
    """``converge.json``'s entry of one level's run: mesh, cost, status."""
    s = res.summary
    return {"level": level, "out": res.out.name,
            "mesh": {n: asdict(p.mesh) for n, p in scene.panels.items()},
            "mesh_text": {n: mesh_text(p.mesh) for n, p in scene.panels.items()},
            "cells": {n: element_quality(p).cells for n, p in scene.panels.items()},
            "n_dofs": {n: (s.get("n_dofs") or {}).get(n) for n in scene.panels},
            "n_modes": s.get("n_modes", {}), "wall_time_s": s["wall_time_s"],
            "dt": s.get("dt"), "t_reached": s["t_reached"], "stable": s["stable"],
            "reason": s["reason"], "status": res.status}


def monitor_estimates(scene: Scene, model: str, results: list) -> dict:
    """Per panel, monitor and component: each quantity's values over the completed
    levels and, with two levels or more, its estimate (:func:`convergence.estimate`)."""
    t = common_grid(results) if results else np.zeros(0)
    panels = {}
    for name, panel in scene.panels.items():
        monitors = panels.setdefault(name, {"length": panel.length, "monitors": {}})["monitors"]
        for monitor in panel.monitors:
            for k in (1, 2, 3):
                comp, column = f"u{k}", f"{name}.{monitor}.u{k}"
                values = [column_values(r, column, t) for r in results]
                entry = {"represented": represents(model, comp)}
                for q, _ in QUANTITIES:
                    seq = [np.nan if v[q] is None else v[q] for v in values]
                    entry[q] = {"values": [None if not np.isfinite(x) else x for x in seq],
                                "estimate": estimate(seq).to_json() if len(seq) >= 2 else None}
                entry["at_rest"] = bool(values) and max(
                    (v["peak"] or 0.0) for v in values) < AT_REST * panel.length
                monitors.setdefault(monitor, {})[comp] = entry
    return panels


def converge(path: Path, model: str, levels: int, out: Path, t_end: float | None = None,
             dt: float | None = None, quiet: bool = False) -> dict:
    """Run ``model`` on ``levels`` refined meshes of the scene file ``path`` and write the
    report (``converge.json``, ``converge.md``, ``converge.png``) in ``out``; returns its
    content, whose ``status`` is 3 if a level failed (the levels after it not run)."""
    from flexdyn.progress import Stage

    registry.get(model, "--model")
    scenes = level_scenes(path, levels)
    out = output.prepare_output_dir(out)
    opts = RunOptions(model=model, t_end=t_end, dt=dt, plots=False, quiet=True)
    results, entries, failure = [], [], None
    with Stage("converge", levels, enabled=not quiet) as stage:
        for k, scene in enumerate(scenes):
            stage.step(f"level {k}: {scene_mesh_text(scene)}")
            res = registry.run(scene, replace(opts, out=out / f"level-{k}"))
            entries.append(level_entry(scene, k, res))
            if res.status != 0:
                failure = f"level {k} ({scene_mesh_text(scene)}): {res.summary['reason']}"
                break
            results.append(res)
            if k == 0:   # every level on level 0's step and output grid
                opts = replace(opts, t_end=res.summary["t_end"], dt=res.summary["dt"],
                               output_dt=_output_interval(res))
    report = {"scene": scenes[0].name, "scene_path": str(Path(path).resolve()),
              "model": model, "ratio": RATIO, "levels_requested": levels,
              "levels_completed": len(results), "status": 3 if failure else 0,
              "reason": failure or "", "levels": entries,
              "common_grid": _grid_json(results),
              "effective_ratios": effective_ratios(scenes[0], entries),
              "panels": monitor_estimates(scenes[0], model, results)}
    write_report(report, out)
    return report


def effective_ratios(scene: Scene, entries: list) -> dict:
    """Per panel, the refinement ratio each level reached, (cells_k / cells_{k-1})^(1/d)
    (d = 3 for a solid drawing, else 2: layers are kept): a box's is exactly RATIO, a
    drawing meshed afresh at half the size only nominally so."""
    ratios = {}
    for name, panel in scene.panels.items():
        d = 3 if panel.geometry is not None and panel.geometry.kind == "solid" else 2
        cells = [e["cells"][name] for e in entries]
        ratios[name] = [(b / a) ** (1 / d) for a, b in zip(cells[:-1], cells[1:])]
    return ratios


def _output_interval(res) -> float | None:
    t = res.history[:, 0]
    return float(t[1] - t[0]) if len(t) > 1 else None


def _grid_json(results: list) -> dict | None:
    if not results:
        return None
    t = common_grid(results)
    return {"t_start": float(t[0]), "t_end": float(t[-1]), "points": int(len(t))}


def scene_mesh_text(scene: Scene) -> str:
    """``beam 8 x 2 x 1 Q2 sri, ...``: every panel's mesh (``mesh.mesh_text``)."""
    return ", ".join(f"{n} {mesh_text(p.mesh)}" for n, p in scene.panels.items())


# --- the report -------------------------------------------------------------------------------


def write_report(report: dict, out: Path) -> None:
    """``converge.json``, ``converge.md`` and ``converge.png`` in ``out``."""
    output.write_json_atomic(out / "converge.json", report)
    if output.is_root():
        output.write_text_atomic(out / "converge.md", report_markdown(report))
        plot_errors(report, out / "converge.png")


def shown_components(panel: dict) -> list[tuple[str, str, dict]]:
    """(monitor, component, entry) of the components a table shows: represented by the
    model and not at rest."""
    return [(m, c, e) for m, comps in panel["monitors"].items() for c, e in comps.items()
            if e["represented"] and not e["at_rest"]]


def _number(x: float | None, fmt: str = ".5g") -> str:
    return "-" if x is None else format(x, fmt)


def _level_cells(panel: str, level: dict) -> list[str]:
    w = level["wall_time_s"]
    return [str(level["level"]), f"{level['mesh_text'][panel]}; {level['cells'][panel]} cells",
            _number(level["n_dofs"].get(panel), "d") if level["n_dofs"].get(panel) else "-",
            f"{_number(w['offline'], '.3g')} + {_number(w['online'], '.3g')}"]


def _estimate_cells(est: dict | None) -> tuple[str, str]:
    """The order and the extrapolated value of a quantity, or why there are none."""
    if est is None:
        return "-", "one level"
    if len(est["differences"]) == 1:
        d, v = est["differences"][0], est["values"][-1]
        rel = f", {abs(d / v):.2g} of level 1" if v else ""
        return "-", f"two levels: difference {d:.3g}{rel}"
    if not est["asymptotic"]:
        return "-", f"not asymptotic: {est['reason']}"
    return f"{est['order']:.3g}", f"{est['extrapolated']:.6g}"


def quantity_table(report: dict, panel: str, quantity: str) -> list[str]:
    """One panel's table of one quantity: a row per level (mesh, dofs, wall time, each
    shown component's value and estimated error), then the order and the extrapolated
    value of each."""
    comps = shown_components(report["panels"][panel])
    head = ["level", "mesh", "dofs", "wall time (s): offline + online"] + \
           [f"{m}.{c}" for m, c, _ in comps]
    lines = ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"]
    done = [lv for lv in report["levels"] if lv["status"] == 0]
    for i, level in enumerate(done):
        cells = _level_cells(panel, level)
        for _, _, e in comps:
            est = e[quantity]["estimate"]
            err = est["errors"][i] if est and est["errors"] else None
            cells.append(f"{_number(e[quantity]['values'][i])}"
                         + (f" (error {err:.2g})" if err is not None else ""))
        lines.append("| " + " | ".join(cells) + " |")
    orders, limits = zip(*[_estimate_cells(e[quantity]["estimate"]) for _, _, e in comps]) \
        if comps else ((), ())
    lines.append("| observed order p | | | | " + " | ".join(orders) + " |")
    lines.append("| extrapolated (h -> 0) | | | | " + " | ".join(limits) + " |")
    return lines


def report_markdown(report: dict) -> str:
    """``converge.md``: per panel a table of each quantity over the levels."""
    lines = [f"# Mesh convergence: {report['scene']}, model {report['model']}", "",
             f"{report['levels_completed']} of {report['levels_requested']} levels, a box's nx "
             f"and ny x{report['ratio']:g} per level, a drawing's mesh.size /"
             f"{report['ratio']:g} (layers and order kept); every level on level "
             "0's time step and output grid. Error: |v_k - v_inf| / |v_inf| with v_inf "
             "Richardson's extrapolation at the observed order of the finest three levels "
             "(FORMULATION.md section 11). Level 0's offline time includes what a cold "
             "start compiles once (forms, kernels)."]
    lines += _ratio_lines(report)
    if report["status"]:
        lines += ["", f"**Stopped**: {report['reason']}"]
    if not report["levels_completed"]:
        return "\n".join(lines + ["", "No level completed."]) + "\n"
    for panel, p in report["panels"].items():
        for quantity, label in QUANTITIES:
            lines += ["", f"## {panel}: {label}", ""] + quantity_table(report, panel, quantity)
        why = f"not represented by {report['model']}"
        left = [f"{m}.{c} ({'at rest' if e['represented'] else why})"
                for m, comps in p["monitors"].items() for c, e in comps.items()
                if not e["represented"] or e["at_rest"]]
        if left:
            lines += ["", f"Not shown (in converge.json): {', '.join(left)}; \"at rest\": peak "
                      f"below {AT_REST:g} of the panel's length."]
    return "\n".join(lines) + "\n"


RATIO_TOLERANCE = 0.25    # an effective ratio further from the nominal one is named


def _ratio_lines(report: dict) -> list[str]:
    """The panels whose cells did not refine by the nominal ratio (drawings)."""
    off = {name: r for name, r in report.get("effective_ratios", {}).items()
           if any(abs(x / report["ratio"] - 1) > RATIO_TOLERANCE for x in r)}
    if not off:
        return []
    text = "; ".join(f"{name} " + ", ".join(f"{x:.2g}" for x in r) for name, r in off.items())
    return ["", f"Effective refinement ratios (cells_k / cells_k-1)^(1/d) far from "
            f"{report['ratio']:g}: {text}. gmsh meshes a drawing afresh at each size; the "
            f"order and extrapolation assume {report['ratio']:g}: take them as indicative."]


def error_series(report: dict) -> list[tuple[str, str, list[dict], list[float]]]:
    """(panel, label, levels, estimated errors) of every shown, asymptotic quantity."""
    done = [lv for lv in report["levels"] if lv["status"] == 0]
    series = []
    for panel, p in report["panels"].items():
        for m, c, e in shown_components(p):
            for quantity, _ in QUANTITIES:
                est = e[quantity]["estimate"]
                if est and est["asymptotic"] and est["errors"][0] is not None:
                    series.append((panel, f"{panel}.{m}.{c} {quantity}", done, est["errors"]))
    return series


def plot_errors(report: dict, path: Path) -> Path:
    """Estimated discretization error of every asymptotic quantity against the level's
    wall time (offline + online) and its panel's dofs where the model reports them (the
    full model), else its cells (log-log)."""
    from flexdyn.plots import _pyplot, save_figure

    plt = _pyplot()
    series = error_series(report)
    with_dofs = all(all(lv["n_dofs"].values()) for lv in report["levels"])
    costs = [("wall time (s): offline + online",
              lambda lv, panel: lv["wall_time_s"]["offline"] + lv["wall_time_s"]["online"]),
             ("finite-element dofs of the panel", lambda lv, panel: lv["n_dofs"][panel])
             if with_dofs else
             ("cells of the panel", lambda lv, panel: lv["cells"][panel])]
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2), squeeze=False, sharey=True)
    for ax, (xlabel, cost) in zip(axes[0], costs):
        for panel, label, levels, errors in series:
            x = [cost(lv, panel) for lv in levels]
            y = [max(err, 1e-16) for err in errors]
            ax.plot(x, y, "o-", ms=4, label=label)
            for lv, xi, yi in zip(levels, x, y):
                ax.annotate(str(lv["level"]), (xi, yi), fontsize=6, xytext=(3, 3),
                            textcoords="offset points")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(xlabel)
    axes[0][0].set_ylabel("estimated discretization error |v - v_inf| / |v_inf|")
    if series:
        axes[0][-1].legend(loc="best", fontsize=7)
    else:
        axes[0][0].text(0.5, 0.5, "no asymptotic quantity", ha="center",
                        transform=axes[0][0].transAxes)
    fig.suptitle(f"{report['scene']}, {report['model']}: discretization error against cost")
    return save_figure(fig, path)
