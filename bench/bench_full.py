"""Per-step cost of the full-order model: tuned (explicit quadrature degree, modified
Newton) against a naive baseline (FFCx's default quadrature, full Newton with the Jacobian
re-assembled and refactored at every iteration), on the same steps.

Cases: the spin-up beam (from rest at t = 2 s of its spin-up) and plate 1 of the
paper's scene (constant 4 rad/s from rest, dt = 1e-3), each at two mesh sizes; serial, or in parallel under ``mpirun -n 2``.

Run: ``python3 bench/bench_full.py [steps]`` (meshes go to $FLEXDYN_MESH_DIR or meshes/).
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

from flexdyn.kinematics.motion import motion_at as _motion_at
from flexdyn.fem.newton import NewtonSettings
from flexdyn.models.full_steps import PanelStepper
from flexdyn.timestep.alpha import GeneralizedAlpha
from flexdyn.fem.modes import build_panel_model
from flexdyn.input.scene import load_scene

ROOT = Path(__file__).resolve().parent.parent


def _ranks() -> int:
    from mpi4py import MPI

    return MPI.COMM_WORLD.size


def say(*args, **kw) -> None:
    """Print on MPI rank 0 only (``mpirun -n 2 python bench/bench_full.py``)."""
    from mpi4py import MPI

    if MPI.COMM_WORLD.rank == 0:
        print(*args, **{"flush": True, **kw})


def run_case(scene, panel, dt: float, t0: float, steps: int, naive: bool) -> dict:
    """Wall time per step (after a warm-up step) and Newton counts."""
    model = build_panel_model(panel)
    coeffs = GeneralizedAlpha.from_rho_inf(scene.rho_inf)
    settings = NewtonSettings(full_newton=True) if naive else NewtonSettings()
    t_compile = time.perf_counter()
    stepper = PanelStepper(model, coeffs, settings, quadrature_degree=0 if naive else None)
    t_compile = time.perf_counter() - t_compile
    stepper.initial_acceleration(_motion_at(scene, panel, t0)[0])  # from rest at t0
    times = t0 + np.arange(steps + 1) * dt
    motion = _motion_at(scene, panel, times + (1 - coeffs.alpha_f) * dt)
    stepper.advance(times[0], dt, motion[0], scene)  # warm-up (first factorization)
    stats0 = dataclasses.replace(stepper.stats)
    start = time.perf_counter()
    for k in range(1, steps + 1):
        stepper.advance(times[k], dt, motion[k], scene)
    wall = time.perf_counter() - start
    s = stepper.stats
    return {"dofs": model.n_dofs, "per_step_ms": 1e3 * wall / steps,
            "iterations_per_step": (s.iterations - stats0.iterations) / steps,
            "factorizations_per_step": (s.jacobian_factorizations
                                        - stats0.jacobian_factorizations) / steps,
            "setup_s": t_compile}


def with_mesh(panel, nx: int, ny: int):
    return dataclasses.replace(panel, mesh=dataclasses.replace(panel.mesh, nx=nx, ny=ny))


def main() -> None:
    steps = int(sys.argv[1]) if len(sys.argv) > 1 else 40
    beam_scene = load_scene(ROOT / "demos" / "spinup_beam" / "scene.toml")
    plate_scene = load_scene(ROOT / "demos" / "paper_two_plates" / "scene.toml")
    beam, plate = beam_scene.panels["beam"], plate_scene.panels["plate1"]
    cases = [
        ("beam 20x1x1", beam_scene, with_mesh(beam, 20, 1), 0.02, 2.0),
        ("beam 40x1x1", beam_scene, with_mesh(beam, 40, 1), 0.02, 2.0),
        ("plate1 10x6x1", plate_scene, with_mesh(plate, 10, 6), 1e-3, 0.0),
        ("plate1 20x12x1", plate_scene, with_mesh(plate, 20, 12), 1e-3, 0.0),
    ]
    say(f"{steps} steps per case, {_ranks()} MPI rank(s); Q2 hexahedra")
    say(f"{'case':<16} {'dofs':>6} {'variant':<8} {'ms/step':>9} {'it/step':>8} "
          f"{'fact/step':>9} {'setup s':>8}")
    for label, scene, panel, dt, t0 in cases:
        tuned = run_case(scene, panel, dt, t0, steps, naive=False)
        naive = run_case(scene, panel, dt, t0, steps, naive=True)
        for name, r in (("tuned", tuned), ("naive", naive)):
            say(f"{label:<16} {r['dofs']:>6} {name:<8} {r['per_step_ms']:9.2f} "
                  f"{r['iterations_per_step']:8.2f} {r['factorizations_per_step']:9.2f} "
                  f"{r['setup_s']:8.2f}")
        say(f"{label:<16} {'':>6} {'speed-up':<8} "
              f"{naive['per_step_ms'] / tuned['per_step_ms']:9.2f}x", flush=True)


if __name__ == "__main__":
    main()
