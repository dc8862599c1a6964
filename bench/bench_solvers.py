"""Per-step cost and peak memory of the full model, direct (MUMPS) against iterative
(GMRES + BoomerAMG), serial and under ``mpirun -n 2``.

Case: plate 1 of the paper's scene (2.0 x 1.2 x 0.002 m, constant 4 rad/s from rest,
dt = 1e-3), Q2 hexahedra, one layer, at 10x6 (2.5k dofs), 40x24 (35k) and 80x48 (140k).
Each (mesh, ranks, solver) runs in its own process, so the peak resident memory (summed
over the ranks) is that case's alone. The time per step is the mean over ``--steps`` steps
after a warm-up step (which makes the first factorization / multigrid setup).

The solver is the run's: ``build_panel_model(panel, solver=METHOD)`` and a
``full_steps.PanelStepper``, whose Newton and initial mass solves come from
``compat.linear_solver`` (``flexdyn run --model full --solver METHOD`` does the same).

What was tried on these thin panels (Newton operator at dt = 1e-3, 35k dofs, relative
true residual 1e-8, one solve): GAMG (smoothed aggregation with the rigid-body
near-nullspace; thresholds 0 to 0.1, square graph, Chebyshev/Jacobi, SOR or ASM
smoothers) 130-300+ iterations; BoomerAMG 311; BoomerAMG with nodal coarsening 30 (the
setting used), with nodal coarsening and rigid-body interpolation vectors 49 at twice the
cost per iteration; ML 657; ILU(0) none in 1000; ILU(k>0) unstable or no cheaper than a
factorization. Within a Newton step only the first solve is that easy: the corrections
after it are made of what the multigrid resolves badly (bending waves a few elements
long) and take 100-200 iterations at rtol 1e-6, 50-80 at the rtol 1e-3 used (the Newton
test on |du| keeps the result within 1e-7 of the direct one). At dt = 1e-2 the operator is
less mass-dominated: ~300 iterations. On the stiffness K_e alone (static and modal solves;
condition number ~1e12) none converged in 2000 iterations even at 2.5k dofs; CG +
BoomerAMG needs 53 iterations at thickness/length 0.1, 245 at 0.02, 435 at 0.01.

Measured (2 cores, DOLFINx 0.5.2, PETSc 3.18, MUMPS 5.5.1; s per step, peak MB summed over
ranks; direct with idle CPUs (--idle 0.85 --repeat), iterative with the other cores busy):

    dofs     ranks  direct s  MB     iterative s  MB     Newton it/step (d / i)  Krylov/solve
    2,457    1      0.005     243    0.60         234    3 / 5                   46
    2,457    2      0.004     468    1.9          450    3 / 5                   75
    35,721   1      0.117     672    46           491    3 / 5                   64
    35,721   2      0.066     940    77           725    3 / 5                   94
    140,553  1      0.517     2199   167          1308   3 / 5                   69
    140,553  2      0.312     2533   146          1601   3 / 5                   81

mpirun -n 2 speeds the direct solver up 1.79x at 35k dofs and 1.66x at 140k (both CPUs
idle; with another process on one of the two cores it is slower than serial). The
iterative solver saves 23-40 % of the peak memory at 100-400 times the time per step; the
states agree to 1e-11 after two steps. Again on the run's own wiring (``--solver``), 35,721
dofs: direct 0.122 s serial, 0.069 s on 2 idle ranks (1.77x); iterative 21.9 s and 13.5 s
(488 and 720 MB), with less load on the machine than the table's.

Run:
    python3 bench/bench_solvers.py                      # 2.5k and 35k dofs, ranks 1 and 2
    python3 bench/bench_solvers.py --methods direct --idle 0.85 --repeat 4
    python3 bench/bench_solvers.py --meshes 80x48 --steps 5 --iterative-steps 1
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SCENE = ROOT / "demos" / "paper_two_plates" / "scene.toml"


def run_case(nx: int, ny: int, method: str, steps: int, dt: float = 1e-3) -> dict:
    """One case in this process (all ranks); the dict is valid on rank 0."""
    import numpy as np
    from mpi4py import MPI

    from flexdyn.fem import compat
    from flexdyn.kinematics.motion import motion_at
    from flexdyn.timestep.alpha import GeneralizedAlpha
    from flexdyn.fem.modes import build_panel_model
    from flexdyn.input.scene import load_scene
    from flexdyn.models.full_steps import PanelStepper

    comm = MPI.COMM_WORLD
    scene = load_scene(SCENE)
    panel = scene.panels["plate1"]
    panel = dataclasses.replace(panel, mesh=dataclasses.replace(panel.mesh, nx=nx, ny=ny))
    t0 = time.perf_counter()
    model = build_panel_model(panel, comm, solver=method)
    coeffs = GeneralizedAlpha.from_rho_inf(scene.rho_inf)
    st = PanelStepper(model, coeffs)   # Newton and mass solves of ``method``
    st.initial_acceleration(motion_at(scene, panel, 0.0)[0])
    t_setup = time.perf_counter() - t0
    times = np.arange(steps + 1) * dt
    motion = motion_at(scene, panel, times + (1 - coeffs.alpha_f) * dt)
    t0 = time.perf_counter()
    st.advance(times[0], dt, motion[0], scene)     # warm-up: first factorization / setup
    t_first = time.perf_counter() - t0
    before = dataclasses.replace(st.stats)
    comm.Barrier()
    t0 = time.perf_counter()
    for k in range(1, steps + 1):
        st.advance(times[k], dt, motion[k], scene)
        if k == 1:  # the state after two steps, compared across cases of any length
            u_norm = float(compat.petsc_vec(st.u).norm())
    comm.Barrier()
    wall = time.perf_counter() - t0
    s = st.stats
    rss = comm.gather(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, root=0)
    return {"mesh": f"{nx}x{ny}", "dofs": model.n_dofs, "ranks": comm.size, "method": method,
            "per_step_s": wall / steps, "first_step_s": t_first, "setup_s": t_setup,
            "newton_per_step": (s.iterations - before.iterations) / steps,
            "setups_per_step": (s.jacobian_factorizations - before.jacobian_factorizations)
            / steps, "step_cuts": s.step_cuts - before.step_cuts,
            "krylov_per_solve": (s.krylov_iterations - before.krylov_iterations)
            / max(s.iterations - before.iterations, 1),
            "peak_mb": sum(rss) if rss else 0.0,
            "u_norm": u_norm, "steps": steps}


def child(args) -> None:
    from mpi4py import MPI

    nx, ny = map(int, args.child.split("x"))
    r = run_case(nx, ny, args.method, args.steps)
    if MPI.COMM_WORLD.rank == 0:
        print("RESULT " + json.dumps(r), flush=True)


def idle_fraction(seconds: float = 2.0) -> float:
    """Fraction of the machine's CPU time that was idle over the next ``seconds`` (Linux)."""
    def sample():
        with open("/proc/stat") as fh:
            fields = [float(x) for x in fh.readline().split()[1:]]
        return fields[3] + fields[4], sum(fields)   # idle + iowait, total

    idle0, total0 = sample()
    time.sleep(seconds)
    idle1, total1 = sample()
    return (idle1 - idle0) / max(total1 - total0, 1e-9)


def wait_for_idle(threshold: float, timeout: float = 300.0) -> float:
    """Wait (up to ``timeout`` s) until the CPUs are at least ``threshold`` idle."""
    start, idle = time.perf_counter(), idle_fraction()
    while idle < threshold and time.perf_counter() - start < timeout:
        idle = idle_fraction()
    return idle


def launch(mesh: str, ranks: int, method: str, steps: int, idle: float = 0.0) -> dict:
    if idle > 0:
        wait_for_idle(idle)
    load = os.getloadavg()[0]
    cmd = [sys.executable, __file__, "--child", mesh, "--method", method,
           "--steps", str(steps)]
    if ranks > 1:
        cmd = ["mpirun", "-n", str(ranks), "--oversubscribe"] + cmd
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True, text=True)
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith("RESULT ")]
    if out.returncode != 0 or not lines:
        tail = (out.stderr or out.stdout).strip().splitlines()[-3:]
        return {"mesh": mesh, "ranks": ranks, "method": method, "error": " | ".join(tail)}
    return {**json.loads(lines[-1][len("RESULT "):]), "load": load}


HEADER = (f"{'mesh':>6} {'dofs':>7} {'ranks':>5} {'solver':<9} {'s/step':>7} {'newton':>6} "
          f"{'krylov':>6} {'setup/st':>8} {'1st step':>8} {'peak MB':>8} {'|u| rel.diff':>12}")


def row(r: dict, ref: dict | None) -> str:
    if "error" in r:
        return f"{r['mesh']:>6} {'':>7} {r['ranks']:>5} {r['method']:<9} failed: {r['error']}"
    diff = abs(r["u_norm"] - ref["u_norm"]) / ref["u_norm"] if ref and "u_norm" in ref else 0.0
    return (f"{r['mesh']:>6} {r['dofs']:>7} {r['ranks']:>5} {r['method']:<9} "
            f"{r['per_step_s']:7.3f} {r['newton_per_step']:6.2f} {r['krylov_per_solve']:6.1f} "
            f"{r['setups_per_step']:8.2f} {r['first_step_s']:8.2f} {r['peak_mb']:8.0f} "
            f"{diff:12.1e} {r['load']:5.1f}")


def arguments():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--meshes", default="10x6,40x24")
    ap.add_argument("--ranks", default="1,2")
    ap.add_argument("--methods", default="direct,iterative")
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--iterative-steps", type=int, default=None,
                    help="steps of the iterative cases (default: --steps)")
    ap.add_argument("--repeat", type=int, default=1,
                    help="run each case this many times and keep the fastest (shared machines)")
    ap.add_argument("--idle", type=float, default=0.0,
                    help="before each case wait (up to 5 min) until this fraction of the CPUs "
                    "is idle")
    ap.add_argument("--json", default=None, help="also write the results to this file")
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--method", default="direct", help=argparse.SUPPRESS)
    return ap.parse_args()


def table(args) -> list:
    """Run every (mesh, ranks, method) case, print its row; the results."""
    print(f"plate1 of the paper scene, dt = 1e-3, {args.steps} steps (iterative: "
          f"{args.iterative_steps or args.steps}) after a warm-up step; peak MB summed over "
          "ranks; |u| rel.diff: after two steps, against the first run of the mesh; load = "
          f"1-min load average at the start (the machine has {os.cpu_count()} cores)",
          flush=True)
    print(HEADER, flush=True)
    results = []
    for mesh in args.meshes.split(","):
        ref = None
        for ranks in map(int, args.ranks.split(",")):
            for method in args.methods.split(","):
                steps = (args.iterative_steps if method == "iterative" else None) or args.steps
                runs = [launch(mesh, ranks, method, steps, args.idle) for _ in range(args.repeat)]
                r = min(runs, key=lambda x: x.get("per_step_s", float("inf")))
                ref = ref or (r if "error" not in r else None)
                results.append(r)
                print(row(r, ref), flush=True)
    return results


def speedups(results: list) -> None:
    ok = [r for r in results if "error" not in r]
    for mesh in dict.fromkeys(r["mesh"] for r in ok):
        best = {n: min((r["per_step_s"] for r in ok if r["mesh"] == mesh and r["ranks"] == n),
                       default=None) for n in (1, 2)}
        if best[1] and best[2]:
            print(f"{mesh}: mpirun -n 2 speed-up (fastest solver each) {best[1] / best[2]:.2f}x")


def main() -> None:
    args = arguments()
    if args.child:
        child(args)
        return
    results = table(args)
    speedups(results)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
