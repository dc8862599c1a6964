"""Stage 9: reduced models against the full-order reference (FORMULATION.md section 6).

For each model and mode count: per monitored component the relative L2 error over the
history ||u - u_ref|| / ||u_ref|| and the peak error max |u - u_ref|, offline and online
wall time, and the speed-up over the full model. An unstable reduced model is reported as
unstable with its reason, not as an error number.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from flexdyn import models as registry
from flexdyn import output
from flexdyn.models.driver import RunOptions
from flexdyn.errors import InputError
from flexdyn.columns import (CARRIER_QUANTITIES, LOAD_QUANTITIES, UNITS,
                                      column_quantity)
from flexdyn.fem.mesh import mesh_text
from flexdyn.input.scene import Scene
from flexdyn.reports.scores import AXIAL, kind, represents_kind, worst_component_error
from flexdyn.reports.sweep import (configurations, knob_text, reference_settings, run_sweep,
                                   sweep_report_lines)

AT_REST = 1e-4   # a monitor whose reference stays below this fraction of its panel's length


def represents(model: str, component: str) -> bool:
    """Whether ``model`` can represent a monitored component: ``u1`` along the panel's
    length (x1, away from the clamp) is, in a bending panel, the second-order axial
    shortening, which only the models with the capability ``axial_shortening`` show
    (FORMULATION.md section 5); a model not registered is taken to represent everything."""
    model = registry.REGISTRY.get(model)
    return represents_kind(model is None or model.capabilities.axial_shortening, component)


def history_errors(columns: list[str], data: np.ndarray, ref_columns: list[str],
                   ref: np.ndarray) -> dict:
    """Relative L2 and peak error of each column against the reference history, on the
    reference's times (the model's history is interpolated linearly in t), over the times
    where both have values (FORMULATION.md section 6)."""
    out = {}
    for j, name in enumerate(columns):
        have = np.isfinite(data[:, j + 1])
        if name not in ref_columns or not have.any():
            continue
        t_ref, u_ref = ref[:, 0], ref[:, ref_columns.index(name) + 1]
        t_model = data[have, 0]
        ok = np.isfinite(u_ref) & (t_ref <= t_model[-1])
        if not ok.any():
            continue
        t_ref, u_ref = t_ref[ok], u_ref[ok]
        diff = np.interp(t_ref, t_model, data[have, j + 1]) - u_ref
        norm = np.sqrt(np.trapz(u_ref ** 2, t_ref))
        out[name] = {"rel_l2": float(np.sqrt(np.trapz(diff ** 2, t_ref)) / norm) if norm > 0 else None,
                     "peak": float(np.abs(diff).max()), "ref_norm": float(norm),
                     "ref_peak": float(np.abs(u_ref).max())}
    # a component ~1000x smaller than its monitor's largest, or ~1e4x smaller than the
    # scene's largest response, is round-off or a second-order effect: its relative error
    # is reported but not called the worst (loads compared with loads of the same unit)
    def group(name):       # a dynamic frame's quantities each alone (a body's travel in m
        q = column_quantity(name)                  # is not a panel's deflection)
        return name.rsplit(".", 1)[0], q if q in CARRIER_QUANTITIES else UNITS[q]

    mark_significant(out, group)
    return out


LOAD_FLOOR = 1e-2   # a load 100x below the scene's largest of its unit is a panel at rest


def mark_significant(errors: dict, group) -> None:
    """``significant`` per column: not ~1000x below its group's largest, and not ~1e4x
    (displacements) or ~100x (loads: a flat panel's clamp ringing at 1e-3 N m beside
    another's newtons) below the scene's largest of its unit."""
    for name, err in errors.items():
        unit = group(name)[1]
        scene_top = max(e["ref_norm"] for k, e in errors.items() if group(k)[1] == unit)
        top = max(e["ref_norm"] for k, e in errors.items() if group(k) == group(name))
        floor = 1e-4 if unit == "m" else LOAD_FLOOR
        err["significant"] = bool(top > 0 and err["ref_norm"] >= 1e-3 * top
                                  and err["ref_norm"] >= floor * scene_top)


def monitor_verdicts(errors: dict, model: str, lengths: dict, panels: dict) -> dict:
    """Per monitor, the number that says how good ``model`` is there.

    The dominant component is the one the model can represent with the largest reference
    norm; it is judged against the monitor's own panel (its length), not against the other
    panels: a monitor whose reference peak stays below ``AT_REST`` of the panel's length is
    at rest, and only its peak error in metres is meaningful. Components the model cannot
    represent are listed as such. A panel that failed in the model's run is unstable there.
    """
    verdicts: dict = {}
    for name, err in displacement_errors(errors).items():
        panel, monitor, comp = name.split(".")
        v = verdicts.setdefault(f"{panel}.{monitor}", {
            "panel": panel, "status": "ok", "component": None, "not_represented": []})
        if not represents(model, comp):
            v["not_represented"].append({"component": comp, "kind": kind(comp),
                                         "ref_peak": err["ref_peak"]})
        elif v["component"] is None or err["ref_norm"] > errors[f"{panel}.{monitor}."
                                                               f"{v['component']}"]["ref_norm"]:
            v["component"] = comp
    for key, v in verdicts.items():
        state = panels.get(v["panel"], {"stable": True})
        if not state["stable"]:
            v.update(status="unstable", t_reached=state["t_reached"])
            continue
        if v["component"] is None:
            v["status"] = "not represented"
            continue
        err = errors[f"{key}.{v['component']}"]
        v.update(rel_l2=err["rel_l2"], peak=err["peak"], ref_peak=err["ref_peak"])
        if err["ref_peak"] < AT_REST * lengths[v["panel"]]:
            v["status"] = "at rest"
    return verdicts


def compare(scene: Scene, models: list[str], mode_counts: list[int], out: Path,
            t_end: float | None = None, dt: float | None = None,
            use_cache: bool = True, quiet: bool = False,
            rtols: list[float] | None = None, dts: list[float] | None = None,
            solver: str = "auto") -> dict:
    """Run the reference model (the registry's, ``full``) once, tighter than any swept
    configuration, and every other model at every mode count and every tolerance
    (``rtols``) or step (``dts``) (:mod:`flexdyn.reports.sweep`); write ``report.json``,
    ``report.md``, ``error_vs_runtime.png`` and overlay plots."""
    report, ref, overlays = run_comparison(scene, models, mode_counts, out, t_end, dt,
                                           use_cache, quiet, rtols, dts, solver)
    write_report(report, out, ref, overlays)
    return report


def run_comparison(scene: Scene, models: list[str], mode_counts: list[int], out: Path,
                   t_end: float | None = None, dt: float | None = None,
                   use_cache: bool = True, quiet: bool = False,
                   rtols: list[float] | None = None, dts: list[float] | None = None,
                   solver: str = "auto") -> tuple[dict, object, dict]:
    """:func:`compare`'s runs, nothing written but the runs' directories: the report, the
    reference's ``RunResult`` and the overlays (per model and mode count a history)."""
    from flexdyn.progress import Stage

    reduced_models = [m for m in models if not registry.get(m, "--models").capabilities.reference]
    rtols = list(rtols or [])
    configs = [c for c in configurations(reduced_models, mode_counts, rtols, dts)
               if c.rtol is None or registry.get(c.model).capabilities.adaptive]
    try:
        knobs = reference_settings(rtols, dts, scene_dt=dt or scene.dt,
                                   adaptive=registry.reference().capabilities.adaptive)
    except ValueError as exc:
        raise InputError("--rtol", f"{exc}: give --dt or the scene key dt") from None
    out = output.prepare_output_dir(out)
    base = RunOptions(t_end=t_end, dt=dt, use_cache=use_cache, plots=False, quiet=True,
                      solver=solver)
    overlays: dict = {}
    with Stage("compare", 1 + len(configs), enabled=not quiet) as stage:
        ref = _run_reference(scene, base, knobs, out, quiet, stage)
        result = run_sweep(scene, lambda c: _run_config(scene, base, ref, c, out, overlays),
                           knobs, configs, stage)
    report = make_report(scene, ref, result["entries"])
    report["sweep"] = result["sweep"]
    return report, ref, overlays


def make_report(scene: Scene, ref, entries: list[dict]) -> dict:
    """``report.json``'s content: the reference run (a ``RunResult`` of the reference model,
    its history in its run directory) and the entries (:func:`reduced_entry`)."""
    return {"scene": scene.name,
            "reference": {"model": ref.summary["model"], "wall_time_s": ref.summary["wall_time_s"],
                          "history": str(Path(ref.out.name) / "history.csv"),
                          "t_end": ref.summary["t_reached"],
                          "stable": ref.summary["stable"], "reason": ref.summary["reason"],
                          "meshes": {name: mesh_text(p.mesh) for name, p in scene.panels.items()}},
            "monitors": list(dict.fromkeys(c.rsplit(".", 1)[0] for c in ref.columns
                                           if column_quantity(c) == "displacement")),
            "entries": entries}


def write_report(report: dict, out: Path, ref, overlays: dict) -> None:
    """``report.json``, ``report.md``, ``error_vs_runtime.png`` and ``overlays/`` in out."""
    output.write_json_atomic(out / "report.json", report)
    if output.is_root():
        output.write_text_atomic(out / "report.md", report_markdown(report))
        from flexdyn.reports.sweep_plot import plot_pareto
        from flexdyn.plots import plot_histories
        plot_pareto(report, out / "error_vs_runtime.png")
        plot_histories(ref.columns, ref.history, out / "overlays",
                       title=f"{report['scene']}: full (solid)", overlays=overlays)


def report_models(scene: Scene, results: dict, out: Path, monitor: str,
                  component: str) -> tuple[dict, dict]:
    """The demos' report of one run per model (``results``: model -> RunResult): every
    other model's entry against the reference's, ``report.*`` and ``overlays/``
    (:func:`write_report`; none without the reference's run), and one figure per panel of
    ``monitor``'s ``component`` in every model (``figures/``). Returns (entries, figures)."""
    from flexdyn.plots import plot_models

    reference = registry.reference().name
    ref = results.get(reference)
    entries = {m: reduced_entry(scene, r, ref) for m, r in results.items()
               if ref is not None and m != reference}
    if ref is not None:
        overlays = {m: (r.columns, r.history) for m, r in results.items()
                    if m != reference and r.summary["stable"]}
        write_report(make_report(scene, ref, list(entries.values())), out, ref, overlays)
    runs = {m: (r.columns, r.history, r.summary["panels"]) for m, r in results.items()}
    figures = plot_models(runs, monitor, component, out / "figures",
                          title=f"{scene.name}: every model", reference=reference)
    return entries, figures


def reduced_entry(scene: Scene, res, ref, n: int | None = None) -> dict:
    """A reduced run (``RunResult``) against the full reference: its errors per monitored
    component, each monitor's verdict, wall times and speed-up (FORMULATION.md section 6)."""
    s, w = res.summary, res.summary["wall_time_s"]
    lengths = {p.name: p.length for p in scene.panels.values()}
    errors = history_errors(res.columns, res.history, ref.columns, ref.history)
    ref_w = ref.summary["wall_time_s"]
    return {
        "model": s["model"], "n_modes": n if n is not None else max(s["n_modes"].values()),
        "stable": s["stable"], "reason": s["reason"], "wall_time_s": w,
        "speedup": {"online": ref_w["online"] / max(w["online"], 1e-12),
                    "total": sum(ref_w.values()) / max(w["online"] + w["offline"], 1e-12)},
        "history": str(Path(res.out.name) / "history.csv"),
        "panels": s["panels"], "errors": errors,
        "axial_shortening": represents(s["model"], AXIAL),
        "monitors": monitor_verdicts(errors, s["model"], lengths, s["panels"])}


def _run_reference(scene: Scene, base: RunOptions, knobs, out: Path, quiet: bool, stage):
    """The reference model's run at the sweep's reference knobs (``sweep.ReferenceSettings``)."""
    reference = registry.reference()
    stage.step("full-order reference")
    return registry.run(scene, replace(base, model=reference.name, out=out / reference.name,
                                       plots=True, quiet=quiet, dt=knobs.dt or base.dt,
                                       rtol=knobs.rtol))


def _run_config(scene: Scene, base: RunOptions, ref, config, out: Path, overlays: dict) -> dict:
    """One configuration of the sweep (``sweep.Config``) on the reference's output times, as
    an entry; the overlays keep per model and mode count the last (tightest) stable one."""
    output_dt = float(ref.history[1, 0] - ref.history[0, 0]) if len(ref.history) > 1 else None
    opts = replace(base, model=config.model, n=config.n, out=out / config.name,
                   t_end=ref.summary["t_reached"], dt=config.dt or base.dt or ref.summary["dt"],
                   rtol=config.rtol, output_dt=output_dt)
    res = registry.run(scene, opts)
    if res.summary["stable"]:  # an unstable run is in the table with its reason
        overlays[f"{config.model} n={config.n}"] = (res.columns, res.history)
    return reduced_entry(scene, res, ref, config.n)


def verdict_cell(v: dict | None) -> str:
    """One table cell: the dominant component and its error, or why there is none."""
    if v is None:
        return "-"
    if v["status"] == "unstable":
        return f"unstable (stopped at t = {v['t_reached']:.4g} s)"
    if v["status"] == "not represented":
        return "not represented"
    if v["status"] == "at rest":
        return (f"at rest: {v['component']} peak {v['ref_peak']:.2g} m, "
                f"error {v['peak']:.2g} m")
    rel = "-" if v["rel_l2"] is None else f"{v['rel_l2']:.3g}"
    return f"{v['component']}: {rel}"


def _not_represented_lines(report: dict) -> list[str]:
    """Which models cannot show which components, with the reference's peaks."""
    missing: dict = {}
    for e in report["entries"]:
        for key, v in e.get("monitors", {}).items():
            for c in v["not_represented"]:
                item = missing.setdefault((c["kind"], c["component"]), {"models": set(), "peaks": {}})
                item["models"].add(e["model"])
                item["peaks"][key] = c["ref_peak"]
    lines = []
    for (what, comp), item in missing.items():
        label = ("axial: the stretch and the shortening along the panel's length, which a "
                 "basis of bending modes does not carry" if what == "axial" else what)
        peaks = ", ".join(f"{k} {p:.3g} m" for k, p in item["peaks"].items())
        lines.append(f"- {comp} ({label}) is not represented by "
                     f"{', '.join(sorted(item['models']))}; the reference's peaks: {peaks}. "
                     "It is not in the numbers above.")
    return lines


def _details(e: dict) -> str:
    """One entry's per-component errors (relative L2 / peak in m), annotated."""
    if not e["errors"]:
        return f"unstable: {e['reason']}"
    parts = []
    for k, v in displacement_errors(e["errors"]).items():
        key, comp = k.rsplit(".", 1)
        verdict = e.get("monitors", {}).get(key, {})
        top = max(x["ref_norm"] for n, x in e["errors"].items() if n.rsplit(".", 1)[0] == key)
        rel = "-" if v["rel_l2"] is None else f"{v['rel_l2']:.3g}"
        note = (" (not represented)" if not represents_kind(e.get("axial_shortening", True), comp)
                else f" ({verdict['status']})" if verdict.get("status", "ok") != "ok"
                else " (ref. ~0)" if v["ref_norm"] < 1e-3 * top else "")
        parts.append(f"{k}: {rel} / {v['peak']:.3g}{note}")
    worst = worst_component_error(e)
    head = f"worst represented component {worst:.3g}; " if worst is not None else ""
    tail = f"; unstable: {e['reason']}" if not e["stable"] else ""
    return head + ", ".join(parts) + tail


def displacement_errors(errors: dict) -> dict:
    """The monitor displacement columns of an entry's errors (not the loads)."""
    return {k: v for k, v in errors.items() if column_quantity(k) == "displacement"}


def report_markdown(report: dict) -> str:
    """``report.md``: one row per model and mode count, one column per monitor."""
    ref = report["reference"]
    w = ref["wall_time_s"]
    monitors = report.get("monitors") or sorted({k for e in report["entries"]
                                                 for k in e.get("monitors", {})})
    lines = [f"# Comparison report: {report['scene']}", "",
             f"Reference: full-order nonlinear model, t = 0..{ref['t_end']:.4g} s, "
             f"offline {w['offline']:.3g} s, online {w['online']:.3g} s."
             + ("" if ref.get("stable", True) else f" It failed: {ref.get('reason', '')}"), "",
             "Every model on the same mesh: "
             + "; ".join(f"{k} {v}" for k, v in ref.get("meshes", {}).items())
             + ". These are model errors; how far the mesh is from converged: `flexdyn check` "
             "(one refinement), `flexdyn converge`, `compare --meshes`.", "",
             "| model | modes | stable | offline (s) | online (s) | speed-up (online) | "
             + " | ".join(monitors) + " |",
             "|---|---|---|---|---|---|" + "---|" * len(monitors)]
    for e in report["entries"]:
        cells = [verdict_cell(e.get("monitors", {}).get(m)) for m in monitors]
        lines.append(f"| {e['model']} | {e['n_modes']}{knob_text(e)} | {e['stable']} | "
                     f"{e['wall_time_s']['offline']:.3g} | {e['wall_time_s']['online']:.3g} | "
                     f"{e['speedup']['online']:.3g} | " + " | ".join(cells) + " |")
    lines += ["", "Each monitor's cell: its dominant component (panel axes: u1 along the "
              "panel's length, u3 out of its plane; the largest the model can represent) and "
              "the relative L2 error of its history against the full model. \"at rest\": the "
              f"reference stays below {AT_REST:g} of that panel's length, so only the peak "
              "error in metres means something. \"unstable\": that panel failed in the "
              "model's run (reason below).", ""]
    lines += _not_represented_lines(report)
    lines += ["", "Errors per monitored component (relative L2 over the history / peak in m):",
              ""]
    lines += [f"- **{e['model']}, n = {e['n_modes']}{knob_text(e)}**: {_details(e)}"
              for e in report["entries"]]
    return "\n".join(lines + load_error_lines(report) + sweep_report_lines(report)) + "\n"


def load_error_lines(report: dict) -> list[str]:
    """Markdown table of the clamp-load and drive-torque errors (FORMULATION.md section 7):
    per quantity, the worst relative L2 over the significant columns and the worst peak
    error, in the quantity's unit."""
    kinds = list(LOAD_QUANTITIES)
    if not any(column_quantity(k) in kinds for e in report["entries"] for k in e["errors"]):
        return carrier_error_lines(report)
    lines = ["", "Loads on the frames (relative L2 over the history / peak error):", "",
             "| model | modes | " + " | ".join(f"{q} ({UNITS[q]})" for q in kinds) + " |",
             "|---|---|" + "---|" * len(kinds)]
    for e in report["entries"]:
        cells = []
        for q in kinds:
            errs = [v for k, v in e["errors"].items() if column_quantity(k) == q]
            rel = [v["rel_l2"] for v in errs if v["rel_l2"] is not None and v["significant"]]
            worst = f"{max(rel):.3g}" if rel else "-"
            cells.append("unstable" if not e["stable"] else "-" if not errs else
                         f"{worst} / {max(v['peak'] for v in errs):.3g}")
        lines.append(f"| {e['model']} | {e['n_modes']}{knob_text(e)} | " + " | ".join(cells) + " |")
    return lines + carrier_error_lines(report)


def carrier_error_lines(report: dict) -> list[str]:
    """Markdown table of the dynamic frames' motion and the system's angular momentum
    against the reference (FORMULATION.md section 10): per column, relative L2 / peak error
    in its unit."""
    names = list(dict.fromkeys(k for e in report["entries"] for k in e["errors"]
                               if column_quantity(k) in CARRIER_QUANTITIES))
    if not names:
        return []
    units = [UNITS[column_quantity(n)] for n in names]
    lines = ["", "The carrier's motion (relative L2 over the history / peak error):", "",
             "| model | modes | " + " | ".join(f"{n} ({u})" for n, u in zip(names, units))
             + " |", "|---|---|" + "---|" * len(names)]
    for e in report["entries"]:
        cells = []
        for n in names:
            v = e["errors"].get(n)
            cells.append("unstable" if not e["stable"] else "-" if v is None else
                         f"{'-' if v['rel_l2'] is None else format(v['rel_l2'], '.3g')} / "
                         f"{v['peak']:.3g}")
        lines.append(f"| {e['model']} | {e['n_modes']}{knob_text(e)} | " + " | ".join(cells)
                     + " |")
    return lines
