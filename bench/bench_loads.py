"""Benchmark: the cost of the clamp loads and drive torques (FORMULATION.md section 7).

Reduced online stage (goal: loads < 20 % of the time integration): the paper scene, kg, 20
modes per panel, dt = 1e-3 to t = 80 s (outputs every 0.05 s), and the spin-up beam with an
output at every step (the worst case: the loads are evaluated per output row). Full model:
the time of one load row (residual of (W), mass solve, reaction) against one time step, on the
coarse spin-up beam with an output at every step.
Run: python bench/bench_loads.py"""

import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def reduced_case(label, scene_path, n, dt, output_dt, repeats=3):
    """Best-of time of the integration and of the loads of every panel of a scene."""
    from flexdyn.kinematics import loads
    from flexdyn.timestep.integrate import integrate
    from flexdyn.timestep.linear import prepare
    from flexdyn.models.modal_system import ReducedSystem, response_bound
    from flexdyn.models import driver, modal as run
    from flexdyn.models.driver import RunOptions, output_every
    from flexdyn.input.scene import load_scene

    scene = load_scene(scene_path)
    opts = RunOptions(model="kg", n=n, dt=dt, quiet=True)
    setup = driver.Setup(scene.t_end, scene.rho_inf, None, Path("/dev/null"))
    reduced = run.offline(scene, opts, setup, with_kg=True).panels
    prepare()
    every = output_every(dt, scene.t_end, output_dt)
    best = [float("inf")] * 3
    for _ in range(repeats):
        t_int = t_load = 0.0
        y, rows = {}, None
        for panel in scene.panels.values():
            system = ReducedSystem(reduced[panel.name], scene, panel, with_kg=True)
            t0 = time.perf_counter()
            traj = integrate(system, scene.t_end, dt, rho_inf=scene.rho_inf, output_every=every,
                             bound=response_bound(reduced[panel.name], panel))
            t1 = time.perf_counter()
            y[panel.name] = loads.reduced_clamp_loads(system, traj.t, traj.d, traj.v)
            t_int, t_load = t_int + t1 - t0, t_load + time.perf_counter() - t1
            rows = traj.t if rows is None or len(traj.t) < len(rows) else rows
        t2 = time.perf_counter()
        loads.history_block(scene, rows, {k: v[:len(rows)] for k, v in y.items()})
        t_frames = time.perf_counter() - t2
        best = [min(b, x) for b, x in zip(best, (t_int, t_load, t_frames))]
    t_int, t_load, t_frames = best
    print(f"{label}: integration {t_int:.3f} s, clamp loads {t_load:.3f} s, torques "
          f"{t_frames:.3f} s ({len(rows)} output rows): loads = "
          f"{100 * (t_load + t_frames) / t_int:.1f} % of the online integration")


def full_case(scene_path, t_end=2.0):
    """Mean time of a full-model load row against a full-model step (output every step)."""
    from flexdyn.kinematics import loads
    from flexdyn.models.full import run_full
    from flexdyn.models.driver import RunOptions
    from flexdyn.input.scene import load_scene

    spent = {"rows": 0, "time": 0.0}
    original = loads.FullLoads.row

    def timed(self, t):
        t0 = time.perf_counter()
        out = original(self, t)
        spent["rows"] += 1
        spent["time"] += time.perf_counter() - t0
        return out

    loads.FullLoads.row = timed
    try:
        with tempfile.TemporaryDirectory() as tmp:
            s = run_full(load_scene(scene_path),
                         RunOptions(model="full", t_end=t_end, out=Path(tmp), plots=False,
                                    quiet=True)).summary
    finally:
        loads.FullLoads.row = original
    steps = s["newton"]["steps"]
    per_row = spent["time"] / spent["rows"]
    per_step = (s["wall_time_s"]["online"] - spent["time"]) / steps
    print(f"full (spin-up beam, nx = 10, {steps} steps, output every step): load row "
          f"{1e3 * per_row:.2f} ms, step {1e3 * per_step:.2f} ms: loads = "
          f"{100 * per_row / per_step:.1f} % of the online stage")


def main():
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["FLEXDYN_MESH_DIR"] = os.path.join(tmp, "m")
        os.environ["FLEXDYN_CACHE_DIR"] = os.path.join(tmp, "c")
        demos = ROOT / "demos"
        reduced_case("paper scene, kg, n = 20, dt = 1e-3, output 0.05 s",
                     demos / "paper_two_plates" / "scene.toml", 20, 1e-3, 0.05)
        beam = demos / "spinup_beam" / "scene.toml"
        reduced_case("spin-up beam, kg, n = 8, dt = 2e-3, output 0.02 s", beam, 8, 2e-3, 0.02)
        reduced_case("spin-up beam, kg, n = 8, dt = 2e-3, output every step", beam, 8, 2e-3,
                     2e-3)
        coarse = Path(tmp) / "beam10.toml"
        coarse.write_text(beam.read_text().replace("nx = 20", "nx = 10"))
        full_case(coarse)


if __name__ == "__main__":
    main()
