"""Benchmark of the extreme-case scenes (demos/extreme/*.toml) with the reduced models.

For every scene and model (linear, kg): the wall time (offline, online) and steps of a
run at the scene's step (or the default one), and the largest step whose peak of the main
monitored component (the one with the largest peak) stays within 1 % of the converged
answer, taken as a run at an 8x smaller step. Candidates are the base step times 2^k,
k = 4..-2; a run that is reported unstable is not a candidate. Prints a table; asserts
nothing.

    .venv/bin/python bench/bench_extreme.py [--scenes resonant,long_run] [--tol 0.01]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
EXTREME = ROOT / "demos" / "extreme"


def run_once(scene, model: str, dt: float | None, out: Path):
    from flexdyn import models
    from flexdyn.models.driver import RunOptions

    t0 = time.perf_counter()
    result = models.run(scene, RunOptions(model=model, dt=dt, out=out, plots=False,
                                          quiet=True))
    return result.summary, time.perf_counter() - t0


def main_component(summary: dict) -> str:
    return max(summary["peaks"], key=lambda k: summary["peaks"][k]["value"])


def bench(scene_path: Path, model: str, work: Path, tol: float, factor: int) -> dict:
    from flexdyn.errors import FlexdynError
    from flexdyn.input.scene import load_scene

    scene = load_scene(scene_path)
    row = {"scene": scene_path.stem, "model": model}
    try:
        base, wall = run_once(scene, model, scene.dt, work / "base")
    except FlexdynError as exc:
        row["note"] = f"error: {exc}"
        return row
    dt0 = base["dt"]
    row.update(wall=wall, offline=base["wall_time_s"]["offline"],
               online=base["wall_time_s"]["online"], dt=dt0,
               steps=int(round(base["t_reached"] / dt0)))
    if not base["stable"]:
        row["note"] = f"unstable from t = {base['t_reached']:.3g} s (reported)"
        return row
    key = main_component(base)
    ref, _ = run_once(scene, model, dt0 / factor, work / "ref")
    if not ref["stable"]:
        row["note"] = "reference run unstable"
        return row
    target = ref["peaks"][key]["value"]
    row.update(component=key, peak=target)
    best = None
    for k in range(4, -3, -1):
        dt = dt0 * 2.0 ** k
        if dt > scene.t_end / 2:
            continue
        s, _ = run_once(scene, model, dt, work / f"k{k}")
        if not s["stable"]:
            continue
        err = abs(s["peaks"][key]["value"] - target) / max(abs(target), 1e-300)
        if err <= tol:
            best = (s["dt"], err)
            break
    if best is None:
        row["note"] = f"no candidate within {100 * tol:g} %"
    else:
        row["dt_ok"], row["err"] = best
    return row


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", default="", help="comma-separated scene stems (default all)")
    parser.add_argument("--models", default="linear,kg")
    parser.add_argument("--tol", type=float, default=0.01, help="relative peak tolerance")
    parser.add_argument("--factor", type=int, default=8, help="reference step = dt / factor")
    args = parser.parse_args(argv)
    wanted = {s for s in args.scenes.split(",") if s}
    scenes = [p for p in sorted(EXTREME.glob("*.toml")) if not wanted or p.stem in wanted]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for path in scenes:
            for model in args.models.split(","):
                work = Path(tmp) / f"{path.stem}-{model}"
                rows.append(bench(path, model, work, args.tol, args.factor))
                print_row(rows[-1], header=len(rows) == 1)
    return 0


def _g(x, fmt):
    return format(x, fmt) if isinstance(x, (int, float)) and not isinstance(x, bool) else "-"


def print_row(r: dict, header: bool) -> None:
    if header:
        print(f"{'scene':22} {'model':6} {'wall s':>7} {'offl s':>7} {'onl s':>7} {'steps':>8} "
              f"{'dt':>9} {'main comp.':>18} {'peak':>10} {'dt<=1%':>9} {'err':>7}  note")
    print(f"{r['scene']:22} {r['model']:6} {_g(r.get('wall'), '7.2f')} "
          f"{_g(r.get('offline'), '7.2f')} {_g(r.get('online'), '7.2f')} "
          f"{_g(r.get('steps'), '8d')} {_g(r.get('dt'), '9.3g')} "
          f"{r.get('component', '-'):>18} {_g(r.get('peak'), '10.3g')} "
          f"{_g(r.get('dt_ok'), '9.3g')} {_g(r.get('err'), '7.1e')}  {r.get('note', '')}",
          flush=True)


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    sys.exit(main())
