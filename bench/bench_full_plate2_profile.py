"""Where a full-order step's time goes on plate 2 (``bench/bench_full_plate2.py``'s case,
this tree only): timers around residual assembly, Jacobian assembly, the MUMPS
factorization, the triangular solves, the ghost updates, the Anderson update and the rest
of the step (predictor, Newmark update, monitor, Python), in ms of CPU time (the
process's, not the wall clock: the machine may be shared) per step and per call.

Run: ``python3 bench/bench_full_plate2_profile.py [--t-end 6] [--mesh 20x12]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
SCENE = ROOT / "demos" / "paper_two_plates" / "plate2.toml"
DT = 0.02


class Timers:
    """Accumulated wall time and calls per label of wrapped callables."""

    def __init__(self):
        self.time, self.calls = defaultdict(float), defaultdict(int)

    def wrap(self, label: str, fn):
        def timed(*args, **kwargs):
            t0 = time.process_time()
            try:
                return fn(*args, **kwargs)
            finally:
                self.time[label] += time.process_time() - t0
                self.calls[label] += 1
        return timed


def instrument(stepper, timers: Timers) -> None:
    """Wrap the problem's and the Newton solver's parts; the factorization is forced at
    the Jacobian's refresh (``ksp.setUp``) so that it is timed apart from the solves."""
    p, newton, ksp = stepper.problem, stepper.newton, stepper.newton.ksp
    p.residual = timers.wrap("residual assembly", p.residual)
    p.jacobian = timers.wrap("Jacobian assembly", p.jacobian)
    p.update_ghosts = timers.wrap("ghost updates", p.update_ghosts)
    newton.mixer.update = timers.wrap("Anderson update", newton.mixer.update)
    factor = timers.wrap("factorization", ksp.setUp)
    set_operators = ksp.setOperators

    def set_and_factor(A):
        set_operators(A)
        factor()
    newton.ksp = _Proxy(ksp, solve=timers.wrap("triangular solves", ksp.solve),
                        setOperators=set_and_factor)


class _Proxy:
    """``obj`` with some attributes replaced (PETSc objects take no new attributes)."""

    def __init__(self, obj, **overrides):
        self._obj, self._over = obj, overrides

    def __getattr__(self, name):
        return self._over.get(name) or getattr(self._obj, name)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-end", type=float, default=6.0)
    ap.add_argument("--mesh", default="20x12")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="a NewtonSettings field (e.g. refactor_after=6), repeatable")
    args = ap.parse_args()
    from flexdyn.kinematics.motion import motion_at
    from flexdyn.timestep.alpha import GeneralizedAlpha
    from flexdyn.fem.modes import MonitorProbe, build_panel_model
    from flexdyn.fem.newton import NewtonSettings
    from flexdyn.input.scene import load_scene
    from flexdyn.models.full_steps import PanelStepper

    nx, ny = (int(v) for v in args.mesh.split("x"))
    scene = load_scene(SCENE)
    panel = scene.panels["plate2"]
    panel = dataclasses.replace(panel, mesh=dataclasses.replace(panel.mesh, nx=nx, ny=ny,
                                                                order=2))
    model = build_panel_model(panel)
    coeffs = GeneralizedAlpha.from_rho_inf(scene.rho_inf)
    settings = NewtonSettings()
    for item in args.set:
        name, value = item.split("=")
        setattr(settings, name, type(getattr(settings, name))(value))
    stepper = PanelStepper(model, coeffs, settings)
    timers = Timers()
    instrument(stepper, timers)
    probe = MonitorProbe(model)
    stepper.initial_acceleration(motion_at(scene, panel, 0.0)[0])
    n = int(round(args.t_end / DT))
    times = np.arange(n + 1) * DT
    motion = motion_at(scene, panel, times[:-1] + (1 - coeffs.alpha_f) * DT)
    start = time.process_time()
    for k in range(n):
        stepper.advance(times[k], DT, motion[k], scene)
        probe.values(stepper.u)
    wall = time.process_time() - start
    s = stepper.stats
    print(f"plate 2 {args.mesh} Q2, {' '.join(args.set)} {model.n_dofs} dofs, {n} steps: {1e3 * wall / n:.1f} ms/step, "
          f"{s.iterations / n:.2f} it/step, {s.jacobian_factorizations / n:.3f} fact/step")
    rest = wall - sum(timers.time.values())
    print(f"  {'part':22s} {'ms/step':>8s} {'share':>6s} {'calls':>6s} {'ms/call':>8s}")
    for label, t in [*timers.time.items(), ("rest (step, Python)", rest)]:
        calls = timers.calls.get(label, n)
        print(f"  {label:22s} {1e3 * t / n:8.2f} {100 * t / wall:5.1f}% {calls:6d} "
              f"{1e3 * t / calls:8.3f}")


if __name__ == "__main__":
    main()
