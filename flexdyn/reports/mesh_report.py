"""``compare --meshes``'s report (:mod:`flexdyn.reports.mesh_sweep`): ``report.json``, ``report.md``
and ``error_vs_runtime.png``, with on which mesh every error is measured and how far that
mesh is from converged."""

from __future__ import annotations

from pathlib import Path

from flexdyn import output

METHODS = {
    "richardson": "Richardson extrapolation of full's histories at the observed order of "
                  "their L2 norms over the meshes (FORMULATION.md section 11)",
    "difference": "only the difference of full on each coarser mesh from full on the finest "
                  "(two meshes, or no common refinement ratio): no extrapolated value",
    "not asymptotic": "the sequence of full's results is not asymptotic (not monotone, or "
                      "its differences do not shrink): no extrapolated value",
}


def write_mesh_report(report: dict, out: Path, finest: dict) -> None:
    """``report.json``, ``report.md`` and ``error_vs_runtime.png`` (the finest mesh's mode
    and tolerance sweep, ``finest``, beside the mesh configurations) in ``out``."""
    output.write_json_atomic(out / "report.json", report)
    if output.is_root():
        output.write_text_atomic(out / "report.md", mesh_markdown(report, out))
        from flexdyn.reports.sweep_plot import plot_pareto
        plot_pareto(finest, out / "error_vs_runtime.png", meshes=report)


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.3g} %"


def discretization_cell(error: float | None, difference: float | None, method: str,
                        finest: str) -> str:
    """full's estimated discretization error on a mesh, labelled with how it was found."""
    if method == "richardson" and error is not None:
        return f"{_pct(error)} (Richardson)"
    if difference is None or difference == 0:
        return "not asymptotic" if method == "not asymptotic" else "not estimated (the finest mesh)"
    head = "not asymptotic; " if method != "difference" else ""
    return f"{head}difference from {finest}: {_pct(difference)}"


def mesh_table(report: dict) -> list[str]:
    """A row per mesh: full's cost and its estimated discretization error there."""
    finest = report["meshes"][-1]["mesh"]
    lines = ["| mesh | full's dofs | full: offline + online (s) | full's estimated "
             "discretization error |", "|---|---|---|---|"]
    for m in report["meshes"]:
        w = m["full_wall_time_s"]
        dofs = ", ".join(f"{n} {d}" for n, d in (m["n_dofs"] or {}).items()) or "-"
        cell = discretization_cell(m["discretization_error"], m["difference_to_finest"],
                                   report["method"], finest)
        lines.append(f"| {m['mesh']} | {dofs} | {w['offline']:.3g} + {w['online']:.3g} | "
                     f"{cell}{'' if m['full_stable'] else ' (full failed)'} |")
    return lines


def entry_table(report: dict) -> list[str]:
    """A row per run and mesh: model error, full's discretization error, total error."""
    finest = report["meshes"][-1]["mesh"]
    lines = ["| model | configuration | mesh | online (s) | total (s) | model error (against "
             "full, same mesh) | full's discretization error there | total error (against "
             "the extrapolated value) | against full on the finest mesh |",
             "|---|---|---|---|---|---|---|---|---|"]
    for e in report["entries"]:
        w = e["wall_time_s"]
        disc = discretization_cell(e["discretization_error"], e["full_difference_to_finest"],
                                   report["method"], finest)
        model = ("unstable" if not e["stable"] else "(the reference)" if e["model"] == "full"
                 else _pct(e["model_error"]))
        lines.append(f"| {e['model']} | {e['label']} | {e['mesh']} | {w['online']:.3g} | "
                     f"{w['online'] + w['offline']:.3g} | {model} | {disc} | "
                     f"{_pct(e['total_error'])} | {_pct(e['error_vs_finest_full'])} |")
    return lines


def column_table(report: dict) -> list[str]:
    """Per monitored component, full's history L2 norm on each mesh, order and status."""
    meshes = [m["mesh"] for m in report["meshes"]]
    lines = ["| component | " + " | ".join(f"L2 norm on {m}" for m in meshes)
             + " | observed order | status |", "|---|" + "---|" * (len(meshes) + 2)]
    for name, c in report["columns"].items():
        values = " | ".join("-" if v != v else f"{v:.5g}" for v in c["l2"])
        order = "-" if c["order"] is None else f"{c['order']:.3g}"
        status = c["status"] + (f": {c['reason']}" if c["status"] == "not asymptotic" else "")
        lines.append(f"| {name} | {values} | {order} | {status} |")
    return lines


def _kept(report: dict) -> str:
    """`` (ny kept at 1)``: a direction the sequence does not refine."""
    first = report["meshes"][0]
    kept = [f"{k} kept at {first[k]}" for k in ("nx", "ny")
            if k in first and all(m[k] == first[k] for m in report["meshes"])]
    return f" ({', '.join(kept)}: its error is not in the estimate)" if kept else ""


def _nominal(report: dict) -> str:
    """`` (nominally for the drawn panels ...)``: gmsh meshes a drawing afresh at each size."""
    drawn = report.get("drawn_panels") or []
    return (f" (nominally for the drawn panel(s) {', '.join(drawn)}: gmsh meshes a drawing "
            "afresh at each size)" if drawn else "")


def _kind(mesh: dict) -> str:
    """What a sweep's entries set (``mesh_sweep.Grid``, ``Size``, ``Factor``)."""
    if "size" in mesh:
        return "sizeS: every drawn panel's mesh.size S"
    if "factor" in mesh:
        return ("xF: every panel's own mesh refined F times, a box's nx, ny times F, a "
                "drawing's mesh.size over F")
    return "every panel's nx x ny"


def mesh_markdown(report: dict, out: Path) -> str:
    """``report.md`` of the sweep, then each mesh's own comparison below."""
    ratio = report["ratio"]
    lines = [f"# Comparison over meshes: {report['scene']}", "",
             f"Meshes ({_kind(report['meshes'][0])}): "
             f"{', '.join(m['mesh'] for m in report['meshes'])}"
             + (f", refined by {ratio:g}" + _kept(report) + _nominal(report) if ratio else "")
             + ". Every mesh runs full and every reduced configuration on the first mesh's "
             "end time and step. Errors: the "
             "largest relative L2 error over the history of the moving monitors' dominant "
             "components. The model error is against full on the same mesh; full's "
             "discretization error on a mesh and a run's total error are against the "
             f"extrapolated value where there is one. Here: {METHODS[report['method']]}.", "",
             "## How far each mesh is from converged (full)", ""]
    lines += mesh_table(report) + ["", "## Error per run and mesh", ""] + entry_table(report)
    lines += ["", "## full's convergence per monitored component", ""] + column_table(report)
    for m in report["meshes"]:   # each mesh's own report.md, under a heading
        text = (out / m["out"] / "report.md").read_text()
        lines += ["", f"## On mesh {m['mesh']} (in {m['out']}/)", ""] + [
            "#" + line if line.startswith("#") else line for line in text.splitlines()[1:]]
    return "\n".join(lines) + "\n"
