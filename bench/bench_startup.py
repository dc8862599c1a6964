"""Benchmark: start-up of a cached reduced run (issue 13 item 5; goal: whole process < 1 s).

Prints, each the median of REPEAT fresh processes after one run that fills the caches:
- loading the spin-up beam's cached kg operators (``import flexdyn.models.modal_operators`` +
  ``reduced_operators``), and which of the finite-element stack it imported;
- the compiled step loops' load (``timestep.linear.prepare``, numba's on-disk cache);
- the whole process ``flexdyn run demos/spinup_beam/scene.toml --model kg --no-plots``.
Run: python bench/bench_startup.py
"""

import os
import statistics
import subprocess
import sys
import tempfile
import time

REPEAT = 5
HEAVY = ("dolfinx", "mpi4py.MPI", "petsc4py.PETSc", "slepc4py.SLEPc", "gmsh", "ufl",
         "matplotlib")

LOAD = """
import sys, time
t0 = time.perf_counter()
from flexdyn.kinematics.motion import active_scalars
from flexdyn.models.modal_operators import reduced_operators
from flexdyn.input.scene import load_scene
scene = load_scene(sys.argv[1])
panel = scene.panels["beam"]
red = reduced_operators(panel, panel.n_modes, active_scalars(scene, panel, scene.t_end))
assert red.from_cache
print(time.perf_counter() - t0, ",".join(m for m in %r if m in sys.modules) or "-")
""" % (HEAVY,)

PREPARE = """
import time
import flexdyn.timestep.linear as linear
t0 = time.perf_counter()
linear.prepare()
print(time.perf_counter() - t0, linear.compiled())
"""


def timed(cmd, env, root) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, env=env, cwd=root, check=True, capture_output=True)
    return time.perf_counter() - t0


def main():
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    scene = os.path.join(root, "demos", "spinup_beam", "scene.toml")
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, FLEXDYN_MESH_DIR=os.path.join(tmp, "m"),
                   FLEXDYN_CACHE_DIR=os.path.join(tmp, "c"),
                   PYTHONPATH=os.pathsep.join([root, os.environ.get("PYTHONPATH", "")]))
        run = [sys.executable, "-m", "flexdyn.cli", "run", scene, "--model", "kg", "--no-plots",
               "--out", os.path.join(tmp, "run")]
        first = timed(run, env, root)
        print(f"first run (operators computed, loops compiled if new): {first:.2f} s")
        loads = [subprocess.run([sys.executable, "-c", LOAD, scene], env=env, cwd=root,
                                check=True, capture_output=True, text=True).stdout.split()
                 for _ in range(REPEAT)]
        print(f"cached operator load (import + read): "
              f"{statistics.median(float(x[0]) for x in loads):.3f} s; "
              f"finite-element stack imported: {loads[0][1]}")
        prep = [subprocess.run([sys.executable, "-c", PREPARE], env=env, cwd=root, check=True,
                               capture_output=True, text=True).stdout.split()
                for _ in range(REPEAT)]
        print(f"timestep.linear.prepare() in a fresh process: "
              f"{statistics.median(float(x[0]) for x in prep):.3f} s (compiled: {prep[0][1]})")
        whole = [timed(run, env, root) for _ in range(REPEAT)]
        print(f"whole process, cached kg run of the spin-up beam: "
              f"median {statistics.median(whole):.2f} s (min {min(whole):.2f}, "
              f"max {max(whole):.2f}; goal < 1 s)")


if __name__ == "__main__":
    main()
