"""Error-controlled against fixed steps on the paper's plate 2 (kg model, real operators).

The scene (``demos/paper_two_plates/plate2.toml``): plate 2 of the paper, 2.0 m x 1.2 m x 2 mm aluminium, clamped
along its 1.2 m edge to a hub turning about that edge's line (the panel's x2 axis) at
theta_dot = 0.1 (t - (20/pi) sin(pi t/20)) rad/s over 80 s (FORMULATION.md, the default
reading), 20 modes. The operators come from ``flexdyn.models.modal_operators.reduced_operators`` (cached
after the first run under $FLEXDYN_CACHE_DIR). Errors are the relative L2 error of the
centre point's deflection u3 over the history at the output times (every 0.05 s), against a
fixed-step run at dt = 1e-4.

``modal_system.ReducedSystem`` provides the ``stacks()`` / ``coefficients(t)`` that the
error-controlled path needs (``flexdyn run --rtol``).

Run: ``python3 bench/bench_adaptive.py [n_modes]``.
"""

import sys
import time
from pathlib import Path

import numpy as np

from flexdyn.timestep.integrate import evaluate_stacks, integrate
from flexdyn.timestep.linear import prepare
from flexdyn.kinematics.motion import active_scalars
from flexdyn.models.modal_operators import reduced_operators
from flexdyn.models.modal_system import ReducedSystem, monitor_matrix
from flexdyn.input.scene import load_scene

SCENE = Path(__file__).resolve().parent.parent / "demos" / "paper_two_plates" / "plate2.toml"


def plate2_system(n_modes: int):
    scene = load_scene(SCENE)
    panel = scene.panels["plate2"]
    t0 = time.perf_counter()
    red = reduced_operators(panel, n_modes, active_scalars(scene, panel, scene.t_end))
    print(f"operators: {time.perf_counter() - t0:.1f} s (from cache: {red.from_cache}), "
          f"n = {red.n}, frequencies {np.sqrt(red.eigenvalues[0]):.3g}.."
          f"{np.sqrt(red.eigenvalues[-1]):.3g} rad/s, load cases {red.load_cases}")
    system = ReducedSystem(red, scene, panel, with_kg=True)
    t = np.linspace(0, scene.t_end, 9)
    for a, b in zip(system.evaluate(t), evaluate_stacks(system.stacks(), *system.coefficients(t))):
        assert np.allclose(np.broadcast_to(a, b.shape), b, rtol=1e-12, atol=1e-12 * abs(b).max())
    return scene, system, monitor_matrix(red.monitor_modes, panel, red.n)[2]      # centre u3


def timed(system, t_end, dt, **kw):
    best, tr = np.inf, None
    for _ in range(3):
        t0 = time.perf_counter()
        tr = integrate(system, t_end, dt, rho_inf=0.9, **kw)
        best = min(best, time.perf_counter() - t0)
    return tr, best


def main(n_modes: int = 20) -> None:
    scene, system, centre = plate2_system(n_modes)
    T, out_dt = scene.t_end, scene.output_dt
    prepare()
    ref, _ = timed(system, T, 1e-4, output_every=round(out_dt / 1e-4))
    y_ref = ref.d @ centre
    print(f"reference: dt = 1e-4 ({ref.accepted} steps), peak |u3| = {np.abs(y_ref).max():.4g} m")

    def error(tr):
        return np.linalg.norm(tr.d @ centre - y_ref) / np.linalg.norm(y_ref)

    rows = []
    for dt in (1e-3, 5e-3, 1e-2, 2.5e-2, 5e-2):
        tr, wall = timed(system, T, dt, output_every=round(out_dt / dt))
        rows.append((f"fixed dt = {dt:g}", tr.accepted, 0, dt, dt, error(tr), wall))
    for rtol in (1e-3, 1e-4, 1e-5, 1e-6):
        tr, wall = timed(system, T, 1e-3, output_every=round(out_dt / 1e-3), rtol=rtol)
        rows.append((f"rtol = {rtol:g}", tr.accepted, tr.rejected, tr.smallest_step,
                     tr.largest_step, error(tr), wall))
    print(f"{'run':<18}{'steps':>8}{'rejected':>10}{'min step':>10}{'max step':>10}"
          f"{'error':>10}{'online s':>10}")
    for name, acc, rej, hmin, hmax, err, wall in rows:
        print(f"{name:<18}{acc:>8}{rej:>10}{hmin:>10.3g}{hmax:>10.3g}{err:>10.3g}{wall:>10.4f}")
    fixed = np.array([(r[3], r[5]) for r in rows if r[0].startswith("fixed")])
    order, offset = np.polyfit(np.log(fixed[:, 0]), np.log(fixed[:, 1]), 1)
    print(f"fixed steps: error ~ dt^{order:.2f}")
    for name, acc, rej, *_, err, _ in rows:
        if name.startswith("rtol"):
            dt_same = np.exp((np.log(err) - offset) / order)
            print(f"{name}: {acc + rej} steps; the fixed step of equal error, dt = {dt_same:.3g},"
                  f" takes {T / dt_same:.0f}; dt = 1e-3 takes {80_000 / (acc + rej):.1f}x more")


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:2]))
