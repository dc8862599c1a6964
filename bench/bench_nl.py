"""Benchmark of the nonlinear reduced model ``nl`` (FORMULATION.md section 5): offline cost
of its tensors, and its accuracy and online speed against the full-order model (each model
with its own default time steps) and kg.

Cases (the goals of issue 11):
- offline: the paper's plate (2.0 x 1.2 x 0.002 m, nx = 10, ny = 6, one layer, order 2,
  20 modes), cold and from the cache (goal < 30 s cold);
- the spin-up beam with the 3D-stable section (reference/README.md) to 6 and 10 rad/s in
  15 s, 0-20 s, nx = 20, 8 modes (goals: tip transverse < 0.5 %, axial < 5 % relative L2);
- the paper's plate 2 (clamped along its 1.2 m edge, hub turning about that edge's line at
  0.1 (t - (20/pi) sin(pi t/20)) rad/s), 80 s (goals: centre u3 < 0.5 %, tip u1 < 10 %);
- online at least 300x faster than full.

Run: ``python3 bench/bench_nl.py [--quick]`` (--quick: 20 s of plate 2 instead of 80 s).
Takes several minutes: the full model runs once per case.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

DEMOS = Path(__file__).resolve().parent.parent / "demos"
BEAM = DEMOS / "spinup_beam" / "omega{omega}.toml"         # the 3D-stable section
PLATE2 = DEMOS / "paper_two_plates" / "plate2.toml"


def scene(path: Path, **overrides):
    from flexdyn.input.scene import load_scene

    return load_scene(path, overrides=overrides)


def run(sc, model: str, out: Path, **kw):
    from flexdyn import models
    from flexdyn.models.driver import RunOptions

    return models.run(sc, RunOptions(model=model, out=out, quiet=True, plots=False, **kw))


def errors(res, ref, columns) -> dict:
    """Relative L2 error over the history of each column (res interpolated onto ref's t)."""
    t_ref = ref.history[:, 0]
    out = {}
    for c in columns:
        r = ref.history[:, 1 + ref.columns.index(c)]
        x = np.interp(t_ref, res.history[:, 0], res.history[:, 1 + res.columns.index(c)])
        out[c] = float(np.linalg.norm(x - r) / np.linalg.norm(r))
    return out


def offline() -> None:
    from flexdyn.kinematics.motion import active_scalars
    from flexdyn.models.nl_basis import nonlinear_operators

    sc = scene(PLATE2)
    panel = sc.panels["plate2"]
    cases = active_scalars(sc, panel, sc.t_end)
    for label, cache in (("cold", False), ("cached", True)):
        t0 = time.perf_counter()
        basis = nonlinear_operators(panel, 20, cases, use_cache=cache)
        wall = time.perf_counter() - t0
        print(f"offline {label:>6}: {wall:6.2f} s  (goal < 30 s)  basis m = {basis.m}: "
              f"{basis.report['vibration_modes']} modes + "
              f"{len(basis.report['static_corrections'])} static + "
              f"{len(basis.report['modal_derivatives'])} derivatives, dropped "
              f"{[d['vector'] for d in basis.report['dropped']]}; "
              + ", ".join(f"{k} {v:.2f} s" for k, v in basis.timings.items()), flush=True)


def compare(tmp: Path, sc, columns: dict) -> None:
    """full (default dt), nl (adaptive) and kg (default dt): errors and times."""
    results = {}
    for model in ("full", "nl", "kg"):
        t0 = time.perf_counter()
        results[model] = run(sc, model, tmp / f"{sc.name}-{model}")
        results[model].summary["wall"] = time.perf_counter() - t0
    full = results["full"]
    w_full = full.summary["wall_time_s"]["online"]
    print(f"{sc.name}: full {full.summary['newton']['steps']} steps, online {w_full:.1f} s")
    for model in ("nl", "kg"):
        res = results[model]
        s = res.summary
        err = errors(res, full, list(columns))
        w = s["wall_time_s"]
        steps = (s["integration"][next(iter(s["integration"]))]["steps"] if model == "nl"
                 else round(s["t_reached"] / s["dt"]))
        text = ", ".join(f"{c} {100 * e:.3f} % (goal {columns[c]})" for c, e in err.items())
        print(f"  {model:>2}: stable {s['stable']}, {steps} steps, offline {w['offline']:.2f} s, "
              f"online {w['online'] * 1e3:.1f} ms = {w_full / max(w['online'], 1e-9):.0f}x "
              f"faster than full; {text}", flush=True)


def main() -> None:
    quick = "--quick" in sys.argv
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        os.environ.setdefault("FLEXDYN_MESH_DIR", str(tmp / "meshes"))
        os.environ["FLEXDYN_CACHE_DIR"] = str(tmp / "operators")
        from flexdyn.timestep.cubic import prepare
        prepare()                                   # numba compile, outside every timing
        offline()
        for omega in (6, 10):
            sc = scene(Path(str(BEAM).format(omega=omega)))
            compare(tmp, sc, {"beam.tip.u2": "< 0.5 %", "beam.tip.u1": "< 5 %"})
        sc = scene(PLATE2, t_end=20.0 if quick else 80.0)
        compare(tmp, sc, {"plate2.center.u3": "< 0.5 %", "plate2.tip.u1": "< 10 %",
                          "plate2.tip.u3": "-"})


if __name__ == "__main__":
    main()
