"""Benchmark: offline (cold and cached) and online time of the paper scene with 20 modes
per panel, 80 s, dt = 1e-3 (goal: online < 1 s, cached offline < 5 s).
Run: python bench/bench_reduced.py"""

import json
import os
import subprocess
import sys
import tempfile


def run(args, env, root):
    r = subprocess.run([sys.executable, "-m", "flexdyn.cli", "run", *args, "--json"], env=env,
                       cwd=root, capture_output=True, text=True)
    return json.loads(r.stdout), r.returncode


def main():
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    scene = os.path.join(root, "demos", "paper_two_plates", "scene.toml")
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, FLEXDYN_MESH_DIR=os.path.join(tmp, "m"),
                   FLEXDYN_CACHE_DIR=os.path.join(tmp, "c"))
        for label, extra in (("cold", ["--no-cache"]), ("cached", [])):
            for model in ("linear", "kg"):
                s, code = run([scene, "--model", model, "--n", "20", "--dt", "1e-3", "--no-plots",
                               "--out", os.path.join(tmp, model)] + extra, env, root)
                w = s["wall_time_s"]
                steps = round(s["t_reached"] / s["dt"])
                print(f"{model:>6} {label:>6}: offline {w['offline']:7.3f} s, online {w['online']:6.3f} s "
                      f"for {steps} steps x 2 panels ({1e6 * w['online'] / max(steps, 1) / 2:.1f} us/step/panel), "
                      f"t reached {s['t_reached']:.3g} s, exit {code}")


if __name__ == "__main__":
    main()
