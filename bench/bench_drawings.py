"""Benchmark: panels drawn in gmsh (issue 19). Prints numbers; not a test.

1. Every drawing shipped in ``meshes/`` (``*.geo``) at three mesh sizes, each case in its own
   process (cold: no mesh cache, FFCx's form cache warm): cells, dofs, the time to mesh
   it (``write_mesh``: gmsh, the checks, the extrusion, the file), to build the panel's
   model (mesh read and distributed, K and M assembled, the thickness basis) and to solve
   its lowest ``N_MODES`` modes, the first frequency and the peak memory.
2. The solar-wing demo (``demos/solar_wing``, if present), every model: offline and online
   wall time, and each reduced model against ``full``: the relative L2 error over the run
   of the tip's u3 and the largest relative L2 error over the significant columns of the
   history (monitors and clamp loads; ``reports.compare.history_errors``).
   ``--demo coarse`` (the default: the demo's ``--coarse`` scene, size 0.5, Q2, 4 modes,
   12 s), ``--demo full`` (its own scene, 40 s: about 6 minutes), ``--demo none``.

Run: ``.venv/bin/python bench/bench_drawings.py [--demo coarse|full|none]`` (the default
run takes about three minutes on 2 cores).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
N_MODES = 10
# drawing: (panel keys, the two sizes)
CASES = {
    "plate_with_cutout.geo": ('clamp = "root"\nthickness = 0.005\nmesh = {size = %g, order = 2}',
                              (0.1, 0.05, 0.025)),
    "swept_blade.geo": ('clamp = "root"\nmesh = {size = %g, order = 2}', (0.05, 0.025, 0.0125)),
    "solar_wing.geo": ('clamp = "root"\nthickness = 0.025\nmesh = {size = %g, order = 3}',
                       (0.5, 0.25, 0.125)),
}

CHILD = r"""
import json, resource, sys, time
from flexdyn.input.scene import load_scene
from flexdyn.fem.mesh import element_quality, write_mesh
from flexdyn.fem.modes import build_panel_model, solve_modes
panel = load_scene(sys.argv[1]).panels["p"]
t0 = time.perf_counter(); write_mesh(panel, force=True); t_mesh = time.perf_counter() - t0
t0 = time.perf_counter(); model = build_panel_model(panel); t_build = time.perf_counter() - t0
modes = solve_modes(model, int(sys.argv[2]))
print(json.dumps({"cells": element_quality(panel).cells, "dofs": model.n_dofs,
                  "mesh_s": t_mesh, "build_s": t_build, "modes_s": modes.wall_time_s,
                  "f1_hz": float(modes.frequencies_hz[0]), "solver": model.solver,
                  "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""

SCENE = """\
name = "bench_drawing"
t_end = 1.0
[materials.al]
E = 7e10
nu = 0.3
rho = 2700.0
[frames.hub]
[panels.p]
frame = "hub"
geometry = "{geometry}"
material = "al"
"""


def drawings(tmp: Path) -> None:
    env = dict(os.environ, FLEXDYN_MESH_DIR=str(tmp / "meshes"))
    print(f"{'drawing':>22} {'size':>6} {'cells':>7} {'dofs':>7} {'mesh (s)':>9} "
          f"{'build (s)':>9} {'modes (s)':>9} {'f1 (Hz)':>9} {'peak MB':>8}")
    for name, (keys, sizes) in CASES.items():
        for size in sizes:
            path = tmp / f"{Path(name).stem}-{size:g}.toml"
            path.write_text(SCENE.format(geometry=ROOT / "meshes" / name) + keys % size + "\n")
            out = subprocess.run([sys.executable, "-c", CHILD, str(path), str(N_MODES)],
                                 env=env, cwd=ROOT, capture_output=True, text=True)
            if out.returncode:
                print(f"{name:>22} {size:6g} failed: {out.stderr.strip().splitlines()[-1]}")
                continue
            r = json.loads(out.stdout.strip().splitlines()[-1])
            print(f"{name:>22} {size:6g} {r['cells']:7d} {r['dofs']:7d} {r['mesh_s']:9.2f} "
                  f"{r['build_s']:9.2f} {r['modes_s']:9.2f} {r['f1_hz']:9.4f} "
                  f"{r['peak_rss_mb']:8.0f}", flush=True)


def demo(tmp: Path, which: str) -> None:
    """The solar-wing demo's scene, every model at the demo's fixed step."""
    here = ROOT / "demos" / "solar_wing"
    if not (here / "run_demo.py").exists():
        print("\n(no demos/solar_wing: part 2 skipped)")
        return
    sys.path.insert(0, str(ROOT))
    sys.path.insert(0, str(here))
    os.environ["FLEXDYN_MESH_DIR"] = str(tmp / "meshes")
    os.environ["FLEXDYN_CACHE_DIR"] = str(tmp / "operators")
    import run_demo
    from flexdyn import models
    from flexdyn.input.scene import load_scene
    from flexdyn.reports.compare import history_errors

    out = tmp / "solar_wing"
    out.mkdir()
    coarse = which == "coarse"
    scene = load_scene(run_demo.coarse_scene(out) if coarse else here / "scene.toml")
    t_end = run_demo.COARSE_T_END if coarse else None
    wing = scene.panels["wing"]
    print(f"\nsolar-wing demo ({which}: mesh size {wing.mesh.size:g}, Q{wing.mesh.order}, "
          f"{wing.n_modes} modes, t_end {t_end or scene.t_end:g} s, dt {run_demo.DT:g} s; "
          "cold caches)")
    results = {}
    for model in models.names():
        results[model] = run_demo.run_model(scene, model, out, t_end)
    ref = results[models.reference().name]
    print(f"{'model':>7} {'stable':>6} {'offline (s)':>11} {'online (s)':>10} "
          f"{'tip u3 vs full':>14} {'worst column vs full':>34}")
    for model, res in results.items():
        w = res.summary["wall_time_s"]
        if res is ref:
            tip, worst = "reference", ""
        else:
            errors = history_errors(res.columns, res.history, ref.columns, ref.history)
            tip = f"{errors['wing.tip.u3']['rel_l2']:.2e}"
            name, e = max(((k, e) for k, e in errors.items()
                           if e["significant"] and e["rel_l2"] is not None),
                          key=lambda kv: kv[1]["rel_l2"])
            worst = f"{name} {e['rel_l2']:.2e}"
        print(f"{model:>7} {str(res.summary['stable']):>6} {w['offline']:11.3g} "
              f"{w['online']:10.3g} {tip:>14} {worst:>34}", flush=True)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=textwrap.dedent(__doc__).splitlines()[0])
    parser.add_argument("--demo", choices=("coarse", "full", "none"), default="coarse")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        drawings(Path(tmp))
        if args.demo != "none":
            demo(Path(tmp), args.demo)
    print(f"\nbench wall time {time.perf_counter() - start:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
