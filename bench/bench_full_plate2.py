"""Per-step cost of the full-order model on plate 2 of the paper
(``demos/paper_two_plates/plate2.toml``, its spin-up from rest, dt = 0.02), this tree's
code against an earlier commit's ("before"), on the meshes 10x6, 16x8 and 20x12 (2.5k, 5k
and 9k dofs): time per step, Newton iterations and Jacobian factorizations per step, the
peak centre u3 and the largest difference of the centre's u3 history, and the ratios
before / after. Each case runs in its own process, the two versions one after the other,
so that the ratios are measured in one run on a shared machine.

"before" is a git worktree of the earlier commit, made with
``git worktree add /tmp/before COMMIT`` (the shared working tree is never touched).

``--before-blas`` runs "before" on other BLAS/LAPACK libraries (directories put first on
LD_LIBRARY_PATH), e.g. the reference ones an earlier environment had:
``--before-blas /usr/lib/x86_64-linux-gnu/blas:/usr/lib/x86_64-linux-gnu/lapack`` (since
the Makefile installs libopenblas0-serial, the system's default).

Run: ``python3 bench/bench_full_plate2.py --before /tmp/before [--t-end 10]
[--meshes 10x6,16x8,20x12] [--before-blas DIRS]``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SCENE = ROOT / "demos" / "paper_two_plates" / "plate2.toml"
DT = 0.02


def worker(tree: str, nx: int, ny: int, t_end: float) -> dict:
    """One run of the flexdyn in ``tree`` (printed as JSON by ``--worker``)."""
    sys.meta_path[:] = [f for f in sys.meta_path if "editable" not in type(f).__name__.lower()]
    sys.path.insert(0, tree)
    import dataclasses

    import numpy as np

    import flexdyn
    try:                                # this tree's layout (by layer)
        try:
            from flexdyn.kinematics.motion import motion_at
        except ImportError:             # before motion_at moved to kinematics
            from flexdyn.fem.dynamic_problem import motion_at
        from flexdyn.fem.modes import MonitorProbe, build_panel_model
        from flexdyn.input.scene import load_scene
        from flexdyn.models.full_steps import PanelStepper
        from flexdyn.timestep.alpha import GeneralizedAlpha
    except ImportError:                 # an earlier commit's flat package
        from flexdyn.fullproblem import motion_at
        from flexdyn.integrate import GeneralizedAlpha
        from flexdyn.modes import MonitorProbe, build_panel_model
        from flexdyn.scene import load_scene
        from flexdyn.stepper import PanelStepper

    assert Path(flexdyn.__file__).resolve().is_relative_to(Path(tree).resolve()), flexdyn.__file__
    scene = load_scene(Path(tree) / SCENE.relative_to(ROOT))   # each version's own scene
    panel = scene.panels["plate2"]
    # Q2 pinned: the demo's default mesh may change between the two versions
    panel = dataclasses.replace(panel, mesh=dataclasses.replace(panel.mesh, nx=nx, ny=ny,
                                                                order=2))
    model = build_panel_model(panel)
    coeffs = GeneralizedAlpha.from_rho_inf(scene.rho_inf)
    stepper = PanelStepper(model, coeffs)
    probe = MonitorProbe(model)
    centre = 3 * probe.names.index("center") + 2
    stepper.initial_acceleration(motion_at(scene, panel, 0.0)[0])
    n = int(round(t_end / DT))
    times = np.arange(n + 1) * DT
    motion = motion_at(scene, panel, times[:-1] + (1 - coeffs.alpha_f) * DT)
    u3 = np.empty(n)
    start = time.perf_counter()
    for k in range(n):
        stepper.advance(times[k], DT, motion[k], scene)
        u3[k] = probe.values(stepper.u)[centre]
    wall = time.perf_counter() - start
    s = stepper.stats
    i = int(np.argmax(np.abs(u3)))
    return {"dofs": model.n_dofs, "ms_per_step": 1e3 * wall / n,
            "iterations_per_step": s.iterations / n,
            "factorizations_per_step": s.jacobian_factorizations / n,
            "peak_u3": float(u3[i]), "t_peak": float(times[i + 1]), "u3": u3.tolist()}


def run(tree: Path, nx: int, ny: int, t_end: float, blas: str = "") -> dict:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    if blas:
        env["LD_LIBRARY_PATH"] = ":".join(filter(None, (blas, env.get("LD_LIBRARY_PATH"))))
    out = subprocess.run([sys.executable, __file__, "--worker", str(tree), str(nx), str(ny),
                          str(t_end)], check=True, capture_output=True, text=True, env=env)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--worker":
        tree, nx, ny, t_end = sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), float(sys.argv[5])
        print(json.dumps(worker(tree, nx, ny, t_end)))
        return
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", type=Path, required=True, help="worktree of the earlier commit")
    ap.add_argument("--t-end", type=float, default=10.0)
    ap.add_argument("--meshes", default="10x6,16x8,20x12")
    ap.add_argument("--before-blas", default="", help="BLAS/LAPACK directories for before")
    args = ap.parse_args()
    print(f"plate 2, 0-{args.t_end:g} s, dt = {DT}; before = {args.before}, after = {ROOT}"
          + (f"; before's BLAS from {args.before_blas}" if args.before_blas else ""))
    print(f"{'mesh':<7} {'dofs':>6} {'version':<7} {'ms/step':>8} {'it/step':>8} "
          f"{'fact/step':>9} {'peak u3 (m)':>14} {'t_peak':>7}")
    for mesh in args.meshes.split(","):
        nx, ny = (int(v) for v in mesh.split("x"))
        r = {"before": run(args.before, nx, ny, args.t_end, args.before_blas),
             "after": run(ROOT, nx, ny, args.t_end)}
        for name, x in r.items():
            print(f"{mesh:<7} {x['dofs']:>6} {name:<7} {x['ms_per_step']:8.1f} "
                  f"{x['iterations_per_step']:8.2f} {x['factorizations_per_step']:9.3f} "
                  f"{x['peak_u3']:14.9f} {x['t_peak']:7.2f}")
        b, a = r["before"], r["after"]
        scale = max(abs(v) for v in b["u3"])
        diff = max(abs(p - q) for p, q in zip(a["u3"], b["u3"])) / scale
        print(f"{mesh:<7} {'':>6} {'ratio':<7} {b['ms_per_step'] / a['ms_per_step']:7.2f}x "
              f"{b['iterations_per_step'] / a['iterations_per_step']:7.2f}x "
              f"{b['factorizations_per_step'] / a['factorizations_per_step']:8.2f}x "
              f"  peak rel. diff {abs(a['peak_u3'] - b['peak_u3']) / abs(b['peak_u3']):.1e}, "
              f"max |u3 diff| / max |u3| {diff:.1e}", flush=True)


if __name__ == "__main__":
    main()
