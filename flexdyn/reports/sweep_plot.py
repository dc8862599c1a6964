"""Picture of an accuracy sweep: error against cost, every configuration and the Pareto
front of each model (FORMULATION.md sections 6 and 9; :mod:`flexdyn.reports.sweep`).

The style is :mod:`flexdyn.plots`'s (matplotlib imported only when drawing, Agg backend).
"""

from __future__ import annotations

from pathlib import Path

from flexdyn.reports.sweep import (THRESHOLDS, entry_config, entry_cost, entry_label, main_error,
                                   model_front)

MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")
OFFSETS = ((3, 3), (3, -9), (-3, 3), (-3, -9))   # points' labels, staggered: near points
COSTS = (("online", "online wall time (s)"), ("total", "offline + online wall time (s)"))


def _model_style(models: list[str]) -> dict:
    """A marker and a colour per model, in order of appearance."""
    return {m: (MARKERS[i % len(MARKERS)], f"C{i % 10}") for i, m in enumerate(models)}


def _draw_cost_axis(ax, report: dict, cost: str, styles: dict) -> None:
    """One panel of :func:`plot_pareto`: the configurations, the fronts, the reference."""
    entries = report["entries"]
    for model, (marker, color) in styles.items():
        pts = sorted((entry_cost(e, cost), max(main_error(e), 1e-16),
                      entry_config(e).short_label) for e in entries
                     if e["model"] == model and main_error(e) is not None)
        if not pts:
            continue
        x, y, _ = zip(*pts)
        ax.scatter(x, y, marker=marker, color=color, s=22, zorder=3,
                   label=f"{model}: configurations (n/rtol)")
        for i, (xi, yi, label) in enumerate(pts):
            dx, dy = OFFSETS[i % len(OFFSETS)]
            ax.annotate(label, (xi, yi), fontsize=6, xytext=(dx, dy), color=color,
                        textcoords="offset points", ha="left" if dx > 0 else "right")
        front = model_front(entries, model, cost)
        ax.plot([entry_cost(e, cost) for e in front], [max(main_error(e), 1e-16) for e in front],
                "-", color=color, lw=1.2, label=f"{model}: Pareto front")
    ref = report.get("reference", {}).get("wall_time_s")
    if ref:
        ax.axvline(ref["online"] if cost == "online" else ref["online"] + ref["offline"],
                   color="k", ls=":", lw=1, label="reference")
    for level in THRESHOLDS:
        ax.axhline(level, color="0.5", ls="--", lw=0.7)
        ax.text(1.0, level, f"{100 * level:g} %", color="0.4", fontsize=7, ha="right",
                va="bottom", transform=ax.get_yaxis_transform())
    ax.set_xscale("log")
    ax.set_yscale("log")


def _draw_mesh_axis(ax, meshes: dict, styles: dict) -> None:
    """The mesh configurations (``compare --meshes``, :mod:`flexdyn.reports.mesh_sweep`): each run's
    total error (against the extrapolated value, else against full on the finest mesh)
    at each mesh against its total wall time, a line per model and configuration."""
    against = "the extrapolated value" if meshes["extrapolated"] else "full on the finest mesh"
    series: dict = {}
    for e in meshes["entries"]:
        err = e["total_error"] if meshes["extrapolated"] else e["error_vs_finest_full"]
        if err is not None:
            w = e["wall_time_s"]
            series.setdefault((e["model"], e["label"]), []).append(
                (w["online"] + w["offline"], max(err, 1e-16), e["mesh"]))
    for (model, config), pts in series.items():
        marker, color = styles.get(model, ("x", "k"))
        x, y, names = zip(*pts)
        ax.plot(x, y, marker=marker, color=color, ms=4, lw=1,
                label=f"{model} (each mesh)" if config == "reference" else f"{model} {config}")
        for xi, yi, name in zip(x, y, names):
            ax.annotate(name, (xi, yi), fontsize=6, xytext=(3, 3), color=color,
                        textcoords="offset points")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("offline + online wall time (s), per mesh")
    ax.set_ylabel(f"total relative L2 error against {against}")
    if series:
        ax.legend(loc="best", fontsize=7)
    ax.set_title("mesh configurations", fontsize=9)


def plot_pareto(report: dict, path: Path, meshes: dict | None = None) -> Path:
    """Main error (largest relative L2 error over the moving monitors' dominant
    components) of every stable configuration against its online and its total wall time
    (log-log): per model one marker style, each point labelled with its mode count and
    step knob; the model's Pareto front as a line; 1 % and 0.1 % dashed. Unstable
    configurations are named in the legend. With ``meshes`` (``compare --meshes``'s
    report; ``report`` is then its finest mesh's), a third panel: the mesh configurations
    (:func:`_draw_mesh_axis`)."""
    from flexdyn.plots import _pyplot, save_figure

    plt = _pyplot()
    entries = report["entries"]
    reference = report.get("reference", {}).get("model")
    models = [e["model"] for e in entries] + ([reference] if reference else [])
    styles = _model_style(list(dict.fromkeys(models)))
    panels = 2 + (meshes is not None)
    fig, axes = plt.subplots(1, panels, figsize=(5 * panels, 4.4))
    for ax, (cost, label) in zip(axes, COSTS):
        _draw_cost_axis(ax, report, cost, styles)
        ax.set_xlabel(label)
    axes[1].sharey(axes[0])
    where = f" on mesh {meshes['meshes'][-1]['mesh']}" if meshes else ""
    axes[0].set_ylabel(f"main relative L2 error against the reference{where}")
    unstable = [f"{e['model']} {entry_label(e)}" for e in entries if not e.get("stable", False)]
    if unstable:
        axes[1].plot([], [], " ", label="unstable: " + "; ".join(unstable))
    if any(ax.has_data() for ax in axes[:2]):
        axes[1].legend(loc="best", fontsize=7)
    if meshes is not None:
        _draw_mesh_axis(axes[2], meshes, styles)
    fig.suptitle(f"{report.get('scene', '')}: error against cost, every configuration{where}")
    return save_figure(fig, path)
