"""What ``--rtol`` means in each model: the global error of an error-controlled run against
the same model's fixed-step run at 1/16 of its smallest step, for the spin-up beam at
6 rad/s over 0-20 s (``demos/spinup_beam/omega6.toml``), relative L2 of the tip's u2 over
the output times (the time-stepping core gives every model one error control, so the
errors should be about rtol and within a small factor of each other).

Run: ``python3 bench/bench_rtol.py [--models kg,nl] [--rtols 1e-3,1e-4,1e-5]`` and
``python3 bench/bench_rtol.py --models full --rtols 1e-3,1e-4 --ref-dt-min 2.5e-4``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
SCENE = ROOT / "demos" / "spinup_beam" / "omega6.toml"


def run(model: str, args: list, out: Path) -> tuple[np.ndarray, np.ndarray, dict]:
    subprocess.run([sys.executable, "-m", "flexdyn.cli", "run", str(SCENE), "--model", model,
                    "--out", str(out), "--no-plots", "--output-dt", "0.02", *args],
                   check=True, capture_output=True, cwd=ROOT)
    columns = (out / "history.csv").read_text().splitlines()[0].split(",")
    data = np.loadtxt(out / "history.csv", delimiter=",", skiprows=1)
    return data[:, 0], data[:, columns.index("beam.tip.u2")], json.loads(
        (out / "summary.json").read_text())


def steps(summary: dict) -> dict:
    return (summary.get("time_steps") or summary.get("integration"))["beam"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", default="kg,nl,full")
    ap.add_argument("--rtols", default="1e-3,1e-4,1e-5")
    ap.add_argument("--ref-dt-min", type=float, default=0.0,
                    help="a floor on the reference's step (the full model at 1/16 of its "
                         "smallest step takes hours)")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="rtol-"))
    print(f"{'model':6s} {'rtol':>7s} {'error':>9s} {'error/rtol':>10s} {'steps':>7s} "
          f"{'smallest step':>13s}  reference dt")
    for model in args.models.split(","):
        runs = {r: run(model, ["--rtol", r], work / f"{model}-{r}") for r in args.rtols.split(",")}
        h_min = min(steps(s)["smallest_step"] for _, _, s in runs.values())
        dt_ref = max(h_min / 16, args.ref_dt_min)
        t, u_ref, _ = run(model, ["--dt", f"{dt_ref:.6g}"], work / f"{model}-ref")
        for r, (t_r, u, s) in runs.items():
            err = np.linalg.norm(np.interp(t, t_r, u) - u_ref) / np.linalg.norm(u_ref)
            st = steps(s)
            print(f"{model:6s} {r:>7s} {err:9.3g} {err / float(r):10.3g} {st['steps']:7d} "
                  f"{st['smallest_step']:13.3g}  {dt_ref:.3g}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
