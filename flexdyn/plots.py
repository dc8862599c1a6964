"""Stage 10: pictures. Monitor histories, Campbell diagrams, error against cost.

One style for all: matplotlib's Agg backend (headless), labelled axes with units,
displacement components named in the panel's own axes. A leaf beside :mod:`flexdyn.output`
(it reads only :mod:`flexdyn.columns`): the driver writes a run's ``plots/`` with it, the
reports their figures, so imports flow downwards only.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update({"figure.dpi": 110, "axes.grid": True, "grid.alpha": 0.3,
                         "axes.spines.top": False, "axes.spines.right": False,
                         "font.size": 9, "legend.fontsize": 8})
    return plt



def save_figure(fig, path: Path) -> Path:
    """Lay out, write (its directory made) and close a figure: the one way figures end."""
    plt = _pyplot()
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return Path(path)

def _by_panel(columns: list[str]) -> dict:
    from flexdyn.columns import column_quantity

    panels: dict = {}
    for j, name in enumerate(columns):
        if column_quantity(name) != "displacement":
            continue  # clamp loads and torques: plot_loads
        panel = name.split(".")[0]
        panels.setdefault(panel, []).append((j, name))
    return panels


def plot_histories(columns: list[str], data: np.ndarray, directory: Path, title: str = "",
                   overlays: dict | None = None) -> list[Path]:
    """One figure per panel: every monitor component against time (the paper's Figs. 4-5);
    and ``loads.png`` with the clamp loads and drive torques, if the history has them.

    ``overlays`` maps a label to (columns, data) of other runs drawn dashed on the same axes.
    """
    from flexdyn.columns import column_quantity

    plt = _pyplot()
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    written = []
    for panel, cols in _by_panel(columns).items():
        fig, axes = plt.subplots(3, 1, figsize=(7, 6), sharex=True)
        for k, ax in enumerate(axes):
            for j, name in cols:
                if not name.endswith(f".u{k + 1}"):
                    continue
                monitor = name.split(".")[1]
                ax.plot(data[:, 0], data[:, j + 1], lw=1.2, label=monitor)
                for label, (ocols, odata) in (overlays or {}).items():
                    if name in ocols:
                        i = ocols.index(name)
                        ax.plot(odata[:, 0], odata[:, i + 1], "--", lw=1, label=f"{monitor} ({label})")
            ax.set_ylabel(f"u{k + 1} (m)\npanel x{k + 1}")
            if ax.lines:
                ax.legend(loc="best")
        axes[-1].set_xlabel("t (s)")
        fig.suptitle(f"{title} - panel {panel}" if title else f"panel {panel}")
        written.append(save_figure(fig, directory / f"{panel}.png"))
    if any(column_quantity(c) != "displacement" for c in columns):  # issue 12
        name = "loads.png" if "loads" not in _by_panel(columns) else "loads.frames.png"
        written.append(plot_loads(columns, data, directory / name, title, overlays))
    if _carrier_axes(columns):
        written.append(plot_carrier(columns, data, directory / "carrier.png", title, overlays))
    return written


def _carrier_axes(columns: list[str]) -> list[tuple[str, list[str]]]:
    """(label, columns) per subplot of ``plot_carrier``: each dynamic frame's quantities
    (angle, rate, ...; a free body's attitude quaternion and position left out), then the
    system's angular momentum."""
    from flexdyn.columns import CARRIER_QUANTITIES, UNITS, column_quantity

    groups: dict = {}
    for c in columns:
        q = column_quantity(c)
        if q in CARRIER_QUANTITIES and q not in ("attitude", "position"):
            groups.setdefault((c.split(".")[0], q), []).append(c)
    return [(f"{frame}: {q} ({UNITS[q]})", names) for (frame, q), names in groups.items()]


def plot_carrier(columns: list[str], data: np.ndarray, path: Path, title: str = "",
                 overlays: dict | None = None) -> Path:
    """The dynamic frames' motion and the system's angular momentum against time
    (FORMULATION.md section 10); ``overlays`` as in :func:`plot_histories`."""
    plt = _pyplot()
    spec = _carrier_axes(columns)
    fig, axes = plt.subplots(len(spec), 1, figsize=(7, 1.9 * len(spec) + 0.6), sharex=True,
                             squeeze=False)
    for ax, (label, names) in zip(axes[:, 0], spec):
        for i, name in enumerate(names):
            ax.plot(data[:, 0], data[:, columns.index(name) + 1], lw=1.2, color=f"C{i}",
                    label=name.split(".")[-1])
            for olabel, (ocols, odata) in (overlays or {}).items():
                if name in ocols:
                    ax.plot(odata[:, 0], odata[:, ocols.index(name) + 1], "--", lw=1,
                            color=f"C{i}", alpha=0.7, label=f"{name.split('.')[-1]} ({olabel})")
        ax.set_ylabel(label, fontsize=8)
        ax.legend(loc="best", ncol=3, fontsize=7)
    axes[-1, 0].set_xlabel("t (s)")
    fig.suptitle(f"{title} - the carrier" if title else "the carrier")
    return save_figure(fig, path)


def _load_axes(columns: list[str]) -> list[tuple[str, list[str]]]:
    """(label, columns) per subplot of ``plot_loads``: each panel's clamp force and moment,
    then the drive torques."""
    from flexdyn.columns import COMPONENTS

    panels = list(dict.fromkeys(c.split(".")[0] for c in columns if ".clamp." in c))
    axes = []
    for p in panels:
        axes.append((f"{p}: clamp force (N)", [f"{p}.clamp.{k}" for k in COMPONENTS[:3]]))
        axes.append((f"{p}: clamp moment (N m)", [f"{p}.clamp.{k}" for k in COMPONENTS[3:]]))
    torques = [c for c in columns if c.endswith(".torque")]
    if torques:
        axes.append(("drive torque (N m)", torques))
    return axes


def plot_loads(columns: list[str], data: np.ndarray, path: Path, title: str = "",
               overlays: dict | None = None) -> Path:
    """Clamp loads on each panel's frame (frame components) and drive torques against time
    (FORMULATION.md section 7); ``overlays`` as in :func:`plot_histories`."""
    plt = _pyplot()
    axes_spec = _load_axes(columns)
    fig, axes = plt.subplots(len(axes_spec), 1, figsize=(7, 1.9 * len(axes_spec) + 0.6),
                             sharex=True, squeeze=False)
    for ax, (label, names) in zip(axes[:, 0], axes_spec):
        for i, name in enumerate(names):
            short = name.split(".")[-1] if ".clamp." in name else name.split(".")[0]
            ax.plot(data[:, 0], data[:, columns.index(name) + 1], lw=1.2, color=f"C{i}",
                    label=short)
            for olabel, (ocols, odata) in (overlays or {}).items():
                if name in ocols:
                    ax.plot(odata[:, 0], odata[:, ocols.index(name) + 1], "--", lw=1,
                            color=f"C{i}", alpha=0.7, label=f"{short} ({olabel})")
        ax.set_ylabel(label, fontsize=8)
        ax.legend(loc="best", ncol=3)
    axes[-1, 0].set_xlabel("t (s)")
    fig.suptitle(f"{title} - loads on the frames" if title else "loads on the frames")
    return save_figure(fig, path)


def plot_campbell(speeds: np.ndarray, freqs_hz: np.ndarray, path: Path, title: str = "") -> Path:
    """Frequencies (Hz) against spin rate (rad/s) with the 1x and 2x spin lines."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 4.5))
    for i in range(freqs_hz.shape[1]):
        ax.plot(speeds, freqs_hz[:, i], "o-", ms=3, lw=1.2, color=f"C{i % 10}")
    spin_hz = speeds / (2 * np.pi)
    for m, style in ((1, ":"), (2, "-.")):
        ax.plot(speeds, m * spin_hz, style, color="k", lw=1, label=f"{m}x spin")
    ax.set_xlabel("spin rate (rad/s)")
    ax.set_ylabel("frequency (Hz)")
    ax.set_ylim(bottom=0)
    ax.legend(loc="upper left")
    ax.set_title(title or "Campbell diagram")
    return save_figure(fig, path)


def plot_models(runs: dict, monitor: str, component: str, directory: Path,
                title: str, reference: str) -> dict[str, Path]:
    """One figure per panel: ``monitor``'s ``component`` against time, every model overlaid
    (the paper's Figs. 4-5 are the plates' centre deflections).

    Parameters
    ----------
    runs
        Label -> (columns, data, panels): a run's history and its per-panel states
        (``summary.json``'s ``panels``). The label ``reference`` is drawn solid black, the
        others dashed. A panel that failed in a run is drawn up to where it stopped (a dotted
        line there), and the axes are scaled to the runs in which it did not fail.

    Returns
    -------
    Panel name -> the figure's path (``PANEL_MONITOR_COMPONENT.png``).
    """
    plt = _pyplot()
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    panels = list(dict.fromkeys(c.split(".")[0] for cols, _, _ in runs.values() for c in cols
                                if c.endswith(f".{monitor}.{component}")))
    written = {}
    for panel in panels:
        name = f"{panel}.{monitor}.{component}"
        fig, ax = plt.subplots(figsize=(7, 3.6))
        span = []
        for i, (label, (cols, data, states)) in enumerate(runs.items()):
            if name not in cols:
                continue
            t, u = data[:, 0], data[:, cols.index(name) + 1]
            state = states.get(panel, {"stable": True})
            style = {"color": "k", "lw": 1.6} if label == reference else {"ls": "--", "lw": 1.2,
                                                                       "color": f"C{i}"}
            if state["stable"]:
                span += [np.nanmin(u), np.nanmax(u)]
                ax.plot(t, u, label=label, **style)
                continue
            ax.plot(t, u, label=f"{label} (unstable from t = {state['t_reached']:.3g} s)",
                    **style)
            ax.axvline(state["t_reached"], ls=":", lw=1, color=style["color"])
        if span:
            lo, hi = min(span), max(span)
            pad = 0.08 * (hi - lo) if hi > lo else max(abs(hi), 1e-12)
            ax.set_ylim(lo - pad, hi + pad)
        ax.set_xlabel("t (s)")
        ax.set_ylabel(f"{component} (m)\n{monitor}, panel x{component[1]}")
        ax.legend(loc="best")
        ax.set_title(f"{title} - panel {panel}, {monitor} {component}" if title
                     else f"panel {panel}, {monitor} {component}")
        written[panel] = save_figure(fig, directory / f"{panel}_{monitor}_{component}.png")
    return written
