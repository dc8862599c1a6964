"""Where a full-order step's time goes: the whole run (``flexdyn run --model full``) of the
paper's scene under cProfile, split into residual assembly, Jacobian assembly, linear
solves, field output (XDMF), the other output (monitors, clamp loads, history) and the
rest (Python, Newton bookkeeping, motion), with field steps thinned (the default: at most
``full.FIELD_FRAMES``) and at every history row (``--fields``, how every run wrote them
before).

Run: ``python3 bench/bench_full_profile.py [--t-end 8] [--mesh 10x6] [--dt 0.01]``.
"""

from __future__ import annotations

import argparse
import cProfile
import dataclasses
import pstats
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SCENE = ROOT / "demos" / "paper_two_plates" / "scene.toml"

# (label, (file suffix, function name)) of the functions whose cumulative time is a part
PARTS = (
    ("residual assembly", ("fullproblem.py", "residual")),
    ("Jacobian assembly", ("fullproblem.py", "jacobian")),
    ("linear solves", ("newton.py", "_solve_linear")),
    ("field output (XDMF)", ("full.py", "_write_fields")),
    ("monitors, loads, history", ("full.py", "record")),
)


def profile_run(scene, fields: bool, out: Path, t_end: float, dt: float) -> tuple[float, dict]:
    from flexdyn import models
    from flexdyn.models.driver import RunOptions

    opts = RunOptions(model="full", dt=dt, t_end=t_end, out=out, quiet=True, plots=False,
                      fields=fields, output_dt=dt)
    prof = cProfile.Profile()
    t0 = time.perf_counter()
    prof.enable()
    result = models.run(scene, opts)
    prof.disable()
    wall = time.perf_counter() - t0
    stats = pstats.Stats(prof).stats
    parts = {}
    for label, (suffix, name) in PARTS:
        parts[label] = sum(v[3] for (f, _, fn), v in stats.items()
                           if f.endswith(suffix) and fn == name)
    # record() includes the field output; report the rest of it on its own
    parts["monitors, loads, history"] -= parts["field output (XDMF)"]
    online = result.summary["wall_time_s"]["online"]
    parts["rest (Python, Newton, motion)"] = online - sum(parts.values())
    return online, {**parts, "field_every": result.summary["field_every"], "wall": wall}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-end", type=float, default=8.0)
    ap.add_argument("--mesh", default="10x6")
    ap.add_argument("--dt", type=float, default=0.01, help="step and output interval (s)")
    args = ap.parse_args()
    from flexdyn.input.scene import load_scene

    nx, ny = (int(x) for x in args.mesh.split("x"))
    scene = load_scene(SCENE)
    panels = {n: dataclasses.replace(p, mesh=dataclasses.replace(p.mesh, nx=nx, ny=ny))
              for n, p in scene.panels.items()}
    scene = dataclasses.replace(scene, panels=panels)
    with tempfile.TemporaryDirectory() as tmp:
        profile_run(scene, False, Path(tmp) / "warm", 0.2, args.dt)   # forms, meshes cached
        rows = {label: profile_run(scene, fields, Path(tmp) / label, args.t_end, args.dt)
                for label, fields in (("every row (--fields)", True), ("thinned", False))}
    print(f"paper scene {args.mesh}, full model, dt = output interval = {args.dt} s, "
          f"t_end = {args.t_end} s; seconds of the online stage (share)")
    labels = [p[0] for p in PARTS] + ["rest (Python, Newton, motion)"]
    print(f"  {'part':32s}" + "".join(f"{k:>26s}" for k in rows))
    for label in labels:
        cells = "".join(f"{r[1][label]:17.2f} ({100 * r[1][label] / r[0]:4.1f} %)"
                        for r in rows.values())
        print(f"  {label:32s}{cells}")
    print(f"  {'online':32s}" + "".join(f"{r[0]:17.2f}         " for r in rows.values()))
    print("  field step every " + ", ".join(f"{k}: {r[1]['field_every']} rows"
                                             for k, r in rows.items()))
    (a, b) = rows.values()
    print(f"thinned / every row online time: {b[0] / a[0]:.3f}")


if __name__ == "__main__":
    sys.exit(main())
