# %% [markdown]
# # A solar-array wing on a slewing spacecraft, every model
#
# A spacecraft bus slews 90 degrees about its pitch axis in 30 s, rest to rest
# (rate = (Theta/T) (1 - cos(2 pi t / T)), ``scene.toml``), then holds still for 10 s. It
# carries a deployed solar-array wing: a yoke with a cutout and three 1.2 m x 1.0 m panels,
# drawn in gmsh as one surface joined along the hinge lines (``meshes/solar_wing.geo``:
# latched, as after deployment), extruded by flexdyn into one layer of hexahedra and clamped
# at the yoke's root (FORMULATION.md section 12; README, "Panels drawn in gmsh").
#
# The pitch axis lies in the wing's plane, across its length: the slew's angular
# acceleration pushes the wing out of its plane (its first mode, 0.52 Hz), and its rate,
# at most 0.1 rad/s, is far below that mode's 3.2 rad/s, so the motion-induced stiffness
# K_G matters little: ``linear``, ``kg`` and ``nl`` should all follow ``full`` closely. What
# a pointing engineer reads here: the tip's peak deflection during the slew, and the
# residual vibration once the bus holds still (after 30 s).
#
# Run: ``python demos/solar_wing/run_demo.py`` (a few minutes, the full model most of it);
# ``--coarse`` is a quick version (larger quadratic elements, fewer modes, 12 s; the tests
# use it). It prints one table and writes, under ``--out``: ``fig_wing_tip.png`` (every model's
# tip deflection), ``report.md`` / ``report.json`` / ``error_vs_runtime.png`` and one run
# directory per model.

# %%
from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent.parent))

from flexdyn import models  # noqa: E402
from flexdyn.errors import FlexdynError  # noqa: E402
from flexdyn.input.scene import load_scene, write_scene  # noqa: E402
from flexdyn.models.driver import RunOptions  # noqa: E402
from flexdyn.reports.compare import report_models, verdict_cell  # noqa: E402

DT = 0.02              # s: every model's step (the first mode's period is 1.9 s)
T_SLEW = 30.0          # s: the slew's end (scene.toml)
MONITOR, DEFLECTION = "tip", "u3"
COARSE_T_END = 12.0


def coarse_scene(directory: Path) -> Path:
    """The scene with larger elements and fewer modes (for tests), written beside the runs."""
    return write_scene(HERE / "scene.toml", {"panels.wing.mesh.size": 0.5,
                                             "panels.wing.mesh.order": 2,
                                             "panels.wing.n_modes": 4},
                       directory / "scene_coarse.toml")


# %% [markdown]
# Every model runs over the whole horizon at the same fixed 20 ms steps (so the table
# compares models, not steps) into its own directory.

# %%
def run_model(scene, model: str, out: Path, t_end: float | None):
    opts = RunOptions(model=model, out=out / model, t_end=t_end, quiet=True, dt=DT)
    return models.run(scene, opts)


def tip(res) -> tuple[np.ndarray, np.ndarray]:
    """The tip's out-of-plane deflection history (t, u3)."""
    j = res.columns.index(f"wing.{MONITOR}.{DEFLECTION}") + 1
    return res.history[:, 0], res.history[:, j]


def row(model: str, res, entry: dict | None) -> str:
    """One table row: status, peak tip deflection, the residual vibration after the slew,
    the error against full, the wall time."""
    s = res.summary
    t, u = tip(res)
    after = t > T_SLEW
    residual = f"{np.abs(u[after]).max():.3g}" if after.any() else "-"
    peak = s["peaks"][f"wing.{MONITOR}.{DEFLECTION}"]
    error = ("reference" if model == models.reference().name else
             verdict_cell(entry["monitors"].get(f"wing.{MONITOR}")) if entry else "-")
    w = s["wall_time_s"]
    status = "stable" if s["stable"] else s["reason"][:60]
    return (f"| {model} | {status} | {peak['value']:.4g} at {peak['time']:.3g} s | {residual} "
            f"| {error} | {w['offline']:.3g} + {w['online']:.3g} |")


def table(results: dict, entries: dict) -> str:
    head = ("| model | status | peak tip u3 (m) | tip u3 after the slew, max (m) | vs full "
            "| wall time (s): offline + online |")
    lines = [head, "|---" * 6 + "|"]
    lines += [row(m, r, entries.get(m)) for m, r in results.items()]
    return "\n".join(lines) + "\n"


def report(scene, results: dict, out: Path) -> dict:
    """report.md/json, error_vs_runtime.png and the tip figure; the reduced entries."""
    entries, figures = report_models(scene, results, out, MONITOR, DEFLECTION)
    for panel, path in figures.items():
        shutil.copyfile(path, out / f"fig_{panel}_{MONITOR}.png")
    return entries


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="a solar-array wing on a slewing bus")
    parser.add_argument("--coarse", action="store_true",
                        help=f"mesh size 0.5, Q2, 4 modes, {COARSE_T_END:g} s (for tests)")
    parser.add_argument("--out", type=Path, default=Path("results") / "solar_wing")
    parser.add_argument("--t-end", type=float, default=None, help="end time (s)")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    t_end = args.t_end or (COARSE_T_END if args.coarse else None)
    try:
        args.out.mkdir(parents=True, exist_ok=True)
        scene = load_scene(coarse_scene(args.out) if args.coarse else HERE / "scene.toml")
        results = {}
        for model in models.names():
            results[model] = res = run_model(scene, model, args.out, t_end)
            w = res.summary["wall_time_s"]
            print(f"{model}: t = 0..{res.summary['t_reached']:.4g} s, "
                  f"{'stable' if res.summary['stable'] else 'unstable'}, offline "
                  f"{w['offline']:.3g} s, online {w['online']:.3g} s", flush=True)
        entries = report(scene, results, args.out)
    except (FlexdynError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return getattr(exc, "exit_status", 2)
    text = table(results, entries)
    (args.out / "table.md").write_text(text)
    print("\n" + text)
    print(f"figure: {args.out / f'fig_wing_{MONITOR}.png'}; report: {args.out / 'report.md'}")
    print(f"demo wall time {time.perf_counter() - start:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
