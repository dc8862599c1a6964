"""Benchmark: meshing and modal solve of the paper's plate (2.0 x 1.2 x 0.002 m).

Prints wall time and peak memory (each case in its own process) and the DOF count, at the
default mesh (10 x 6 x 1, Q2) and a 4x finer one (40 x 24 x 1). Run: python bench/bench_modes.py
"""

import json
import os
import subprocess
import sys
import tempfile

CHILD = r"""
import json, resource, sys, time, os
import numpy as np
from flexdyn.input.scene import load_scene
from flexdyn.fem.mesh import write_mesh
from flexdyn.fem.modes import build_panel_model, solve_modes
scene = load_scene(sys.argv[1])
panel = scene.panels["plate1"]
t0 = time.perf_counter(); write_mesh(panel, force=True); t_mesh = time.perf_counter() - t0
t0 = time.perf_counter(); model = build_panel_model(panel); t_build = time.perf_counter() - t0
modes = solve_modes(model, 20)
print(json.dumps({"dofs": model.n_dofs, "mesh_s": t_mesh, "assemble_s": t_build,
                  "modes_s": modes.wall_time_s, "f1_hz": float(modes.frequencies_hz[0]),
                  "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def main():
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    text = open(os.path.join(root, "demos", "paper_two_plates", "scene.toml")).read()
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, FLEXDYN_MESH_DIR=os.path.join(tmp, "meshes"))
        print(f"{'mesh':>12} {'dofs':>8} {'mesh (s)':>9} {'assemble (s)':>12} {'modes (s)':>9} "
              f"{'peak MB':>8} {'f1 (Hz)':>8}")
        for nx, ny in ((10, 6), (40, 24)):
            path = os.path.join(tmp, f"s{nx}.toml")
            open(path, "w").write(text.replace("nx = 10, ny = 6", f"nx = {nx}, ny = {ny}"))
            out = subprocess.run([sys.executable, "-c", CHILD, path], env=env, cwd=root,
                                 capture_output=True, text=True, check=True).stdout
            r = json.loads(out.strip().splitlines()[-1])
            print(f"{f'{nx}x{ny}x1 Q2':>12} {r['dofs']:>8} {r['mesh_s']:9.3f} {r['assemble_s']:12.3f} "
                  f"{r['modes_s']:9.3f} {r['peak_rss_mb']:8.0f} {r['f1_hz']:8.4f}")


if __name__ == "__main__":
    main()
