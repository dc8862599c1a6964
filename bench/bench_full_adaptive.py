"""Error-controlled against fixed steps for the full-order model, on plate 2 of the paper's
scene (demos/paper_two_plates/scene.toml, plate 1 and its hub left out) over a shorter
horizon. Each configuration: accepted (and rejected) steps, Jacobian factorizations,
online wall time, and the error of the monitors against a tight fixed-step reference
(relative L2 of the dominant component, tip u3, and the largest error over all monitor
components relative to the largest displacement), at the output times the runs share.

Run: ``python3 bench/bench_full_adaptive.py [t_end] [rtol,rtol,...] [dt,dt,...] [dt_ref]``
(defaults 20, 1e-3,1e-4, 0.02,0.01, 0.0025; meshes and caches under $FLEXDYN_MESH_DIR,
$FLEXDYN_CACHE_DIR).
"""

from __future__ import annotations

import re
import sys
import tempfile
from pathlib import Path

import numpy as np

from flexdyn.models.full import run_full
from flexdyn.models.driver import RunOptions
from flexdyn.input.scene import load_scene

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "demos" / "paper_two_plates" / "scene.toml"


def plate2_scene(directory: Path):
    """The paper's scene with plate 1 and its hub removed."""
    text = PAPER.read_text()
    text = re.sub(r"\[frames\.hub1\].*?(?=\[frames\.hub2\])", "", text, flags=re.S)
    text = re.sub(r"\[panels\.plate1\].*?(?=\[panels\.plate2\])", "", text, flags=re.S)
    path = directory / "plate2.toml"
    path.write_text(text)
    return load_scene(path)


def errors(result, reference) -> tuple[float, float]:
    """(relative L2 of the dominant monitor component, max error / max |u|) at the
    output times both runs have."""
    cols = [1 + i for i, c in enumerate(reference.columns) if c.endswith((".u1", ".u2", ".u3"))]
    R, D = reference.history, result.history
    common_r = np.isclose(R[:, 0][:, None], D[:, 0][None, :], atol=1e-9)
    R, D = R[common_r.any(axis=1)], D[common_r.any(axis=0)]
    k = max(cols, key=lambda j: np.abs(R[:, j]).max())
    scale = np.abs(R[:, cols]).max()
    return (float(np.linalg.norm(D[:, k] - R[:, k]) / np.linalg.norm(R[:, k])),
            float(np.abs(D[:, cols] - R[:, cols]).max() / scale))


def main() -> None:
    t_end = float(sys.argv[1]) if len(sys.argv) > 1 else 20.0
    rtols = [float(x) for x in (sys.argv[2] if len(sys.argv) > 2 else "1e-3,1e-4").split(",")]
    dts = [float(x) for x in (sys.argv[3] if len(sys.argv) > 3 else "0.02,0.01").split(",")]
    dt_ref = float(sys.argv[4]) if len(sys.argv) > 4 else 0.0025
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        scene = plate2_scene(tmp)

        def run(label: str, dt: float, rtol: float | None = None):
            opts = RunOptions(model="full", dt=dt, rtol=rtol, t_end=t_end, out=tmp / label,
                              quiet=True, plots=False)
            return run_full(scene, opts)

        reference = run("ref", dt_ref)
        print(f"plate 2 of {PAPER.relative_to(ROOT)}, t = 0..{t_end:g} s; reference: fixed "
              f"dt = {dt_ref:g} ({reference.summary['wall_time_s']['online']:.1f} s online)")
        print(f"{'run':<14} {'steps':>6} {'rejected':>8} {'factor.':>7} {'online s':>9} "
              f"{'rel L2 tip u3':>13} {'max err/|u|':>11}")
        runs = [(f"fixed {dt:g}", run(f"dt{dt:g}", dt)) for dt in dts]
        runs += [(f"rtol {r:g}", run(f"rtol{r:g}", dts[0], r)) for r in rtols]
        for label, r in runs:
            s = r.summary["time_steps"]["plate2"]
            e_l2, e_max = errors(r, reference)
            print(f"{label:<14} {s['steps']:>6} {s['rejected_steps']:>8} "
                  f"{r.summary['newton']['jacobian_factorizations']:>7} "
                  f"{r.summary['wall_time_s']['online']:>9.1f} {e_l2:>13.3g} {e_max:>11.3g}",
                  flush=True)


if __name__ == "__main__":
    main()
