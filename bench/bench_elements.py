"""Thin-panel elements on the paper's plate 2 (README, "Elements of thin panels").

Per element, order, grading and in-plane mesh: dofs, the linear static deflection of the
centre and tip under the uniform load case a_O,3 and the first 8 / 20 frequencies, against
a converged Kirchhoff plate (tests/kirchhoff_ritz.py); with ``--dynamic``, the peak centre
u3 of plate 2 over 0-25 s (dt = 0.02) in ``kg`` and ``full`` and the full model's time per
step (slow: minutes per fine mesh).

    .venv/bin/python bench/bench_elements.py [--dynamic] [--only Q2-sri-5]
"""

from __future__ import annotations

import argparse
import csv
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

import kirchhoff_ritz as ritz  # noqa: E402
from test_elements import A, B, E, H, NU, PLATE2, RHO, plate_model, static_u3  # noqa: E402

# (label, order, element, grading, meshes)
CONFIGS = (
    ("Q2-solid-1", 2, "solid", 1, ((10, 6), (20, 12), (40, 24))),
    ("Q2-sri-1", 2, "sri", 1, ((10, 6), (20, 12), (40, 24))),
    ("Q2-sri-5", 2, "sri", 5, ((10, 6), (20, 12), (40, 24))),
    ("Q3-solid-1", 3, "solid", 1, ((10, 6),)),
    ("Q3-sri-5", 3, "sri", 5, ((6, 4), (8, 4), (10, 6), (20, 12))),
    ("Q4-sri-5", 4, "sri", 5, ((5, 3), (10, 6))),
)


def linear_row(order, element, grading, nx, ny, reference) -> dict:
    from flexdyn.fem.modes import solve_modes

    t0 = time.perf_counter()
    model = plate_model(nx=nx, ny=ny, order=order, element=element, grading=grading)
    t_assemble = time.perf_counter() - t0
    u3 = static_u3(model)
    omega = np.sqrt(solve_modes(model, 20).eigenvalues)
    w_ref, omega_ref = reference
    err = omega / omega_ref - 1
    return {"dofs": model.n_dofs, "centre": u3[0] / w_ref[0] - 1, "tip": u3[1] / w_ref[1] - 1,
            "f8": np.abs(err[:8]).max(), "f20": np.abs(err).max(), "assemble_s": t_assemble}


def dynamic_row(order, element, grading, nx, ny) -> dict:
    """Peak centre u3 over 0-25 s in kg and full, and full's time per step."""
    from flexdyn import models
    from flexdyn.models.driver import RunOptions
    from flexdyn.input.scene import load_scene

    keys = {"nx": nx, "ny": ny, "order": order, "element": element, "grading": grading}
    scene = load_scene(PLATE2, {f"panels.plate2.mesh.{k}": v for k, v in keys.items()})
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for model in ("kg", "full"):
            res = models.run(scene, RunOptions(model=model, out=Path(tmp) / model, t_end=25.0,
                                               dt=0.02, quiet=True, plots=False))
            rows = list(csv.DictReader(open(res.out / "history.csv")))
            out[model] = max(abs(float(r["plate2.center.u3"])) for r in rows)
            if model == "full":
                out["ms_per_step"] = 1e3 * res.summary["wall_time_s"]["online"] / len(rows)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dynamic", action="store_true", help="also kg and full over 0-25 s")
    parser.add_argument("--only", default=None, help="one configuration label")
    args = parser.parse_args()
    reference = (ritz.static_deflection(A, B, H, E, NU, -RHO * H, [[1.0, 0.0], [2.0, 0.0]]),
                 ritz.frequencies(A, B, H, E, NU, RHO, 20))
    print("| element | mesh | dofs | centre | tip | f1-8 max | f1-20 max | K, M (s) |"
          + (" kg peak (cm) | full peak (cm) | full ms/step |" if args.dynamic else ""))
    print("|---" * (11 if args.dynamic else 8) + "|")
    for label, order, element, grading, meshes in CONFIGS:
        if args.only and label != args.only:
            continue
        for nx, ny in meshes:
            r = linear_row(order, element, grading, nx, ny, reference)
            line = (f"| {label} | {nx} x {ny} | {r['dofs']} | {100 * r['centre']:+.2f} % | "
                    f"{100 * r['tip']:+.2f} % | {100 * r['f8']:.2f} % | {100 * r['f20']:.2f} % "
                    f"| {r['assemble_s']:.2f} |")
            if args.dynamic:
                d = dynamic_row(order, element, grading, nx, ny)
                line += f" {100 * d['kg']:.4f} | {100 * d['full']:.4f} | {d['ms_per_step']:.0f} |"
            print(line, flush=True)


if __name__ == "__main__":
    main()
