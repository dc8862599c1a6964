"""C flags of the FFCx kernels: assembly time of the full model's Jacobian and residual on
the paper's plate 2 (``demos/paper_two_plates/plate2.toml``), the same UFL forms compiled
with DOLFINx's default flags (``-O2 -g0``) and with faster ones, and the whole step.

(1) ``assembly``: in one process, the forms of ``GeneralizedAlphaProblem`` (captured from
``compat.compile_form``) are compiled again through ``dolfinx.fem.form(..., jit_params=...)``
with each flag set; J and R are assembled at the same nonzero state, the flag sets
interleaved, ``--reps`` repetitions; medians, and the relative difference of the matrices
and vectors to the default flags' ones.

(2) ``step``: ``--t-end`` s of the spin-up at dt = 0.02, each flag set in its own process
(``compat.compile_form`` patched inside the worker; the tree is not changed), alternated,
``--step-reps`` times; ms per step, the assembly part of it, and the largest difference of
the centre's u3 history.

The JIT cache key of FFCx 0.5 (``ffcx/codegeneration/jit.py``) is the forms' signature +
the FFCx parameters + ``str(cffi_extra_compile_args)`` + ``str(cffi_debug)``: different
flags never reuse each other's kernels, but ``-march=native`` is keyed by that string, not
by the CPU it resolves to.

Run: ``python3 bench/bench_kernels.py [--meshes 8x4x3,20x12x2] [--reps 7] [--t-end 2]``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SCENE = ROOT / "demos" / "paper_two_plates" / "plate2.toml"
DT = 0.02
FLAGS = {
    "O2": ["-O2", "-g0"],                       # DOLFINx 0.5 default
    "O3": ["-O3", "-g0"],
    "O3-native": ["-O3", "-march=native", "-g0"],
    "O2-native": ["-O2", "-march=native", "-g0"],
    # -march=native enables FMA, which GCC contracts a*b + c into by default (round-off
    # differs at 1e-16); without contraction the kernels' arithmetic is the -O2 one's
    "O3-native-nofma": ["-O3", "-march=native", "-ffp-contract=off", "-g0"],
}


def _panel(mesh: str):
    from flexdyn.input.scene import load_scene
    nx, ny, order = (int(v) for v in mesh.split("x"))
    scene = load_scene(SCENE, overrides={"panels.plate2.mesh.nx": nx,
                                         "panels.plate2.mesh.ny": ny,
                                         "panels.plate2.mesh.order": order})
    return scene, scene.panels["plate2"]


def assembly(mesh: str, names: list[str], reps: int, inner: int) -> None:
    import numpy as np
    from dolfinx import fem

    from flexdyn.fem import compat
    from flexdyn.fem.dynamic_problem import GeneralizedAlphaProblem
    from flexdyn.kinematics.motion import motion_at
    from flexdyn.timestep.alpha import GeneralizedAlpha
    from flexdyn.fem.modes import build_panel_model

    scene, panel = _panel(mesh)
    model = build_panel_model(panel)
    captured = []
    orig = compat.compile_form

    def capture(form):
        captured.append(form)
        return orig(form)

    compat.compile_form = capture
    try:
        problem = GeneralizedAlphaProblem(model, GeneralizedAlpha.from_rho_inf(scene.rho_inf))
    finally:
        compat.compile_form = orig
    R_ufl, J_ufl = captured[-2:]
    # a nonzero state: a smooth deflection, velocities, accelerations, the motion at t = 5
    rng = np.random.default_rng(0)
    for w, s in ((problem.u, 1e-3), (problem.v, 1e-2), (problem.a, 1e-1)):
        w.x.array[:] = s * rng.standard_normal(w.x.array.size)
    problem.set_step(motion_at(scene, panel, 5.0)[0], DT)
    problem.predict(DT)
    compiled = {}
    for name in names:
        t0 = time.perf_counter()
        jp = {"cffi_extra_compile_args": FLAGS[name]}
        compiled[name] = (fem.form(R_ufl, jit_params=jp), fem.form(J_ufl, jit_params=jp))
        print(f"  {name}: compiled/loaded in {time.perf_counter() - t0:.1f} s", flush=True)
    mats = {n: compat.assemble_matrix(c[1], model.bcs, diagonal=1.0) for n, c in compiled.items()}
    vecs = {n: compat.create_vector(c[0]) for n, c in compiled.items()}
    tJ = {n: [] for n in names}
    tR = {n: [] for n in names}
    for _ in range(reps):
        for n in names:
            R_form, J_form = compiled[n]
            t0 = time.perf_counter()
            for _ in range(inner):
                compat.assemble_matrix_into(mats[n], J_form, model.bcs, diagonal=1.0)
            t1 = time.perf_counter()
            for _ in range(inner):
                compat.assemble_vector(R_form, model.bcs, b=vecs[n])
            t2 = time.perf_counter()
            tJ[n].append((t1 - t0) / inner)
            tR[n].append((t2 - t1) / inner)
    ref = names[0]
    nJ, nR = mats[ref].norm(), vecs[ref].norm()
    print(f"{mesh} ({model.n_dofs} dofs), medians of {reps} x {inner}:")
    print(f"  {'flags':<16} {'J (ms)':>8} {'R (ms)':>8} {'J+R':>8} {'ratio':>6} "
          f"{'|dJ|/|J|':>9} {'|dR|/|R|':>9}")
    base = statistics.median(tJ[ref]) + statistics.median(tR[ref])
    for n in names:
        j, r = statistics.median(tJ[n]), statistics.median(tR[n])
        dJ = mats[n].copy()
        dJ.axpy(-1.0, mats[ref])
        dR = vecs[n].copy()
        dR.axpy(-1.0, vecs[ref])
        print(f"  {n:<16} {1e3 * j:8.2f} {1e3 * r:8.2f} {1e3 * (j + r):8.2f} "
              f"{base / (j + r):5.2f}x {dJ.norm() / nJ:9.1e} {dR.norm() / nR:9.1e}", flush=True)


def step_worker(mesh: str, name: str, t_end: float) -> dict:
    import numpy as np
    from dolfinx import fem

    from flexdyn.fem import compat
    from flexdyn.kinematics.motion import motion_at
    from flexdyn.timestep.alpha import GeneralizedAlpha
    from flexdyn.fem.modes import MonitorProbe, build_panel_model
    from flexdyn.models.full_steps import PanelStepper

    jp = {"cffi_extra_compile_args": FLAGS[name]}
    compat.compile_form = lambda form: fem.form(form, jit_params=jp)
    scene, panel = _panel(mesh)
    model = build_panel_model(panel)
    coeffs = GeneralizedAlpha.from_rho_inf(scene.rho_inf)
    stepper = PanelStepper(model, coeffs)
    problem = stepper.problem
    spent = [0.0]

    def timed(f):
        def g():
            t0 = time.perf_counter()
            out = f()
            spent[0] += time.perf_counter() - t0
            return out
        return g

    problem.residual, problem.jacobian = timed(problem.residual), timed(problem.jacobian)
    probe = MonitorProbe(model)
    centre = 3 * probe.names.index("center") + 2
    stepper.initial_acceleration(motion_at(scene, panel, 0.0)[0])
    n = int(round(t_end / DT))
    times = np.arange(n + 1) * DT
    motion = motion_at(scene, panel, times[:-1] + (1 - coeffs.alpha_f) * DT)
    u3 = np.empty(n)
    spent[0] = 0.0
    start = time.perf_counter()
    for k in range(n):
        stepper.advance(times[k], DT, motion[k], scene)
        u3[k] = probe.values(stepper.u)[centre]
    wall = time.perf_counter() - start
    return {"dofs": model.n_dofs, "ms_per_step": 1e3 * wall / n,
            "assembly_ms_per_step": 1e3 * spent[0] / n, "u3": u3.tolist()}


def step(mesh: str, names: list[str], reps: int, t_end: float) -> None:
    runs = {n: [] for n in names}
    for _ in range(reps):
        for n in names:
            out = subprocess.run([sys.executable, __file__, "--step-worker", mesh, n,
                                  str(t_end)], check=True, capture_output=True, text=True,
                                 env={**os.environ, "OMP_NUM_THREADS": "1"})
            runs[n].append(json.loads(out.stdout.strip().splitlines()[-1]))
    ref = runs[names[0]][0]
    scale = max(abs(v) for v in ref["u3"])
    base = statistics.median(r["ms_per_step"] for r in runs[names[0]])
    print(f"{mesh} ({ref['dofs']} dofs), whole step, 0-{t_end:g} s, medians of {reps}:")
    print(f"  {'flags':<16} {'ms/step':>8} {'assembly':>9} {'ratio':>6} {'max|du3|/max|u3|':>17}")
    for n in names:
        ms = statistics.median(r["ms_per_step"] for r in runs[n])
        asm = statistics.median(r["assembly_ms_per_step"] for r in runs[n])
        diff = max(max(abs(p - q) for p, q in zip(r["u3"], ref["u3"])) for r in runs[n]) / scale
        print(f"  {n:<16} {ms:8.1f} {asm:9.1f} {base / ms:5.2f}x {diff:17.1e}", flush=True)


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--step-worker":
        print(json.dumps(step_worker(sys.argv[2], sys.argv[3], float(sys.argv[4]))))
        return
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--meshes", default="8x4x3,20x12x2", help="nx x ny x order, comma-separated")
    ap.add_argument("--flags", default="O2,O3,O3-native,O2-native",
                    help=f"flag sets, the first the reference: {', '.join(FLAGS)}")
    ap.add_argument("--reps", type=int, default=7)
    ap.add_argument("--inner", type=int, default=5)
    ap.add_argument("--t-end", type=float, default=2.0)
    ap.add_argument("--step-reps", type=int, default=3)
    ap.add_argument("--step-flags", default="O2,O3-native", help="flag sets of the whole step")
    ap.add_argument("--no-step", action="store_true")
    args = ap.parse_args()
    names = args.flags.split(",")
    for n in names:
        print(f"{n}: {' '.join(FLAGS[n])}")
    for mesh in args.meshes.split(","):
        assembly(mesh, names, args.reps, args.inner)
    if not args.no_step:
        for mesh in args.meshes.split(","):
            step(mesh, args.step_flags.split(","), args.step_reps, args.t_end)


if __name__ == "__main__":
    main()
